"""Firmware in the loop, measured: odometry against ground truth, learning on it, link cuts and
a faulty link.

    python benchmarks/firmware_in_the_loop.py odometry [--gaits 100]
    python benchmarks/firmware_in_the_loop.py learning [--runs 10]
    python benchmarks/firmware_in_the_loop.py link-loss [--cuts 100]
    python benchmarks/firmware_in_the_loop.py faulty [--frames 100000] [--commands 2000]

odometry and learning run the firmware's own MPU-6050 driver and odometry (firmware/strut, the
same files, under CPython with micropython's decorators as no-ops: all their arithmetic is on
integers, which CPython and MicroPython agree on) fed by the simulated IMU at 200 Hz through
the MPU-6050 register model, so that 100 gaits and 2 x 10 learning runs take minutes instead of
real time. link-loss and faulty run the real firmware on the unix port (tensegrity.sim.board).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
import types
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
ROOT = Path(__file__).resolve().parents[1]

import numpy as np  # noqa: E402


def firmware_modules():
    """firmware/strut's mpu6050 and odometry under CPython."""
    if "micropython" not in sys.modules:
        shim = types.ModuleType("micropython")
        shim.native = shim.viper = lambda f: f
        shim.const = lambda x: x
        sys.modules["micropython"] = shim
    sys.path.insert(0, str(ROOT / "firmware" / "strut"))
    import mpu6050
    import odometry

    return mpu6050, odometry


class ImuBus:
    """An I2C bus with the register model of an MPU-6050 whose readings are the simulator's."""

    def __init__(self, model) -> None:
        self.model = model

    def readfrom_mem_into(self, addr, reg, buf):
        data = self.model.read(reg, len(buf))
        for i in range(len(buf)):
            buf[i] = data[i]

    def writeto_mem(self, addr, reg, buf):
        self.model.write(reg, bytes(buf))


class ImuSimDriver:
    """A simulated robot whose board integrates its IMU at 200 Hz with the firmware's code."""

    def __init__(self, sim, seed: int) -> None:
        from tensegrity.robots.sim import SimDriver
        from tensegrity.vboard import Mpu6050

        mpu6050, odometry = firmware_modules()
        self.driver = SimDriver(sim)
        self.sim = sim
        self.model = Mpu6050(seed=seed, sample=self._sample)
        self.imu = mpu6050.MPU6050(ImuBus(self.model))
        self.odo = odometry.Odometry()
        self.period = 0.005

    def _sample(self):
        acc, gyro = self.sim.imu()
        return acc / 9.80665, np.degrees(gyro)

    def _run(self, seconds: float, drive: bool = True) -> None:
        """The physics on by `seconds` in 1-ms steps, each one internal sample of the chip's
        1-kHz low-pass filter (DLPF_CFG 3, 44 Hz, as the firmware sets it)."""
        for _ in range(max(1, round(seconds / 0.001))):
            if drive:
                self.driver.hold(0.001)
            else:
                self.sim._step(0.001)
            acc, gyro = self._sample()
            self.model.feed(0.001, acc, gyro)

    def _imu_step(self) -> None:
        self.imu.read()
        i = self.imu
        self.odo.update(
            i.accel_mg(0),
            i.accel_mg(1),
            i.accel_mg(2),
            i.gyro_mrad_s(0),
            i.gyro_mrad_s(1),
            i.gyro_mrad_s(2),
            int(self.period * 1e6),
        )

    # the robot interface, as RobotTrials uses it
    def now(self) -> float:
        return self.driver.now()

    def reset_for_trial(self, attempt: int) -> None:
        self.driver.reset_for_trial(attempt)
        self.imu.calibrate(100, wait=lambda: self._run(self.period, drive=False))  # at rest
        for _ in range(60):  # the gravity estimate settles
            self._run(self.period, drive=False)
            self._imu_step()
        self.odo.reset()

    def set_speeds(self, x) -> None:
        self.driver.set_speeds(x)

    def hold(self, seconds: float) -> None:
        for _ in range(max(1, round(seconds / self.period))):
            self._run(self.period)
            self._imu_step()

    def stop(self) -> None:
        self.driver.stop()

    def close(self) -> None:
        self.driver.close()


