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
  {"op": "pose"}             the ground truth: strut-end centroid (cm), yaw (rad), time (s)
  {"op": "place", "attempt": N}   the robot back in place, as the person does between trials
  {"op": "state"}            the motors' drives, the IMU's true readings, the battery
"""

from __future__ import annotations

import json
import math
import socket
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from ..vboard import Mpu6050, VirtualBoard

G = 9.80665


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
        self.sim_lock = threading.RLock()
        self._sim_t0 = time.monotonic()
        self._sim_start = float(self.sim.data.time)
        self._reference = self.sim.markers()
        self._v2 = getattr(self.sim.params, "model", "v1") != "v1"  # v2 and v3
        imu = Mpu6050(seed=seed, sample=self._imu_sample)
        super().__init__(root, board, imu=imu, **kwargs)
        self.world = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.world.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.world.bind(("127.0.0.1", world_port))
        self.world.listen(4)
        self.world_port = self.world.getsockname()[1]
        self._world_thread = threading.Thread(target=self._serve_world, daemon=True)
        self._physics_thread = threading.Thread(target=self._run_physics, daemon=True)
        self.behind_s = 0.0  # how far the physics fell behind the wall clock, at worst

    # physics on the wall clock
    def advance(self) -> None:
        """Run the physics up to now, with the motors at what the firmware drives them."""
        with self.sim_lock:
            drive = np.array(self.motor_drive(), dtype=float)
            scale = self.sim._omega_trial if hasattr(self.sim, "_omega_trial") else self.sim._omega
            self.sim.data.ctrl[:3] = drive * scale
            target = self._sim_start + (time.monotonic() - self._sim_t0)
            dt = self.sim.params.timestep
            n = int((target - self.sim.data.time) / dt)
            if n > 0:
                t = time.monotonic()
                # in 1-ms steps, each fed to the MPU-6050's low-pass filter as its internal
                # 1-kHz sampling sees the motion (the vibration is 150-230 Hz)
                chunk = max(1, round(0.001 / dt))
                done = 0
                while done < n:
                    k = min(chunk, n - done)
                    self.sim._steps(k, last=True)  # the sensors in the step read only
                    done += k
                    acc, gyro = self.sim.imu()
                    self.imu.feed(k * dt, acc / G, np.degrees(gyro))
                self.behind_s = max(self.behind_s, (time.monotonic() - t) - n * dt)

    def _run_physics(self) -> None:
        while not self._stop.is_set():
            self.advance()
            time.sleep(0.005)

    def _imu_sample(self) -> tuple[np.ndarray, np.ndarray]:
        self.advance()
        with self.sim_lock:
            acc, gyro = self.sim.imu()
        return acc / G, np.degrees(gyro)

    def pose(self) -> dict[str, float]:
        from .geometry import planar_yaw

        self.advance()
        with self.sim_lock:
            now = self.sim.markers()
            c = now[:, :2].mean(0) * 100.0
            return {
                "t_s": float(self.sim.data.time),
                "x_cm": float(c[0]),
                "y_cm": float(c[1]),
                "yaw_rad": planar_yaw(self._reference, now),
                "z_cm": float(now[:, 2].mean() * 100.0),
            }

    def place(self, attempt: int) -> None:
        """The robot back in place: what the person does between trials (motors are off)."""
        with self.sim_lock:
            self.sim.place_for(attempt)
            self._reference = self.sim.markers()
            self._sim_t0 = time.monotonic()
            self._sim_start = float(self.sim.data.time)

    def state(self) -> dict[str, Any]:
        self.advance()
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
                        answer: Any = self.pose()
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

    def start(self) -> SimBoard:
        super().start()
        self._world_thread.start()
        self._physics_thread.start()
        return self

    def serve(self) -> None:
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
    """A client of a SimBoard's world service (tcp://127.0.0.1:PORT)."""

    def __init__(self, url: str, timeout_s: float = 5.0) -> None:
        from ..vboard import parse_listen

        host, port = parse_listen(url)
        try:
            self.sock = socket.create_connection((host, port), timeout=timeout_s)
        except OSError as e:
            from ..trackers import TrackingLost

            raise TrackingLost(f"no simulated world answers at {url}: {e}") from None
        self.f = self.sock.makefile("rwb")

    def ask(self, **req: Any) -> dict[str, Any]:
        self.f.write(json.dumps(req).encode() + b"\n")
        self.f.flush()
        line = self.f.readline()
        if not line:
            from ..trackers import TrackingLost

            raise TrackingLost("the simulated world closed its connection")
        return json.loads(line)

    def close(self) -> None:
        self.sock.close()
