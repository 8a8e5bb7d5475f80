"""The `tensegrity` command: parses, prints, draws progress; the work is done elsewhere."""

from __future__ import annotations

import argparse
import datetime as _dt
import os
import secrets
import sys
from pathlib import Path
from typing import NoReturn

from . import TensegrityError, __version__
from .journal import TrialRecord
from .learn import ALGORITHMS, PROFILES
from .learn.acquisition import MAXIMISERS
from .trial import DEFAULT_ROBOT, ROBOTS


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:
        # one line that says what was wrong and what is allowed; exit code 2 like argparse
        self.exit(2, f"{self.prog}: error: {message}\n")


def _int_at_least(low: int, what: str):
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{what} must be an integer, got {text!r}") from None
        if value < low:
            raise argparse.ArgumentTypeError(f"{what} must be >= {low}, got {value}")
        return value

    return parse


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="tensegrity", description=__doc__)
    parser.add_argument("--version", action="version", version=f"tensegrity {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    learn = sub.add_parser("learn", help="learn a gait by trial and error")
    learn.add_argument(
        "--robot",
        default=None,
        help=f"what runs the trials (default {DEFAULT_ROBOT}; {', '.join(ROBOTS)})",
    )
    learn.add_argument(
        "--algorithm",
        choices=ALGORITHMS,
        default=None,
        help="bo-prior (default), bo (constant mean, 10 random starts) or random",
    )
    learn.add_argument(
        "--trials",
        type=_int_at_least(1, "--trials"),
        default=None,
        help="trials to learn from (default 30)",
    )
    learn.add_argument(
        "--seed",
        type=_int_at_least(0, "--seed"),
        default=None,
        help="seed of every random choice (default: a new one, recorded)",
    )
    learn.add_argument(
        "--profile",
        choices=list(PROFILES),
        default=None,
        help="learning settings (default paper; see docs/learning.md)",
    )
    learn.add_argument(
        "--maximiser",
        choices=list(MAXIMISERS),
        default=None,
        help="UCB maximiser (default: the profile's)",
    )
    learn.add_argument(
        "--out",
        type=Path,
        default=None,
        help="run directory to create (default runs/DATE-ALGORITHM-seedN)",
    )
    learn.add_argument(
        "--resume",
        type=Path,
        default=None,
        metavar="DIR",
        help="continue the run in DIR (its settings; --trials may extend it)",
    )
    learn.add_argument("--no-plot", action="store_true", help="skip the learning-curve PNG")
    learn.add_argument(
        "--render-best",
        action="store_true",
        help="on a simulated robot, write best_gait.gif of the best gait",
    )
    learn.add_argument("--quiet", action="store_true", help="print only the summary")
    learn.add_argument(
        "--auto",
        action="store_true",
        help="keep every trial without asking (a rig that resets itself)",
    )

    drive = sub.add_parser("drive", help="run one gait and print the trial's result")
    drive.add_argument("--robot", default=DEFAULT_ROBOT, help=f"robot ({', '.join(ROBOTS)})")
    drive.add_argument("gait", nargs=3, type=_unit_float, metavar=("V1", "V2", "V3"))
    drive.add_argument("--seconds", type=float, default=3.0, help="trial length (default 3)")

    mon = sub.add_parser("monitor", help="show a strut board's live telemetry")
    mon.add_argument("--port", required=True, help="serial port or pyserial URL")
    mon.add_argument("--seconds", type=float, default=None, help="stop after this long")
    fl = sub.add_parser("flash", help="copy the firmware to a strut board and check it answers")
    fl.add_argument("--port", required=True, help="the board's serial port (mpremote's name)")
    fl.add_argument(
        "--board",
        default=None,
        help="board profile: tinypico, esp32s3, picow, virtual (default: the config's,"
        " else tinypico)",
    )
    fl.add_argument("--config", type=Path, default=None, help="board config JSON to write")
    fl.add_argument("--no-check", action="store_true", help="skip the info check after reset")
    fl.add_argument(
        "--mpy",
        action="store_true",
        help="precompile the firmware with mpy-cross for the board (saves RAM)",
    )

    sim = sub.add_parser("sim", help="the simulated robot: render a gait, calibrate the model")
    simsub = sim.add_subparsers(dest="sim_command", required=True, parser_class=_Parser)
    render = simsub.add_parser("render", help="write a GIF of a gait (offscreen)")
    render.add_argument(
        "--gait",
        nargs=3,
        type=_unit_float,
        required=True,
        metavar=("V1", "V2", "V3"),
        help="motor speeds in [0, 1]",
    )
    render.add_argument("--out", type=Path, required=True, help="the GIF to write")
    render.add_argument("--variant", choices=["intact", "damaged", "rigid"], default="intact")
    render.add_argument("--seconds", type=float, default=3.0)
    calib = simsub.add_parser("calibrate", help="fit the model's parameters to the paper (CMA-ES)")
    calib.add_argument("--evaluations", type=_int_at_least(1, "--evaluations"), default=48)
    calib.add_argument("--seeds", type=_int_at_least(1, "--seeds"), default=2)
    calib.add_argument(
        "--out",
        type=Path,
        default=Path("calibration.jsonl"),
        help="every candidate's figures, one JSON line each",
    )
    return parser


def _unit_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"a speed must be a number, got {text!r}") from None
    if not 0.0 <= value <= 1.0:
        raise argparse.ArgumentTypeError(f"a speed must be in [0, 1], got {value}")
    return value


