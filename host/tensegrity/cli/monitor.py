"""tensegrity monitor: a strut board's live telemetry, once a second."""

from __future__ import annotations

import argparse
import time

from .args import port_url, seconds_at_most


def add_parser(sub) -> None:
    mon = sub.add_parser("monitor", help="show a strut board's live telemetry, once a second")
    mon.add_argument(
        "--port", required=True, type=port_url, help="serial port or pyserial URL of the board"
    )
    mon.add_argument(
        "--seconds",
        type=seconds_at_most("--seconds", 1e9),
        default=None,
        help="stop after this long (default: until Ctrl-C)",
    )
    mon.set_defaults(run=run)


def run(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
    from ..robots.strut import StrutRobot, imu_reading

    robot = StrutRobot(args.port)
    info = robot.info or {}
    print(
        f"board {info.get('board')!r} id {info.get('board_id', 0):#x}, protocol "
        f"{info.get('protocol')}, firmware {info.get('fw_major')}.{info.get('fw_minor')}."
        f"{info.get('fw_patch')}, {info.get('n_motors')} motors, signed commands "
        f"{ {True: 'on', False: 'off', None: 'unknown (protocol 1.0)'}[info.get('signing')] }"
    )
    end = None if args.seconds is None else time.monotonic() + args.seconds
    try:
        while end is None or time.monotonic() < end:
            counts = robot.message_counts.copy()
            t0 = time.monotonic()
            robot.hold(1.0)  # heartbeats keep the board's link alive while we watch
            dt = time.monotonic() - t0
            rate = (robot.message_counts["telemetry"] - counts["telemetry"]) / dt
            t = robot.telemetry.fields() if robot.telemetry is not None else None
            bad = {k: v for k, v in robot.decoder.counters.items() if v and k != "frames"}
            line = f"{rate:6.1f} telemetry frames/s"
            if t is not None:
                if imu_reading(robot.telemetry):
                    line += (
                        f"  acc {t['ax']:+.2f} {t['ay']:+.2f} {t['az']:+.2f} g"
                        f"  gyro {t['gx']:+.2f} {t['gy']:+.2f} {t['gz']:+.2f} rad/s"
                    )
                else:
                    line += "  no IMU reading"
                line += (
                    f"  yaw {t['yaw']:+.3f}  odo {t['odo_x']:+.3f} {t['odo_y']:+.3f} m"
                    f"  motors {t['m1']:+.2f} {t['m2']:+.2f} {t['m3']:+.2f}"
                    f"  battery {t['battery']:.2f} V  board dropped {t['dropped']}"
                    f"  link losses {t['watchdog']}"
                )
            if bad:
                line += f"  host dropped {bad}"
            for f in robot.faults:
                line += f"  FAULT {f.fields()['code']}"
            robot.faults.clear()
            print(line, flush=True)
    except KeyboardInterrupt:
        pass
    finally:
        robot.close()
    return 0