class OdometryTracker:
    live = True

    def __init__(self, driver: ImuSimDriver) -> None:
        self.driver = driver

    def pose(self):
        from tensegrity.trackers import Pose

        o = self.driver.odo
        return Pose(self.driver.now(), o.x_um / 1e4, o.y_um / 1e4, o.yaw_urad / 1e6)

    def close(self) -> None:
        pass


def odometry(gaits: int) -> None:
    from tensegrity.sim.robot import SimRobot, planar_yaw
    from tensegrity.trial import TRIAL_S

    sim = SimRobot("intact", seed=7)
    drv = ImuSimDriver(sim, seed=7)
    rng = np.random.default_rng(0)
    d_err, y_err, d_true = [], [], []
    for k in range(gaits):
        x = rng.uniform(size=3)
        drv.reset_for_trial(k)
        start = sim.markers()
        drv.set_speeds(x)
        drv.hold(TRIAL_S)
        drv.stop()
        end = sim.markers()
        true_d = float(np.linalg.norm(end[:, :2].mean(0) - start[:, :2].mean(0))) * 100
        odo_d = float(np.hypot(drv.odo.x_um, drv.odo.y_um)) / 1e4
        true_yaw = planar_yaw(start, end)
        odo_yaw = drv.odo.yaw_urad / 1e6
        d_true.append(true_d)
        d_err.append(abs(odo_d - true_d))
        y_err.append(abs((odo_yaw - true_yaw + np.pi) % (2 * np.pi) - np.pi))
    d_err, y_err, d_true = map(np.array, (d_err, y_err, d_true))
    print(f"odometry over {gaits} random 3-s gaits (intact robot, the firmware's code, 200 Hz):")
    print(
        f"  true distance       median {np.median(d_true):6.2f} cm, 90th pct "
        f"{np.percentile(d_true, 90):6.2f} cm"
    )
    print(
        f"  |distance error|    median {np.median(d_err):6.2f} cm, 90th pct "
        f"{np.percentile(d_err, 90):6.2f} cm"
    )
    print(
        f"  |yaw error|         median {np.median(y_err):6.3f} rad, 90th pct "
        f"{np.percentile(y_err, 90):6.3f} rad"
    )


def learning(runs: int, trials: int = 30) -> None:
    from tensegrity.learn import get_profile, make_optimizer, recommend
    from tensegrity.rigs import SimTrials
    from tensegrity.robots.sim import SimDriver
    from tensegrity.sim.robot import SimRobot
    from tensegrity.trackers.sim import SimTracker
    from tensegrity.trial import RobotTrials

    results = {"ground truth": [], "IMU odometry": []}
    for run in range(runs):
        for name in results:
            sim = SimRobot("intact", seed=100 + run)
            if name == "ground truth":
                d = SimDriver(sim)
                source = RobotTrials(d, SimTracker(d), "sim:intact")
            else:
                d = ImuSimDriver(sim, seed=100 + run)
                source = RobotTrials(d, OdometryTracker(d), "sim:intact+imu")
            opt = make_optimizer("bo-prior", get_profile("paper"), seed=run)
            for attempt in range(trials):
                x = opt.ask()
                opt.tell(x, source.run(x, attempt).speed_cm_s)
            rec = recommend(opt, get_profile("paper"))
            truth = SimTrials("intact", 5000 + run, params=sim.params)
            true_speed = np.mean([truth.run(rec.x, 10_000 + k).speed_cm_s for k in range(5)])
            results[name].append((opt.best()[1], true_speed))
    print(f"learning, BO with prior, {runs} runs of {trials} trials each, same seeds:")
    for name, r in results.items():
        a = np.array(r)
        print(
            f"  {name:13s} best trial as measured {np.median(a[:, 0]):6.2f} cm/s; its "
            f"recommended gait's true speed {np.median(a[:, 1]):6.2f} cm/s "
            f"[{np.percentile(a[:, 1], 25):.2f}, {np.percentile(a[:, 1], 75):.2f}]"
        )