class _Progress:
    """A progress line with the best speed so far; one line per trial when not on a terminal."""

    def __init__(self, total: int, stream=sys.stderr, quiet: bool = False) -> None:
        self.total = total
        self.stream = stream
        self.quiet = quiet
        self.tty = stream.isatty()
        self.best: float | None = None

    def __call__(self, record: TrialRecord) -> None:
        if record.value is not None:
            self.best = record.value if self.best is None else max(self.best, record.value)
        if self.quiet:
            return
        done = record.trial + (record.value is not None)
        width = 24
        filled = int(width * done / self.total)
        bar = "#" * filled + "." * (width - filled)
        x = " ".join(f"{v:.3f}" for v in record.x)
        speed = "-" if record.speed_cm_s is None else f"{record.speed_cm_s:6.2f}"
        best = "-" if self.best is None else f"{self.best:.2f}"
        line = (
            f"trial {done:3d}/{self.total} [{bar}] x=({x}) {speed} cm/s "
            f"{record.status:7s} best {best} cm/s"
        )
        if self.tty:
            self.stream.write("\r" + line)
            if done >= self.total:
                self.stream.write("\n")
        else:
            self.stream.write(line + "\n")
        self.stream.flush()

    def close(self) -> None:
        if self.tty and not self.quiet:
            self.stream.write("\n")


