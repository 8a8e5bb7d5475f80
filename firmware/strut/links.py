# The byte links the framed protocol travels over: UART (serial radios), USB CDC (stdio), TCP.
# Each has readinto(buf) -> bytes read or None (never blocks) and write(buf, n).


class UartLink:
    def __init__(self, uart):
        self.uart = uart
        self._mv = None

    def readinto(self, buf):
        if not self.uart.any():
            return None
        return self.uart.readinto(buf)

    def write(self, buf, n):
        if self._mv is None:
            self._mv = memoryview(buf)
        self.uart.write(self._mv[:n])


class StdioLink:
    """USB CDC through stdin/stdout (the REPL must not be using it: main.py runs instead).

    Ctrl-C (0x03) is a data byte here, so it interrupts only while the link is idle (no valid
    frame for a second and the motors off): then mpremote can reach the REPL to reflash.
    """

    def __init__(self):
        import select
        import sys

        import micropython

        self._kbd_intr = micropython.kbd_intr
        self.set_interrupt(False)

        self._in = sys.stdin.buffer
        self._out = sys.stdout.buffer
        self._poll = select.poll()
        self._poll.register(sys.stdin, select.POLLIN)
        self._one = bytearray(1)

    def set_interrupt(self, on):
        """Ctrl-C interrupts (for mpremote) only while no host is talking and motors are off."""
        self._kbd_intr(3 if on else -1)

    def readinto(self, buf):
        n = 0
        while n < len(buf) and self._poll.poll(0):
            if self._in.readinto(self._one) != 1:
                break
            buf[n] = self._one[0]
            n += 1
        return n or None

    def write(self, buf, n):
        self._out.write(memoryview(buf)[:n])


class TcpLink:
    """A TCP server for one host at a time (Wi-Fi boards, and the virtual board)."""

    def __init__(self, port, host="0.0.0.0"):
        import socket

        self._socket = socket
        self.server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.server.bind(socket.getaddrinfo(host, port)[0][-1])
        self.server.listen(1)
        self.server.setblocking(False)
        self.conn = None

    def _accept(self):
        try:
            conn, _ = self.server.accept()
        except OSError:
            return
        conn.setblocking(False)
        if self.conn is not None:
            self.conn.close()
        self.conn = conn

    def readinto(self, buf):
        self._accept()
        if self.conn is None:
            return None
        try:
            n = self.conn.readinto(buf)
        except OSError:
            return None
        if n == 0:  # the host closed the connection
            self.conn.close()
            self.conn = None
            return None
        return n

    def write(self, buf, n):
        if self.conn is None:
            return
        try:
            self.conn.write(memoryview(buf)[:n])
        except OSError:
            self.conn.close()
            self.conn = None
