# The byte links the framed protocol travels over: UART (serial radios), USB CDC (stdio), TCP.
#
# A link has one or two connections (`slots`): slot 0 is the host that holds the link (telemetry
# and faults go to it), slot 1 a TCP newcomer on a board with a key, heard and answered on its
# own connection until a command from it authenticates (SPEC.md 4). readinto(buf) -> bytes read
# or None (never blocks), and `src` is the slot they came from, so that each connection has its
# own decoder and its own numbering; write(buf, n) goes to the holder, reply(buf, n) to `src`;
# opened() -> bit k set when slot k has a new connection since the last call; authenticated()
# -> True when the newcomer whose command just authenticated now holds the link; held() ->
# whether a host holds it. Nothing allocates per frame: writes pass (buf, n) to the stream,
# polls use ipoll. No write blocks: a frame the link cannot take now is dropped whole (counted
# in `dropped`; the board never retries, and the host sees the gap in the board's seq), so that
# a host that stops reading stalls no task.


class Link:
    """What a link with one host has: that host holds it, and everything goes to it."""

    slots = 1
    src = 0
    dropped = 0

    def opened(self):
        return 0

    def held(self):
        return True

    def authenticated(self):
        return False

    def reply(self, buf, n):
        self.write(buf, n)  # one host: answers go where everything goes


class UartLink(Link):
    """A UART: its transmit never waits on the far end (a serial radio or a USB bridge takes
    every byte at the baud rate), and telemetry is capped to what the baud rate carries."""

    def __init__(self, uart, baud=0):
        self.uart = uart
        self.bytes_per_s = baud // 10  # 8N1: what the board may send, for the telemetry cap

    def readinto(self, buf):
        if not self.uart.any():
            return None
        return self.uart.readinto(buf)

    def write(self, buf, n):
        self.uart.write(buf, n)



class StdioLink(Link):
    """USB CDC through stdin/stdout (the REPL must not be using it: main.py runs instead).

    Ctrl-C (0x03) is a data byte here: a frame holds one wherever a seq, a counter or a COBS
    code is 3, also the first frame a host sends after a pause. So the firmware takes Ctrl-C
    itself, and only as the REPL's knock: CR then Ctrl-C (what mpremote sends) or Ctrl-C twice,
    as the first bytes after a frame's delimiter, while the link is idle (no valid frame for a
    second and the motors off). A version-1 frame never starts so (its first data byte is 1).
    """

    def __init__(self):
        import select
        import sys

        import micropython

        micropython.kbd_intr(-1)  # never the VM's: a 0x03 in a frame must not stop the firmware
        self._knock_ok = False
        self._run = 0  # bytes since the last delimiter (0: at a frame boundary), up to 2
        self._prev = 0
        self._in = sys.stdin.buffer
        self._out = sys.stdout.buffer
        self._poll = select.poll()
        self._poll.register(sys.stdin, select.POLLIN)
        # USB CDC: a host that keeps the port open but stops reading fills the device's FIFO,
        # and a write then waits (MicroPython's ports block, some with a timeout)
        self._wpoll = select.poll()
        self._wpoll.register(sys.stdout, select.POLLOUT)
        self._one = bytearray(1)
        self.dropped = 0

    def set_interrupt(self, on):
        """The REPL's knock stops the firmware (for mpremote) only while no host is talking
        and the motors are off; an idle link is at a frame boundary again."""
        self._knock_ok = on
        if on:
            self._run = 0

    def _ready(self):
        for _ in self._poll.ipoll(0):
            return True
        return False

    def readinto(self, buf):
        n = 0
        while n < len(buf) and self._ready():
            if self._in.readinto(self._one) != 1:
                break
            b = self._one[0]
            if b == 3 and self._run == 1 and self._prev in (0x0D, 3) and self._knock_ok:
                raise KeyboardInterrupt  # to the REPL: mpremote's next bytes go there
            self._run = 0 if b == 0 else min(self._run + 1, 2)
            self._prev = b
            buf[n] = b
            n += 1
        return n or None

    def write(self, buf, n):
        for _, event in self._wpoll.ipoll(0):
            if event & 4:  # select.POLLOUT: room in the FIFO
                self._out.write(buf, n)
                return
        self.dropped += 1



