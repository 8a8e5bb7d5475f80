"""Where frames come from. Every source gives (t, frame): t on the host's monotonic clock (the
middle of the frame's exposure, as well as it can be known), frame BGR uint8; None at the end.

- a V4L2 webcam: an index (0) or a device path (/dev/video0), through cv2.VideoCapture, asked
  for MJPEG at the configured size and rate. The driver's timestamps do not reach Python, so a
  frame's time is when it was read less `latency_s` (half the exposure plus the transfer:
  about 30 ms for a USB webcam at 30 fps; `tensegrity camera check` shows the rate).
- an MJPEG stream over HTTP (http://...), as IP webcams and the simulated board's camera serve
  it; a part's X-Timestamp header, when present, is its exposure's middle on the sender's
  monotonic clock (the same clock when both run on one machine).
- a video file: its own timestamps (offline measurement of a recorded trial).
- a folder of images (calibration views), in name order, one per 1/30 s.
"""

from __future__ import annotations

import os
import socket
import time
import urllib.parse
from pathlib import Path

import numpy as np

from . import VisionError, load_cv2

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")


class CaptureSource:
    live = True

    def __init__(
        self,
        device,
        width: int | None = None,
        height: int | None = None,
        fps: float | None = None,
        latency_s: float = 0.03,
        clock=time.monotonic,
    ):
        cv2 = load_cv2()
        self.cv2 = cv2
        self.device = device
        self.latency_s = latency_s
        self.clock = clock
        self.cap = cv2.VideoCapture(device)
        if not self.cap.isOpened():
            raise VisionError(
                f"cannot open the camera {device!r} (is it plugged in, and "
                "readable by this user: the video group?)"
            )
        self.cap.set(cv2.CAP_PROP_FOURCC, cv2.VideoWriter_fourcc(*"MJPG"))
        if width and height:
            self.cap.set(cv2.CAP_PROP_FRAME_WIDTH, width)
            self.cap.set(cv2.CAP_PROP_FRAME_HEIGHT, height)
        if fps:
            self.cap.set(cv2.CAP_PROP_FPS, fps)

    def read(self):
        ok, frame = self.cap.read()
        if not ok:
            return None
        return self.clock() - self.latency_s, frame

    def close(self) -> None:
        self.cap.release()


class VideoFileSource:
    """A recorded video: frames at their own times (s from the file's start), not live."""

    live = False

    def __init__(self, path: str | Path) -> None:
        cv2 = load_cv2()
        self.cv2 = cv2
        self.cap = cv2.VideoCapture(str(path))
        if not self.cap.isOpened():
            raise VisionError(f"cannot read the video {path} (a format OpenCV's FFmpeg reads?)")
        self.fps = self.cap.get(cv2.CAP_PROP_FPS) or 30.0
        self._n = 0

    def read(self):
        ok, frame = self.cap.read()
        if not ok:
            return None
        t = self._n / self.fps
        self._n += 1
        return t, frame

    def close(self) -> None:
        self.cap.release()


class FolderSource:
    live = False

    def __init__(self, path: str | Path, period_s: float = 1 / 30) -> None:
        self.cv2 = load_cv2()
        try:
            self.files = sorted(
                p for p in Path(path).iterdir() if p.suffix.lower() in IMAGE_SUFFIXES
            )
        except OSError as e:
            why = "permission denied" if isinstance(e, PermissionError) else e.strerror or e
            raise VisionError(f"the folder {path} cannot be read: {why}") from None
        if not self.files:
            raise VisionError(f"{path} holds no images ({', '.join(IMAGE_SUFFIXES)})")
        self.period_s = period_s
        self._i = 0

    def read(self):
        while self._i < len(self.files):
            path = self.files[self._i]
            self._i += 1
            if not os.access(path, os.R_OK):
                raise VisionError(f"{path} cannot be read: permission denied")
            frame = self.cv2.imread(str(path), self.cv2.IMREAD_COLOR)
            if frame is None:
                raise VisionError(f"{path} is not an image OpenCV can read")
            return (self._i - 1) * self.period_s, frame
        return None

    def close(self) -> None:
        pass


class MjpegSource:
    """multipart/x-mixed-replace JPEG frames over HTTP/1.0 (what IP webcams serve)."""

    live = True

    def __init__(
        self, url: str, timeout_s: float = 2.0, clock=time.monotonic, read_timeout_s: float = 10.0
    ) -> None:
        self.cv2 = load_cv2()
        self.url = url
        self.clock = clock
        u = urllib.parse.urlsplit(url)
        if u.scheme != "http" or not u.hostname:
            raise VisionError(f"an MJPEG stream is an http:// URL, got {url!r}")
        try:
            self.sock = socket.create_connection((u.hostname, u.port or 80), timeout=timeout_s)
        except OSError as e:
            raise VisionError(f"cannot connect to the camera stream {url}: {e}") from None
        self.sock.settimeout(read_timeout_s)  # a stream silent this long has stopped
        self.file = self.sock.makefile("rb")
        path = u.path or "/"
        if u.query:
            path += "?" + u.query
        self.sock.sendall(f"GET {path} HTTP/1.0\r\nHost: {u.hostname}\r\n\r\n".encode())
        status = self.file.readline().decode("latin-1").strip()
        if " 200 " not in status + " ":
            raise VisionError(f"the camera stream {url} answered {status!r}")
        headers = self._headers()
        ctype = headers.get("content-type", "")
        if "multipart" not in ctype or "boundary=" not in ctype:
            raise VisionError(f"{url} is no MJPEG stream (Content-Type {ctype!r})")
        self.boundary = ctype.split("boundary=", 1)[1].strip().strip('"').encode()

    def _headers(self) -> dict[str, str]:
        out = {}
        while True:
            line = self.file.readline()
            if not line:
                raise EOFError
            line = line.decode("latin-1").strip()
            if not line:
                return out
            key, _, value = line.partition(":")
            out[key.strip().lower()] = value.strip()

    def read(self):
        try:
            while True:
                line = self.file.readline()
                if not line:
                    return None
                if line.strip().lstrip(b"-") == self.boundary.lstrip(b"-"):
                    break
            headers = self._headers()
            n = int(headers["content-length"])
            data = self.file.read(n)
        except (EOFError, OSError, KeyError, ValueError):
            return None
        t_read = self.clock()
        frame = self.cv2.imdecode(np.frombuffer(data, np.uint8), self.cv2.IMREAD_COLOR)
        if frame is None:
            return self.read()  # a torn frame: the next one
        t = float(headers["x-timestamp"]) if "x-timestamp" in headers else t_read
        return t, frame

    def close(self) -> None:
        try:
            self.sock.close()
        except OSError:
            pass


def open_source(device, width=None, height=None, fps=None, latency_s: float = 0.03):
    """A source from the config's `device`: an index, /dev/videoN, http://..., a video file or
    a folder of images."""
    if isinstance(device, int) or (isinstance(device, str) and device.isdigit()):
        return CaptureSource(int(device), width, height, fps, latency_s)
    text = str(device)
    if text.startswith("http://"):
        return MjpegSource(text)
    if text.startswith("/dev/"):
        return CaptureSource(text, width, height, fps, latency_s)
    path = Path(text)
    if path.is_dir():
        return FolderSource(path)
    if path.is_file():
        return VideoFileSource(path)
    raise VisionError(
        f"camera device {device!r} is no camera index, /dev/video path, http:// stream, "
        "video file or folder of images"
    )
