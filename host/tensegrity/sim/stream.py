"""The simulated webcam as an IP camera: MJPEG over HTTP, beside a simulated board.

`tensegrity sim board --camera` runs this next to the board: a thread renders the simulated
robot that the real firmware drives (sim/board.py), on the wall clock, as fast as the machine
renders (a software GL gives 3-6 frames a second at 1280 x 720, a GPU's GL the full 30), and
serves the frames as multipart/x-mixed-replace JPEG parts, each with an X-Timestamp header:
its exposure's middle on the monotonic clock, which the tracker's MjpegSource takes as the
frame's time. At start it calibrates itself as a user would, from rendered views of the
board, and writes the calibration file the rig file names.
"""

from __future__ import annotations

import http.server
import socketserver
import threading
import time
from pathlib import Path


class WebcamStream:
    def __init__(
        self, board, calibration_out: str | Path, port: int = 0, spec=None, views: int = 24
    ) -> None:
        from .camera import WebcamSpec

        self.board = board
        self.spec = spec or WebcamSpec(subframes=2)
        self.calibration_out = Path(calibration_out)
        self.views = views
        self.markers = None
        self.frames = 0
        self._frame: tuple[int, float, bytes] | None = None
        self._cond = threading.Condition()
        self._stop = threading.Event()
        self._ready = threading.Event()
        self._error: BaseException | None = None
        stream = self

        class Handler(http.server.BaseHTTPRequestHandler):
            def do_GET(self):  # noqa: N802 (the http.server name)
                if self.path.split("?")[0] != "/stream":
                    self.send_error(404, "the stream is /stream")
                    return
                self.send_response(200)
                self.send_header("Content-Type", "multipart/x-mixed-replace; boundary=frame")
                self.end_headers()
                seen = -1
                try:
                    while not stream._stop.is_set():
                        with stream._cond:
                            stream._cond.wait_for(
                                lambda seen=seen: (
                                    stream._stop.is_set()
                                    or (stream._frame is not None and stream._frame[0] != seen)
                                ),
                                timeout=1.0,
                            )
                            if stream._frame is None or stream._frame[0] == seen:
                                continue
                            seen, t, data = stream._frame
                        head = f"Content-Length: {len(data)}\r\nX-Timestamp: {t:.6f}\r\n\r\n"
                        self.wfile.write(
                            b"--frame\r\nContent-Type: image/jpeg\r\n"
                            + head.encode()
                            + data
                            + b"\r\n"
                        )
                except OSError:
                    pass  # the client went

            def log_message(self, *args):
                pass

        class Server(socketserver.ThreadingMixIn, http.server.HTTPServer):
            daemon_threads = True
            allow_reuse_address = True

        self.server = Server(("127.0.0.1", port), Handler)
        self.port = self.server.server_address[1]
        self.url = f"http://127.0.0.1:{self.port}/stream"
        self._render = threading.Thread(target=self._run, name="webcam", daemon=True)
        self._serve = threading.Thread(target=self.server.serve_forever, daemon=True)

    def start(self, timeout_s: float = 120.0) -> WebcamStream:
        """Calibrate and start streaming; returns once the calibration file is written."""
        self._render.start()
        self._serve.start()
        if not self._ready.wait(timeout_s):
            raise RuntimeError("the simulated webcam did not start")
        if self._error is not None:
            raise self._error
        return self

    def _run(self) -> None:
        from ..vision.calibration import calibrate
        from .camera import SimCamera
        from .scene import Scene, measured_markers

        try:
            b = self.board
            with b.sim_lock:
                self.markers = measured_markers(b.sim)
                camera = SimCamera(b.sim, self.spec, Scene(robot_markers=self.markers))
                views = camera.board_views(self.views, seed=self.spec.seed)
            calibrate(views).save(self.calibration_out)
        except BaseException as e:
            self._error = e
            self._ready.set()
            return
        self._ready.set()
        s = self.spec
        try:
            while not self._stop.is_set():
                qposes, t_first = [], None
                for j in range(s.subframes):
                    b.advance()  # outside the lock: advance takes it a step at a time
                    with b.sim_lock:
                        qposes.append(b.sim.data.qpos.copy())
                    t_first = time.monotonic() if t_first is None else t_first
                    if j + 1 < s.subframes:
                        time.sleep(s.exposure_s / s.subframes)
                t_mid = (t_first + time.monotonic()) / 2
                data = camera.expose(qposes, encoded=True)
                with self._cond:
                    self.frames += 1
                    self._frame = (self.frames, t_mid, data)
                    self._cond.notify_all()
                rest = 1 / s.fps - (time.monotonic() - t_first)
                if rest > 0:
                    time.sleep(rest)
        finally:
            camera.close()

    def close(self) -> None:
        self._stop.set()
        with self._cond:
            self._cond.notify_all()
        self.server.shutdown()
        self.server.server_close()
        if self._render.is_alive():
            self._render.join(timeout=10.0)  # out of MuJoCo and GL before the exit
