"""The board in the simulator: the real firmware on the strict virtual board, its world the
MuJoCo robot.

The PWM duties the firmware writes drive the simulated motors (through the model's motor: a
DC motor's drive in v2); its MPU-6050 driver reads the simulated IMU at the board's site as raw
registers (the sensor's offsets, noise and range, from vboard.Mpu6050); its battery ADC reads
the battery the world sets. Time is real time: the firmware's asyncio loop, its link-loss timer
and the host's trial runner all run on wall clocks, which the unix port cannot share with a
simulated one, so the world runs the physics to the wall clock's now (the soft robot simulates
about ten times faster than real time) before every sensor read and every 5 ms besides.

The world also answers, on a TCP port of its own, one JSON line per request:
  {"op": "pose"}             the ground truth: strut-end centroid (cm), yaw (rad), time (s),
                             and how far the physics was behind the wall clock (lag_s)
  {"op": "place", "attempt": N}   the robot back in place, as the person does between trials
  {"op": "state"}            the motors' drives, the IMU's true readings, the battery
A pose is the robot's at the wall clock's time of the request: a physics that fell behind (a
machine too busy for it) catches up first, and says so meanwhile about once a second with a
line {"wait": true, "lag_s": S} before the answer.
"""

from __future__ import annotations

import bisect
import json
import logging
import math
import socket
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from ..vboard import Mpu6050, VirtualBoard, VirtualBoardError

G = 9.80665
log = logging.getLogger(__name__)


_COUNT = threading.Lock()  # guards FairLock's count of waiters


class FairLock:
    """A re-entrant lock that a thread holding it briefly, again and again, hands over: the
    stepping loop takes it for each 1-ms chunk of physics, and without `yield_to_waiters`
    between chunks a thread waiting for it (a pose, a place, a camera frame) could wait for
    the whole catch-up, since a thread that releases a lock and takes it again at once wins
    it over one that must first wake up."""

    def __init__(self) -> None:
        self._lock = threading.RLock()
        self._waiting = 0

    def __enter__(self) -> FairLock:
        if self._lock.acquire(blocking=False):  # the common case: nobody holds it
            return self
        with _COUNT:
            self._waiting += 1
        try:
            self._lock.acquire()
        finally:
            with _COUNT:
                self._waiting -= 1
        return self

    def __exit__(self, *exc: object) -> None:
        self._lock.release()

    def yield_to_waiters(self) -> None:
        """Let a thread that waits for the lock take it (call it without holding the lock)."""
        while self._waiting:
            time.sleep(0.0005)


