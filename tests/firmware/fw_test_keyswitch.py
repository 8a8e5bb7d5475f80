# Under MicroPython: a change of key that tensegrity flash committed is carried out at the next
# start in steps a power cut cannot split (keyswitch.py, protocol/SPEC.md 7).
import keyswitch

OLD = bytes(range(32))
NEW = bytes(range(1, 33))


class PowerCut(Exception):
    pass


class CutFiles:
    """FAT as a power cut leaves it: a file opened for writing is empty at once, its bytes
    land as they are written; a removal is one operation. The cut comes at operation cut_at."""

    def __init__(self, data, cut_at=-1):
        self.data = dict(data)
        self.cut_at = cut_at
        self.ops = 0

    def _op(self):
        if self.ops == self.cut_at:
            raise PowerCut()
        self.ops += 1

    def read(self, path):
        return self.data.get(path)

    def write(self, path, data):
        self._op()
        self.data[path] = b""
        for i in range(len(data)):
            self._op()
            self.data[path] = bytes(data[: i + 1])
        self._op()

    def remove(self, path):
        self._op()
        self.data.pop(path, None)


def _board(next_key):
    # a signed board with its floor, and a change committed by flash
    return {
        "tensegrity.key": OLD,
        "tensegrity.ctr": b"900\n900\n",
        "tensegrity.ctr.b": b"800\n800\n",
        "tensegrity.key.next": next_key,
    }


def _every_cut(next_key, check):
    whole = CutFiles(_board(next_key))
    keyswitch.finish(whole)
    for cut_at in range(whole.ops + 1):
        files = CutFiles(_board(next_key), cut_at)
        boots = 0
        while True:  # boot until a start gets through finish() without a cut
            boots += 1
            try:
                keyswitch.finish(files)
                break
            except PowerCut:
                files.cut_at = -1
        check(files.data, cut_at)
        assert "tensegrity.key.next" not in files.data and boots <= 2


def test_a_new_key_replaces_the_old_and_its_floor_at_every_cut():
    def check(data, cut_at):
        # what the firmware reads once finish() is through: the new key, and no old floor
        assert data.get("tensegrity.key") == NEW, (cut_at, data)
        assert "tensegrity.ctr" not in data and "tensegrity.ctr.b" not in data, (cut_at, data)

    _every_cut(NEW, check)


def test_no_key_at_every_cut_and_never_the_old_key_without_its_floor():
    def check(data, cut_at):
        assert "tensegrity.key" not in data, (cut_at, data)

    _every_cut(b"", check)


def test_the_same_key_again_keeps_its_floor_and_nothing_committed_changes_nothing():
    files = CutFiles(_board(OLD))
    assert keyswitch.finish(files)
    assert files.data["tensegrity.ctr"] == b"900\n900\n" and files.data["tensegrity.key"] == OLD
    files = CutFiles({"tensegrity.key": OLD, "tensegrity.key.new": NEW[:20]})
    assert not keyswitch.finish(files)  # an upload flash never committed: the old key stays
    assert files.data["tensegrity.key"] == OLD and files.ops == 0