def link_loss(cuts: int) -> None:
    import subprocess
    import tempfile

    from tensegrity.robots.strut import StrutRobot
    from tensegrity.sim.board import SimBoard
    from tensegrity.vboard import prepare_root

    rng = np.random.default_rng(1)
    root = prepare_root(Path(tempfile.mkdtemp()) / "b", "tinypico", "tcp://127.0.0.1:0")
    import json

    cfg = json.loads((root / "strut" / "config.json").read_text())
    import socket

    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    cfg["tcp_port"] = port
    (root / "strut" / "config.json").write_text(json.dumps(cfg))
    board = SimBoard(root, "intact", seed=1).start()
    url = f"socket://127.0.0.1:{port}"
    time.sleep(2)
    latencies, reported = [], 0
    ways = ("close", "silence", "sigkill")
    try:
        for k in range(cuts):
            how = ways[k % 3]
            run_s = float(rng.uniform(0.1, 2.5))
            if how == "sigkill":
                code = (
                    "from tensegrity.robots.strut import StrutRobot\n"
                    f"r = StrutRobot({url!r}, ttl_ms=20000)\nr.set_speeds([0.9, 0.1, 0.9])\n"
                    "print('running', flush=True)\nr.hold(60)\n"
                )
                proc = subprocess.Popen(
                    [sys.executable, "-c", code], stdout=subprocess.PIPE, text=True
                )
                proc.stdout.readline()
                time.sleep(run_s)
                cut = board.now()
                proc.kill()
                proc.wait()
            else:
                r = StrutRobot(url, ttl_ms=20000)
                r.set_speeds(list(rng.uniform(size=3)))
                r.hold(run_s)
                cut = board.now()
                if how == "close":
                    r.port.close()
            time.sleep(0.6)
            last = max(
                [e.t_s for e in board.events if e.t_s >= cut and any(e.energised)], default=cut
            )
            latencies.append(last - cut if not any(board.energised()) else float("inf"))
            back = StrutRobot(url)
            back.hold(0.15)
            reported += any(f.fields()["code"] == 1 for f in back.faults)
            back.close()
            if how == "silence":
                r.port.close()
    finally:
        board.close()
    lat = np.array(latencies)
    print(
        f"link cut at {cuts} random moments of running gaits (socket closed, host silent, host "
        "SIGKILLed, in turn):"
    )
    print(
        f"  motors stopped within the 250-ms link timeout (+ one 2-ms poll): "
        f"{int((lat <= 0.255).sum())} of {cuts}; latency median {np.median(lat) * 1e3:.0f} ms, "
        f"max {lat.max() * 1e3:.0f} ms"
    )
    print(f"  the link loss reported when the link came back: {reported} of {cuts}")


def faulty(frames: int, commands: int) -> None:
    from tensegrity.link.codec import StreamDecoder, encode
    from tensegrity.link.faulty import FaultModel

    rng = np.random.default_rng(3)
    sent, stream = set(), []
    for k in range(frames):
        if k % 2:
            f = encode(
                "set_speeds",
                k & 0xFF,
                m1=float(rng.uniform(-1, 1)),
                m2=0.0,
                m3=0.0,
                ttl_ms=int(rng.integers(0, 60000)),
            )
        else:
            f = encode("heartbeat", k & 0xFF, host_ms=int(rng.integers(0, 2**32)))
        sent.add(f)
        stream.append(f)
    model = FaultModel(ber=1e-4, burst=1e-3, seed=4)
    dec = StreamDecoder()
    from tensegrity.link.codec import encode_raw

    accepted = bad = lost_clean = worst_run = run = 0
    for f in stream:
        bursts = model.faults["burst"]
        damaged = model.damage(f)
        if model.faults["burst"] != bursts:
            run = 0  # a new burst: count the clean frames it costs after it
        got = dec.feed(damaged)
        for m in got:
            accepted += 1
            again = encode_raw(m.name, m.seq, m.raw_dict())
            bad += again not in sent
        if damaged == f and not any(encode_raw(m.name, m.seq, m.raw_dict()) == f for m in got):
            lost_clean += 1  # a frame no fault touched, lost: a burst's bytes joined it
            run += 1
            worst_run = max(worst_run, run)
        elif damaged == f:
            run = 0
    print(
        f"faulty link, codec: {frames} frames at a bit-error rate of 1e-4 with "
        f"{model.faults['burst']} garbage bursts ({model.faults['ber']} bits flipped):"
    )
    print(
        f"  accepted {accepted} ({accepted / frames:.2%}), corrupted frames accepted: {bad}; "
        f"dropped by CRC {dec.counters['crc']}, framing {dec.counters['framing']}"
    )
    print(
        f"  frames no fault touched, lost after a burst (its bytes joined them): {lost_clean}; "
        f"at most {worst_run} in a row: the decoder resynchronises within one frame"
    )
    board_commands(commands)