def _cmd_learn(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
    from .report import learning_curve_png
    from .run import LearningRun, RunSettings

    if args.resume is not None:
        clashing = [
            f"--{name}"
            for name in ("robot", "algorithm", "seed", "profile", "maximiser", "out")
            if getattr(args, name) is not None
        ]
        if clashing:
            parser.error(
                f"--resume takes its settings from DIR/run.json; {', '.join(clashing)} "
                "cannot be given with it (only --trials, to extend the run)"
            )
        run = LearningRun.resume(args.resume, trials=args.trials)
        operator = _operator(run.settings.robot, args.auto)
        if operator is not None:
            run.operator = operator
        for warning in run.journal.warnings:
            print(f"tensegrity: warning: {warning}", file=sys.stderr)
        print(
            f"resuming {run.path}: {run.n_trials_done} of {run.settings.trials} trials done",
            file=sys.stderr,
        )
    else:
        seed = args.seed if args.seed is not None else secrets.randbelow(2**31)
        settings = RunSettings(
            robot=args.robot or DEFAULT_ROBOT,
            algorithm=args.algorithm or "bo-prior",
            profile=args.profile or "paper",
            maximiser=args.maximiser,
            trials=args.trials or 30,
            seed=seed,
        )
        out = args.out
        if out is None:
            stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
            out = Path("runs") / f"{stamp}-{settings.algorithm}-seed{seed}"
        run = LearningRun.start(out, settings, operator=_operator(settings.robot, args.auto))
        print(
            f"run {run.path}: {settings.algorithm}, profile {settings.profile}, "
            f"robot {settings.robot}, seed {seed}, {settings.trials} trials",
            file=sys.stderr,
        )

    progress = _Progress(run.settings.trials, quiet=args.quiet)
    try:
        run.run(on_record=progress)
    except KeyboardInterrupt:
        progress.close()
        print(
            f"\ninterrupted; every finished trial is saved. Resume with:\n"
            f"  tensegrity learn --resume {run.path}",
            file=sys.stderr,
        )
        return 130
    progress.close()

    best = run.best()
    n_attempts = len(run.journal.records)
    print(f"run directory: {run.path}")
    print(f"trials: {run.n_trials_done} ({n_attempts} attempts)")
    if best is not None:
        x, speed = best
        print(f"best gait: {x[0]:.4f} {x[1]:.4f} {x[2]:.4f}")
        print(f"best speed: {speed:.2f} cm/s")
    if not args.no_plot:
        png = learning_curve_png(
            run.journal.records,
            run.path / "learning_curve.png",
            title=f"{run.settings.algorithm} ({run.settings.profile}) on {run.settings.robot}",
        )
        print(f"learning curve: {png}")
    if args.render_best and best is not None and run.settings.robot.startswith("sim"):
        from .sim.render import render_gait

        variant = run.settings.robot.partition(":")[2] or "intact"
        gif = render_gait(best[0], run.path / "best_gait.gif", variant=variant)
        print(f"best gait, rendered: {gif}")
    return 0


def _operator(robot: str, auto: bool):
    """The console operator for a real robot, unless --auto; simulated trials need none."""
    if auto or not robot.endswith(".toml"):
        return None
    from .prompts import ConsoleOperator

    return ConsoleOperator(ask=input, say=lambda line: print(line, file=sys.stderr))


def _cmd_drive(args: argparse.Namespace) -> int:
    import numpy as np

    x = np.array(args.gait)
    if args.seconds <= 0 or args.seconds > 60:
        raise ValueError(f"--seconds must be in (0, 60], got {args.seconds}")
    if args.robot.startswith("sim"):
        from .sim.robot import SimRobot

        variant = args.robot.partition(":")[2] or "intact"
        result = SimRobot(variant).trial(x, 0, duration_s=args.seconds).result
    else:
        from .trial import RobotTrials, open_trials

        source = open_trials(args.robot, 0)
        if isinstance(source, RobotTrials):
            source.trial_s = args.seconds
        try:
            result = source.run(x, 0)
        finally:
            source.close()
    turned = ", stopped on yaw" if result.stopped_on_yaw else ""
    print(
        f"gait {x[0]:.3f} {x[1]:.3f} {x[2]:.3f}: {result.distance_cm:.2f} cm in "
        f"{result.duration_s:.2f} s, {result.speed_cm_s:.2f} cm/s{turned}"
    )
    return 0


def _cmd_monitor(args: argparse.Namespace) -> int:
    import time

    from .robots.strut import StrutRobot

    robot = StrutRobot(args.port)
    info = robot.info or {}
    print(
        f"board {info.get('board')!r} id {info.get('board_id', 0):#x}, protocol "
        f"{info.get('protocol')}, firmware {info.get('fw_major')}.{info.get('fw_minor')}."
        f"{info.get('fw_patch')}, {info.get('n_motors')} motors"
    )
    end = None if args.seconds is None else time.monotonic() + args.seconds
    try:
        while end is None or time.monotonic() < end:
            frames = robot.decoder.counters["frames"]
            t0 = time.monotonic()
            robot.hold(1.0)  # heartbeats keep the board's link alive while we watch
            rate = (robot.decoder.counters["frames"] - frames) / (time.monotonic() - t0)
            t = robot.telemetry.fields() if robot.telemetry is not None else None
            bad = {k: v for k, v in robot.decoder.counters.items() if v and k != "frames"}
            line = f"{rate:6.1f} frames/s"
            if t is not None:
                line += (
                    f"  acc {t['ax']:+.2f} {t['ay']:+.2f} {t['az']:+.2f} g"
                    f"  gyro {t['gx']:+.2f} {t['gy']:+.2f} {t['gz']:+.2f} rad/s"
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


def _cmd_sim(args: argparse.Namespace) -> int:
    if args.sim_command == "render":
        from .sim.render import render_gait

        path = render_gait(args.gait, args.out, variant=args.variant, seconds=args.seconds)
        print(f"wrote {path}")
        return 0
    import json

    from .sim.calibrate import TARGETS, calibrate

    with open(args.out, "a", encoding="utf-8") as f:

        def log(score) -> None:
            f.write(
                json.dumps({"loss": score.loss, "figures": score.figures, "params": score.params})
                + "\n"
            )
            f.flush()
            print(
                f"loss {score.loss:7.3f}  "
                + "  ".join(f"{k} {v:.3g}" for k, v in score.figures.items()),
                file=sys.stderr,
            )

        best = calibrate(args.evaluations, args.seeds, on_score=log)
    print("best parameters: " + ", ".join(f"{k}={v:.4g}" for k, v in best.params.items()))
    print(
        "figures (target): "
        + ", ".join(f"{k} {v:.3g} ({TARGETS[k]:.3g})" for k, v in best.figures.items())
    )
    return 0


def main(argv: list[str] | None = None) -> int:
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        if args.command == "learn":
            return _cmd_learn(args, parser)
        if args.command == "sim":
            return _cmd_sim(args)
        if args.command == "drive":
            return _cmd_drive(args)
        if args.command == "monitor":
            return _cmd_monitor(args)
        if args.command == "flash":
            from .flash import flash

            info = flash(
                args.port,
                args.board,
                args.config,
                check=not args.no_check,
                log=lambda line: print(line, file=sys.stderr),
                mpy=args.mpy,
            )
            if info:
                print(
                    f"flashed: board {info['board']!r}, id {info['board_id']:#x}, protocol "
                    f"{info['protocol']}, firmware {info['fw_major']}.{info['fw_minor']}."
                    f"{info['fw_patch']}"
                )
            else:
                print("flashed")
            return 0
    except (TensegrityError, ValueError) as e:
        print(f"tensegrity: error: {e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("tensegrity: interrupted; motors stopped", file=sys.stderr)
        return 130
    except EOFError:
        print(
            "tensegrity: error: the operator's input closed; use --auto for unattended runs",
            file=sys.stderr,
        )
        return 1
    parser.error(f"unknown command {args.command!r}")


if __name__ == "__main__":
    sys.exit(main())