class TcpLink(Link):
    """A TCP server for one host at a time (Wi-Fi boards, and the virtual board).

    Without a key, a new connection replaces the old one and starts a new session (the old
    host's gait stops), as anyone may stop such a board. On a board with a key (`guarded`,
    set by the board) no connection holds the link before a command from it passes
    authentication (SPEC.md 4): a new connection is a newcomer (slot 1), heard and answered on
    its own connection (a nack 9 for what it cannot sign), and given no telemetry or fault; a
    newer newcomer replaces it; the host that holds the link keeps it and its gait meanwhile.
    The newcomer's first authenticated command closes the holder's connection and makes the
    newcomer the holder: a host whose connection broke gets back in so. When the holder's
    connection closes, nobody holds the link until then.
    """

    slots = 2
    guarded = False

    def __init__(self, port, host="0.0.0.0"):
        import select
        import socket

        self.server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.server.bind(socket.getaddrinfo(host, port)[0][-1])
        self.server.listen(2)
        self.server.setblocking(False)
        self._poll = select.poll()
        self._poll.register(self.server, select.POLLIN)
        self.conn = None  # slot 0: the host that holds the link
        self.cand = None  # slot 1 (guarded): a newcomer not yet authenticated
        self.src = 0  # the slot the bytes read last came from: answers go back there
        self._opened = 0
        self._turn = 0
        # a non-blocking socket may take part of a frame (lwIP's send buffer): the rest waits
        # here and goes first next time, so that the stream stays whole
        self._rest = bytearray(300)
        self._rest_at = 0
        self._rest_n = 0
        self.dropped = 0

    def _accept(self):
        for _ in self._poll.ipoll(0):
            try:
                conn, _ = self.server.accept()
            except OSError:
                return
            conn.setblocking(False)
            if self.guarded:
                if self.cand is not None:
                    self.cand.close()
                self.cand = conn
                self._opened |= 2
                continue
            if self.conn is not None:
                self.conn.close()
            self.conn = conn
            self._rest_n = 0  # the rest of a frame to the old host is not the new one's
            self._opened |= 1

    def opened(self):
        """Bit 0: a new host holds the link (no key: its session starts); bit 1: a new
        newcomer (a key). Accepted here, before any of its bytes are read."""
        self._accept()
        o = self._opened
        self._opened = 0
        return o

    def held(self):
        return self.conn is not None

    def authenticated(self):
        """A command from the connection being read passed authentication: True if that
        connection is the newcomer, which now holds the link (the old holder's is closed)."""
        if self.src != 1 or self.cand is None:
            return False
        if self.conn is not None:
            self.conn.close()
        self.conn = self.cand
        self.cand = None
        self._rest_n = 0
        self.src = 0
        return True

    def _close(self, sock):
        sock.close()
        if sock is self.conn:
            self.conn = None
        if sock is self.cand:
            self.cand = None

    def _read(self, slot, buf):
        sock = self.cand if slot else self.conn
        if sock is None:
            return None
        try:
            n = sock.readinto(buf)
        except OSError:
            return None
        if n == 0:  # that host closed the connection
            self._close(sock)
            return None
        if n:
            self.src = slot
        return n

    def readinto(self, buf):
        self._turn ^= 1  # the holder and a newcomer take turns: neither starves the other
        if self._turn:
            return self._read(0, buf) or self._read(1, buf)
        return self._read(1, buf) or self._read(0, buf)

    def reply(self, buf, n):
        """An answer: to the connection whose command it answers."""
        if self.src == 0:
            self.write(buf, n)
            return
        sock = self.cand
        if sock is None:
            return
        try:
            k = sock.write(buf, n)
        except OSError:
            self._close(sock)
            return
        if k != n:
            self.dropped += 1  # a newcomer's answer is small; if its socket is full, it goes

    def write(self, buf, n):
        if self.conn is None:
            return
        try:
            if self._rest_n:
                k = self.conn.write(self._rest, self._rest_at, self._rest_n)
                if k:
                    self._rest_at += k
                    self._rest_n -= k
                if self._rest_n:
                    self.dropped += 1  # still full: this frame goes whole or not at all
                    return
            k = self.conn.write(buf, n)  # None: the socket took nothing (EAGAIN)
        except OSError:
            self._close(self.conn)
            return
        if k is None:
            self.dropped += 1
        elif k < n:
            rest = self._rest
            for i in range(k, n):  # rare: no allocation, and the frame stays whole
                rest[i - k] = buf[i]
            self._rest_at = 0
            self._rest_n = n - k
