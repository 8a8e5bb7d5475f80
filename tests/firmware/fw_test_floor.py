# Under MicroPython: the counter floor in flash (protocol/SPEC.md 7) across power cuts at every
# flash operation, on FAT and littlefs, and a floor that cannot be read.
from auth import RESERVE_FIRST, Auth, Floor
from board_helpers import poll_all, setup
from motors import FULL

KEY = bytes(range(32))


class PowerCut(Exception):
    pass


class CutFiles:
    """A flash filesystem that loses power at its `cut_at`-th operation, as FAT or littlefs
    would leave it: on FAT, opening for writing truncates the file at once and each byte
    lands as it is written; on littlefs, a file written is the old one until it is closed
    (its copy-on-write commit). Every byte is an operation, so every cut is tried."""

    def __init__(self, kind, cut_at=-1):
        self.kind = kind
        self.cut_at = cut_at
        self.ops = 0
        self.data = {}

    def _op(self):
        if self.ops == self.cut_at:
            raise PowerCut()
        self.ops += 1

    def read(self, path):
        return self.data.get(path)

    def write(self, path, text):
        self._op()  # open for writing
        if self.kind == "fat":
            self.data[path] = ""
        new = ""
        for ch in text:
            self._op()
            new += ch
            if self.kind == "fat":
                self.data[path] = new
        self._op()  # close: littlefs commits here
        self.data[path] = new


def _cut_run(kind, cut_at, files):
    """Signed commands that each need a new reservation, until the power goes: the counters
    the board acted on."""
    files.cut_at = cut_at
    board, link, host, pwms = setup()
    acted = []
    try:
        board.auth = Auth(KEY, "tensegrity.ctr", files=files)
        counter = max(board.auth.highest(), 1000) + 1
        for i in range(4):
            link.inbox += host.frame(0x03, 1 + i, (i,), key=KEY, counter=counter)
            poll_all(board, link, 1000 + i)
            if host.read(link)[-1][0] == "ack":
                acted.append(counter)
            counter += (RESERVE_FIRST << i) + 1  # past each reservation: one write each
    except PowerCut:
        pass
    return acted


def test_a_power_cut_at_any_flash_operation_leaves_a_floor_no_lower_than_what_was_taken():
    # SPEC.md 7 on littlefs and on FAT: the floor is written before a counter above it is
    # acted on, in two files in turn, never renamed; cut the power at each byte of each write
    # (and at each open and close), boot again, and no counter acted on before is taken again
    for kind in ("fat", "littlefs"):
        whole = CutFiles(kind)
        _cut_run(kind, -1, whole)
        total = whole.ops
        assert total > 40, total
        for cut_at in range(total + 1):
            files = CutFiles(kind)
            acted = _cut_run(kind, cut_at, files)
            files.cut_at = -1  # the power is back
            again = Auth(KEY, "tensegrity.ctr", files=files)
            assert not again.store.lost, (kind, cut_at, files.data)
            if acted:
                assert again.floor >= acted[-1], (kind, cut_at, again.floor, acted, files.data)
        # and after a cut, the board goes on: the next reservation goes to the good file
        files = CutFiles(kind)
        _cut_run(kind, total // 2, files)
        acted = _cut_run(kind, -1, files)
        assert len(acted) == 4 and Auth(KEY, "tensegrity.ctr", files=files).floor > acted[-1]


def test_a_floor_that_cannot_be_read_refuses_every_command_and_says_why():
    # a missing, empty or garbage counter file used to read as floor 0: a replay window
    for texts in (("", None), ("12x\n", None), ("5\n7\n", "oops"), ("", "")):
        files = CutFiles("fat")
        files.data["tensegrity.ctr"] = texts[0]
        if texts[1] is not None:
            files.data["tensegrity.ctr.b"] = texts[1]
        board, link, host, pwms = setup()
        board.auth = Auth(KEY, "tensegrity.ctr", files=files)
        assert board.auth.store.lost, texts
        link.inbox += host.frame(0x04, 1, key=KEY) + host.frame(0x01, 2, (FULL, 0, 0, 0), key=KEY)
        poll_all(board, link, 1000)
        got = host.read(link)
        assert [g[0] for g in got if g[0] != "fault"] == ["info", "identity", "log", "nack", "nack"]
        assert not board.running()
    # what is not lost: no file (a key never used), 1.3's file, a spoilt B beside a good A
    for texts, floor in (((None, None), 0), (("77\n", None), 77), (("90\n90\n", "9"), 90)):
        files = CutFiles("fat")
        for path, text in zip(("tensegrity.ctr", "tensegrity.ctr.b"), texts):
            if text is not None:
                files.data[path] = text
        a = Auth(KEY, "tensegrity.ctr", files=files)
        assert not a.store.lost and a.floor == floor, (texts, a.floor)


def test_reservations_go_to_the_two_files_in_turn_in_place():
    files = CutFiles("fat")
    written = []
    write = files.write
    files.write = lambda path, text: (written.append(path), write(path, text))
    acted = _cut_run("fat", -1, files)
    assert len(acted) == 4
    assert written == ["tensegrity.ctr.b", "tensegrity.ctr"] * 2, written
    # on the board's own filesystem: two files, each the value twice, nothing else left
    import os
    from time import ticks_us

    path = "/tmp/fw_test_floor_%d.ctr" % ticks_us()
    floor = Floor(path)
    assert floor.read() == 0 and not floor.lost
    for v in (10, 20, 30):
        floor.write(v)
    assert Floor(path).read() == 30
    with open(path) as f:
        assert f.read() == "20\n20\n"
    with open(path + ".b") as f:
        assert f.read() == "30\n30\n"
    for p in (path, path + ".b"):
        os.remove(p)
