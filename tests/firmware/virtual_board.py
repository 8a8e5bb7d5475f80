# Under the MicroPython unix port: the real firmware app behind a TCP link, with fake motors.
#   micropython virtual_board.py PORT
import asyncio
import sys

from app import Board, run
from fakes import FakePWM
from links import TcpLink
from motors import DRV8833, Motors

port = int(sys.argv[1])
motors = Motors([DRV8833(FakePWM(), FakePWM()) for _ in range(3)], kick_ms=200)
board = Board(TcpLink(port, "127.0.0.1"), motors, board_id=42, name="virtual", telemetry_hz=50)
print("listening", port)
asyncio.run(run(board))
