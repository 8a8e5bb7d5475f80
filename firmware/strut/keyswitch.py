# A change of the board's key in one step that a power cut cannot split (SPEC.md 7).
#
# tensegrity flash uploads the new key as tensegrity.key.new, checks its sha256, and only then
# commits the change by renaming it to tensegrity.key.next (an empty tensegrity.key.next: no
# key from now on). finish() runs at every start, before anything reads the key: while
# tensegrity.key.next exists the change is under way, and finish() carries it out from the
# start again (it is idempotent): the old floor goes (a new key starts from floor 0; the same
# key keeps its floor), the key is written, then tensegrity.key.next goes. A cut anywhere
# leaves tensegrity.key.next in place, so the next start finishes the change: the board never
# runs with the old key and no floor, nor unsigned when it was meant to sign.

KEY = "tensegrity.key"
NEXT = "tensegrity.key.next"
STAGED = "tensegrity.key.new"
FLOORS = ("tensegrity.ctr", "tensegrity.ctr.b")


class Files:
    """The filesystem as finish() uses it (tests give one that cuts the power)."""

    def read(self, path):
        try:
            with open(path, "rb") as f:
                return f.read()
        except OSError:
            return None

    def write(self, path, data):
        with open(path, "wb") as f:
            f.write(data)

    def remove(self, path):
        import os

        try:
            os.remove(path)
        except OSError:
            pass


def finish(files=None):
    """Carry out a committed change of key, if there is one: True if there was."""
    fs = Files() if files is None else files
    new = fs.read(NEXT)
    if new is None:
        return False
    if len(new) not in (0, 32):  # not what flash commits: leave the key as it is
        fs.remove(NEXT)
        return False
    old = fs.read(KEY)
    if old != (new or None):
        for path in FLOORS:  # the old key's floor means nothing to the new key
            fs.remove(path)
        if new:
            fs.write(KEY, new)
        else:
            fs.remove(KEY)
    fs.remove(STAGED)  # what a rename cut short may have left beside it
    fs.remove(NEXT)
    return True