def board_commands(n: int) -> None:
    import socket
    import tempfile

    from tensegrity.robots.strut import StrutRobot
    from tensegrity.vboard import VirtualBoard, prepare_root

    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    root = prepare_root(Path(tempfile.mkdtemp()) / "b", "virtual", f"tcp://127.0.0.1:{port}")
    board = VirtualBoard(root).start()
    time.sleep(2)
    url = f"faulty://127.0.0.1:{port}?ber=1e-4&burst=1e-3&dup=1e-3&delay=1e-3&seed=5"
    robot = StrutRobot(url)
    start = len(board.events)
    sent, tried = [], []
    t0 = time.monotonic()
    for k in range(n):
        duty = 1000 + 13 * (k % 4000)
        v = (duty / 65535 + 1) / 2
        tried.append(duty)
        try:
            robot.set_speeds([v, 0.5, 0.5])
            sent.append(duty)
        except Exception:  # noqa: BLE001 - lost after its retries (it may still have run)
            pass
        if k % 50 == 0:
            robot.stop()
    robot.stop()
    wall = time.monotonic() - t0
    applied = [
        int(e.value)
        for e in board.events[start:]
        if e.kind == "duty"
        and e.pin == board.profile.motor_pins[0][0]
        and e.value
        # 65535: the kick-start of a motor starting from rest (after each stop), not a command
        and e.value != 65535
    ]
    runs = [a for i, a in enumerate(applied) if i == 0 or applied[i - 1] != a]
    nearest = [min(tried, key=lambda s, a=a: abs(s - a)) for a in runs]
    twice = len(runs) - len(set(runs))
    print(
        f"faulty link, the real firmware: {n} set_speeds in {wall:.0f} s through faulty:// "
        f"(BER 1e-4, bursts, duplicates, delays): {len(sent)} acknowledged, "
        f"{robot.sender.retransmissions} retries"
    )
    # a command's duty is below the one before only where the 4000-step ramp starts over
    backwards = sum(
        1 for a, b in zip(nearest, nearest[1:], strict=False) if b < a and a - b < 40000
    )
    print(f"  commands executed twice: {twice}; out of order: {backwards}")
    robot.close()
    board.close()


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("what", choices=["odometry", "learning", "link-loss", "faulty"])
    ap.add_argument("--gaits", type=int, default=100)
    ap.add_argument("--runs", type=int, default=10)
    ap.add_argument("--cuts", type=int, default=100)
    ap.add_argument("--frames", type=int, default=100_000)
    ap.add_argument("--commands", type=int, default=2000)
    a = ap.parse_args()
    t = time.monotonic()
    if a.what == "odometry":
        odometry(a.gaits)
    elif a.what == "learning":
        learning(a.runs)
    elif a.what == "link-loss":
        link_loss(a.cuts)
    else:
        faulty(a.frames, a.commands)
    print(f"({time.monotonic() - t:.0f} s)")


if __name__ == "__main__":
    main()