class SimBoard(VirtualBoard):
    """A VirtualBoard whose world is a simulated robot (variant, seed, params)."""

    def __init__(
        self,
        root: str | Path,
        variant: str = "intact",
        seed: int = 0,
        params=None,
        board: str | None = None,
        world_port: int = 0,
        **kwargs: Any,
    ) -> None:
        from .models import DEFAULT_MODEL, default_params
        from .robot import SimRobot

        self.sim = SimRobot(variant, params or default_params(DEFAULT_MODEL), seed)
        self.sim.place_for(0)
        self.sim_lock = FairLock()
        self._sim_t0 = time.monotonic()
        self._sim_start = float(self.sim.data.time)
        self._reference = self.sim.markers()
        self._v2 = getattr(self.sim.params, "model", "v1") != "v1"  # v2 and v3
        imu = Mpu6050(seed=seed, sample=self._imu_sample)
        #: the motors' drives as the firmware set them: (time.monotonic(), drives), in order
        self._drive_t: list[float] = [-math.inf]
        self._drive: list[tuple[float, ...]] = [(0.0, 0.0, 0.0)]
        super().__init__(root, board, imu=imu, **kwargs)
        self.world = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.world.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            self.world.bind(("127.0.0.1", world_port))
            self.world.listen(4)
        except OSError as e:
            self.world.close()
            super().close()
            raise VirtualBoardError(
                f"--world tcp://127.0.0.1:{world_port}: cannot listen there: "
                f"{e.strerror or e} (another simulated world?); give another port"
            ) from None
        self.world_port = self.world.getsockname()[1]
        self._world_thread = threading.Thread(target=self._serve_world, daemon=True)
        self._physics_thread = threading.Thread(target=self._run_physics, daemon=True)
        #: the most the physics ran slower than the wall clock in one catch-up (0: it keeps up)
        self.behind_s = 0.0
        self._stepping = threading.Lock()  # one thread steps the physics at a time
        #: requests (a pose) waiting to step the physics themselves: the background thread
        #: hands over to them. Without it, on a machine too busy for the physics to keep up
        #: with the wall clock, the background thread, always behind, took the lock back
        #: each time before a waiting pose woke up, and the pose waited for ever
        self._wanting = 0
        self._placed = 0  # how often the robot was put back (each starts a new clock)

    # physics on the wall clock
    def lag_s(self) -> float:
        """How far the physics is behind the wall clock now (0 when it has caught up)."""
        with self.sim_lock:
            target = self._sim_start + (time.monotonic() - self._sim_t0)
            return max(0.0, target - float(self.sim.data.time))

    def _record(self, kind: str, pin: int = -1, value: float = 0.0, extra: str = "") -> None:
        """Every pin change the firmware makes is recorded (VirtualBoard); the motors' drive
        after it, with the time, too: the physics applies each drive from the moment it was
        set, however late it steps there."""
        super()._record(kind, pin, value, extra)
        drive = tuple(self.motor_drive())
        if drive != self._drive[-1]:  # the drive first: a reader goes by the times' length
            self._drive.append(drive)
            self._drive_t.append(time.monotonic())

    def advance(
        self,
        budget_s: float | None = None,
        on_wait=None,
        background: bool = False,
        until: float | None = None,
    ) -> None:
        """Run the physics up to now, with the motors driven as the firmware drove them at
        each moment (from the record of its pin changes, so a physics that fell behind the
        wall clock on a busy machine is late, never wrong).

        In slices of ten 1-ms chunks, each slice with the lock held, so that a request
        (placing the robot, a frame of the camera) waits for one slice, never for the whole
        catch-up. `budget_s`: give up after this much wall time (a sensor read takes the
        newest state there is, as a chip would, rather than stall the firmware);
        `on_wait(lag_s)`: called about once a second while catching up takes longer. One
        thread steps at a time; a second one waits for it, then goes on to now, and the
        `background` one (the physics thread) stops at its next slice for a request with no
        budget (a pose), which then steps to its own now: the pose comes however far the
        physics is behind."""
        t0 = time.monotonic()
        told = t0
        wants = budget_s is None and not background
        if wants:
            with _COUNT:
                self._wanting += 1
        try:
            while True:  # another thread may be catching up: wait for it, or for the budget
                left = 1.0 if budget_s is None else min(1.0, budget_s - (time.monotonic() - t0))
                if (
                    self._stepping.acquire(timeout=left)
                    if left > 0
                    else self._stepping.acquire(False)
                ):
                    break
                if budget_s is not None and time.monotonic() - t0 >= budget_s:
                    return
                if on_wait is not None:
                    told = time.monotonic()
                    on_wait(self.lag_s())
        finally:
            if wants:
                with _COUNT:
                    self._wanting -= 1
        try:
            with self.sim_lock:
                placed = self._placed
                target = self._sim_start + (time.monotonic() - self._sim_t0)
                if until is not None:  # a time asked for (a poll's), if it is not later
                    target = min(target, until)
            sim, data = self.sim, self.sim.data
            dt = sim.params.timestep
            scale = getattr(sim, "_omega_trial", sim._omega)
            stepped, work = 0, 0.0  # steps taken, and the wall time spent taking them
            # in 1-ms steps, each fed to the MPU-6050's low-pass filter as its internal
            # 1-kHz sampling sees the motion (the vibration is 150-230 Hz)
            chunk = max(1, round(0.001 / dt))
            while True:
                with self.sim_lock:
                    if self._placed != placed:  # the robot was put back: a new clock
                        return
                    began = time.monotonic()
                    wall = self._sim_t0 - self._sim_start  # wall time = sim time + this
                    for _ in range(10):
                        n = int((target - data.time) / dt)
                        if n <= 0:
                            break
                        # the drive at this step; a chunk ends where the drive next changes,
                        # so each change starts at the same step however the time is sliced
                        t = wall + float(data.time)
                        i = bisect.bisect_right(self._drive_t, t) - 1
                        k = min(chunk, n)
                        if i + 1 < len(self._drive_t):
                            k = min(k, max(1, math.ceil((self._drive_t[i + 1] - t) / dt - 1e-9)))
                        data.ctrl[:3] = np.multiply(self._drive[i], scale)
                        sim._steps(k, last=True)  # the sensors in the step read only
                        acc, gyro = sim.imu()
                        self.imu.feed(k * dt, acc / G, np.degrees(gyro))
                        stepped += k
                    else:
                        n = 1
                    work += time.monotonic() - began
                if n <= 0:
                    # slower than real time by this much while it stepped, if at all (the
                    # time a place or a camera frame held the lock is not the physics')
                    self.behind_s = max(self.behind_s, work - stepped * dt)
                    return
                self.sim_lock.yield_to_waiters()
                now = time.monotonic()
                if budget_s is not None and now - t0 > budget_s:
                    return
                if background and self._wanting:
                    return  # a pose waits: it steps on from here itself
                if on_wait is not None and now - told > 1.0:
                    told = now
                    on_wait(self._sim_start + (now - self._sim_t0) - float(data.time))
        finally:
            self._stepping.release()

    def _run_physics(self) -> None:
        while not self._stop.is_set():
            if not self._wanting:
                self.advance(background=True)
            time.sleep(0.005)

    def _imu_sample(self) -> tuple[np.ndarray, np.ndarray]:
        self.advance(budget_s=0.005)
        with self.sim_lock:
            acc, gyro = self.sim.imu()
        return acc / G, np.degrees(gyro)

    def pose(self, on_wait=None, at: float | None = None) -> dict[str, float]:
        """The ground truth now, or at `at` (this machine's monotonic clock) if that is
        earlier: the physics caught up to that time first (on_wait(lag) about once a second
        while that takes long), and how far behind the wall clock it was."""
        from .geometry import planar_yaw

        lag = self.lag_s()
        until = None
        if at is not None:
            with self.sim_lock:
                until = max(self._sim_start, self._sim_start + (at - self._sim_t0))
        self.advance(on_wait=on_wait, until=until)
        with self.sim_lock:
            now = self.sim.markers()
            c = now[:, :2].mean(0) * 100.0
            return {
                "t_s": float(self.sim.data.time),
                "x_cm": float(c[0]),
                "y_cm": float(c[1]),
                "yaw_rad": planar_yaw(self._reference, now),
                "z_cm": float(now[:, 2].mean() * 100.0),
                "lag_s": lag,
            }

    def place(self, attempt: int) -> None:
        """The robot back in place: what the person does between trials (motors are off)."""
        with self.sim_lock:
            self.sim.place_for(attempt)
            self._reference = self.sim.markers()
            self._sim_t0 = time.monotonic()
            self._sim_start = float(self.sim.data.time)
            self._placed += 1
            # the physics never steps before now again: the drives before it are done with
            i = bisect.bisect_right(self._drive_t, self._sim_t0) - 1
            self._drive_t[: i + 1] = [-math.inf]
            del self._drive[:i]

    def state(self) -> dict[str, Any]:
        self.advance(budget_s=0.05)
        with self.sim_lock:
            acc, gyro = self.sim.imu()
            rotor = [
                self.sim.model.jnt_dofadr[j]
                for j in range(self.sim.model.njnt)
                if self.sim.model.jnt_type[j] == 3
            ]
            return {
                "drive": self.motor_drive(),
                "energised": self.energised(),
                "rotor_hz": [float(self.sim.data.qvel[d]) / (2 * math.pi) for d in rotor],
                "accel_g": (acc / G).tolist(),
                "gyro_rad_s": gyro.tolist(),
                "battery_v": self.battery_v,
                "behind_s": self.behind_s,
                "lag_s": self.lag_s(),
            }

    # the world's service
    def _serve_world(self) -> None:
        self.world.settimeout(0.2)
        while not self._stop.is_set():
            try:
                conn, _ = self.world.accept()
            except OSError:
                continue
            threading.Thread(target=self._client, args=(conn,), daemon=True).start()

    def _client(self, conn: socket.socket) -> None:
        f = conn.makefile("rwb")
        try:
            for line in f:
                try:
                    req = json.loads(line)
                    op = req.get("op")
                    if op == "pose":

                        def waiting(lag: float) -> None:
                            f.write(json.dumps({"wait": True, "lag_s": lag}).encode() + b"\n")
                            f.flush()

                        at = req.get("at")
                        if at is not None and not (
                            isinstance(at, int | float) and math.isfinite(at)
                        ):
                            raise ValueError(f"at must be a finite number, got {at!r}")
                        answer: Any = self.pose(on_wait=waiting, at=at)
                    elif op == "place":
                        self.place(int(req.get("attempt", 0)))
                        answer = {"ok": True}
                    elif op == "state":
                        answer = self.state()
                    else:
                        answer = {"error": f"unknown op {op!r}: pose, place, state"}
                except (ValueError, TypeError, AttributeError) as e:
                    answer = {"error": str(e)}
                f.write(json.dumps(answer).encode() + b"\n")
                f.flush()
        except OSError:
            pass
        finally:
            conn.close()

    def _start_clock(self) -> None:
        """The physics' time starts with the wall clock's now, when the board starts (what
        came before, the interpreter's start or the camera's calibration, is no lag)."""
        with self.sim_lock:
            self._sim_t0 = time.monotonic()
            self._sim_start = float(self.sim.data.time)
            self._placed += 1

    def start(self) -> SimBoard:
        self._start_clock()
        self._world_thread.start()
        self._physics_thread.start()
        super().start()
        return self

    def serve(self) -> None:
        self._start_clock()
        self._world_thread.start()
        self._physics_thread.start()
        super().serve()

    def close(self) -> None:
        self._stop.set()
        # the physics thread must be out of MuJoCo before anything is torn down: a daemon
        # thread still stepping while the interpreter exits frees the model under it
        if (
            self._physics_thread.is_alive()
            and self._physics_thread is not threading.current_thread()
        ):
            self._physics_thread.join(timeout=5.0)
        super().close()
        self.world.close()


