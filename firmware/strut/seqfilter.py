# Which command frames the board acts on (protocol/SPEC.md 4). Plain code: runs on MicroPython
# and CPython alike.

ACT = 0  # new command: act on it, then ack
REACK = 1  # a retry of the command last acted on: ack again, do not act again
DROP = 2  # older than the last one acted on (reordered): drop silently


class SeqFilter:
    def __init__(self):
        self.last = -1

    def check(self, seq):
        """ACT, REACK or DROP for a valid command frame with this seq (0-255)."""
        if self.last < 0:
            return ACT
        d = (seq - self.last) & 0xFF
        if d == 0:
            return REACK
        if d < 128:
            return ACT
        return DROP

    def acted(self, seq):
        self.last = seq
