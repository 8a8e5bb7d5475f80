# Under MicroPython: the links' writes never block, and keep the byte stream whole.
from links import TcpLink


class PartialConn:
    """A non-blocking socket whose send buffer has `room` bytes free: write() takes what fits
    and says how much, or returns None when nothing fits (EAGAIN), as lwIP's sockets do."""

    def __init__(self, room):
        self.room = room
        self.got = bytearray()

    def write(self, buf, a=None, b=None):
        off, n = (0, len(buf) if a is None else a) if b is None else (a, b)
        k = min(n, self.room)
        if k == 0:
            return None
        self.got += bytes(buf[off : off + k])
        self.room -= k
        return k

    def close(self):
        pass


def test_a_partial_socket_write_keeps_the_stream_whole():
    link = TcpLink(0, "127.0.0.1")
    try:
        frames = [bytes([1 + i] * 20) + b"\x00" for i in range(6)]
        conn = PartialConn(30)
        link.conn = conn
        link.write(frames[0], 21)  # all of it
        link.write(frames[1], 21)  # 9 bytes taken: the other 12 wait
        conn.room = 5
        link.write(frames[2], 21)  # 5 more of frame 1; still not all: frame 2 is dropped
        conn.room = 100
        link.write(frames[3], 21)  # the last 7 of frame 1, then frame 3
        conn.room = 0
        link.write(frames[4], 21)  # nothing fits: dropped whole
        conn.room = 100
        link.write(frames[5], 21)
        assert bytes(conn.got) == frames[0] + frames[1] + frames[3] + frames[5], conn.got
        assert link.dropped == 2
    finally:
        link.server.close()


def test_a_socket_that_takes_nothing_drops_the_frame_and_keeps_the_connection():
    link = TcpLink(0, "127.0.0.1")
    try:
        conn = PartialConn(0)
        link.conn = conn
        link.write(b"\x11" * 10 + b"\x00", 11)
        assert link.conn is conn and link.dropped == 1 and not conn.got
    finally:
        link.server.close()


def test_a_failing_socket_is_closed_and_later_writes_go_nowhere():
    class Broken(PartialConn):
        closed = False

        def write(self, buf, a=None, b=None):
            raise OSError(104)  # ECONNRESET

        def close(self):
            self.closed = True

    link = TcpLink(0, "127.0.0.1")
    try:
        conn = Broken(0)
        link.conn = conn
        link.write(b"\x11\x00", 2)
        assert conn.closed and link.conn is None
        link.write(b"\x11\x00", 2)
    finally:
        link.server.close()