class WorldClient:
    """A client of a SimBoard's world service (tcp://127.0.0.1:PORT).

    A world whose physics fell behind the wall clock (a busy machine) catches up before it
    says where the robot is, and says meanwhile, about once a second, how far behind it is:
    the client waits as long as those lines come, says so (`on_wait`, by default a warning
    every 5 s), and gives up with a TrackingLost only when the world is silent for
    `timeout_s`."""

    def __init__(self, url: str, timeout_s: float = 5.0, on_wait=None) -> None:
        from ..vboard import parse_listen

        self.url = url
        self.timeout_s = timeout_s
        self.on_wait = on_wait if on_wait is not None else _warn_every(5.0)
        host, port = parse_listen(url)
        try:
            self.sock = socket.create_connection((host, port), timeout=timeout_s)
        except OSError as e:
            from ..trackers import TrackingLost

            raise TrackingLost(f"no simulated world answers at {url}: {e}") from None
        self.f = self.sock.makefile("rwb")

    def ask(self, **req: Any) -> dict[str, Any]:
        from ..trackers import TrackingLost

        try:
            self.f.write(json.dumps(req).encode() + b"\n")
            self.f.flush()
            while True:
                line = self.f.readline()
                if not line:
                    raise TrackingLost(
                        f"the simulated world at {self.url} closed its connection (did "
                        "tensegrity sim board stop?)"
                    )
                answer = json.loads(line)
                if not answer.get("wait"):
                    return answer
                self.on_wait(float(answer.get("lag_s", 0.0)))
        except TimeoutError:
            raise TrackingLost(
                f"the simulated world at {self.url} said nothing for {self.timeout_s:g} s "
                f"about {req.get('op')!r} (is tensegrity sim board still running?)"
            ) from None
        except OSError as e:
            raise TrackingLost(f"the simulated world at {self.url}: {e.strerror or e}") from None

    def close(self) -> None:
        self.sock.close()


def _warn_every(period_s: float):
    """on_wait for a WorldClient: a warning at most every period_s, saying how far behind."""
    last = [-float("inf")]

    def warn(lag_s: float) -> None:
        now = time.monotonic()
        if now - last[0] >= period_s:
            last[0] = now
            log.warning(
                "the simulated world is %.1f s behind real time (the machine is busy); "
                "waiting while it catches up",
                lag_s,
            )

    return warn
