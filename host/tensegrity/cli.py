"""The `tensegrity` command: parses, prints, draws progress; the work is done elsewhere.

Only argparse and the standard library are imported here at start (`--help` and `--version`
answer at once); each command imports what it needs.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import signal
import sys
import threading
import time
from pathlib import Path
from typing import NoReturn

from . import TensegrityError, __version__
from .learn.profiles import ALGORITHMS, MAXIMISER_NAMES, PROFILES
from .robots import DEFAULT_ROBOT, ROBOTS, is_hardware, parse_robot_spec

DESCRIPTION = """\
Learn gaits for a vibrating soft tensegrity robot by trial and error (Bayesian optimisation
after Rieffel & Mouret, Soft Robotics 2018), on the simulated robot or on a real one.

A gait is three motor speeds in [0, 1] (0 full backward, 0.5 stopped, 1 full forward); a trial
runs it for 3 s and scores the distance covered divided by 3 s, in cm/s.
"""

EPILOG = """\
examples:
  tensegrity learn --seed 1                 learn 30 trials on the simulated robot
  tensegrity learn --robot sim:damaged      the same, with one spring removed
  tensegrity learn --resume runs/DIR        continue an interrupted run
  tensegrity drive 0.05 1 0.05              one trial of one gait
  tensegrity learn --robot rig.toml         a real robot (see docs/hardware.md)
"""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:
        # one line that says what was wrong and what is allowed; exit code 2 like argparse
        self.exit(2, f"{self.prog}: error: {message}\n")

    def parse_args(self, args=None, namespace=None):  # type: ignore[override]
        # argparse takes "-inf", "-nan" or "-1e3" for an option (it knows only -1 and -.5 as
        # numbers) and then says "V3 is required": a leading space makes them the values
        # they are, for the value checks to judge; no option of ours looks like a number
        args = sys.argv[1:] if args is None else list(args)
        return super().parse_args([_number_as_value(a) for a in args], namespace)


def _number_as_value(arg: str) -> str:
    if arg.startswith("-") and not arg.startswith("--"):
        try:
            float(arg)
        except ValueError:
            return arg
        return " " + arg
    return arg


def _int_at_least(low: int, what: str):
    def parse(text: str) -> int:
        text = text.strip()  # " -3": see _number_as_value
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{what} must be an integer, got {text!r}") from None
        if value < low:
            raise argparse.ArgumentTypeError(f"{what} must be >= {low}, got {value}")
        return value

    return parse


#: seeds are 32-bit unsigned integers (what MuJoCo, numpy's legacy seeding and a campaign's
#: replicate seeds all take); a larger one would be taken here and refused, or folded, later
SEED_MAX = 2**32 - 1


def _seed(text: str) -> int:
    text = text.strip()
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--seed must be an integer, got {text!r}") from None
    if not 0 <= value <= SEED_MAX:
        raise argparse.ArgumentTypeError(f"--seed must be in 0..{SEED_MAX}, got {text}")
    return value


def _path(text: str) -> Path:
    """A path option; an empty one ('') is refused, not taken as the current directory."""
    if not text.strip():
        raise argparse.ArgumentTypeError("a path must not be empty")
    return Path(text)


def _seconds(what: str, high: float):
    def parse(text: str) -> float:
        text = text.strip()
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{what} must be a number, got {text!r}") from None
        if not math.isfinite(value) or not 0 < value <= high:
            raise argparse.ArgumentTypeError(f"{what} must be in (0, {high:g}], got {text}")
        return value

    return parse


def _unit_float(text: str) -> float:
    text = text.strip()
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"a speed must be a number, got {text!r}") from None
    if not 0.0 <= value <= 1.0:  # NaN fails this too
        raise argparse.ArgumentTypeError(f"a speed must be in [0, 1], got {text}")
    return value


def _robot_spec(text: str) -> str:
    try:
        parse_robot_spec(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from None
    return text


def _add_gait(parser: argparse.ArgumentParser) -> None:
    for i in (1, 2, 3):
        parser.add_argument(
            f"v{i}",
            type=_unit_float,
            metavar=f"V{i}",
            help=f"motor {i} speed in [0, 1] (0 full backward, 0.5 stopped, 1 full forward)",
        )


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="tensegrity",
        description=DESCRIPTION,
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"tensegrity {__version__}")
    sub = parser.add_subparsers(
        dest="command", required=True, parser_class=_Parser, metavar="COMMAND"
    )

    learn = sub.add_parser(
        "learn",
        help="learn a gait by trial and error",
        description="Learn a gait by trial and error. Every trial is saved as it finishes; "
        "an interrupted run continues with --resume DIR.",
    )
    learn.add_argument(
        "--robot",
        type=_robot_spec,
        default=None,
        help=f"what runs the trials (default {DEFAULT_ROBOT}; {', '.join(ROBOTS)})",
    )
    learn.add_argument(
        "--algorithm",
        choices=ALGORITHMS,
        default=None,
        help="bo-prior (default: BO with the corner prior), bo (constant mean, 10 random "
        "starts) or random",
    )
    learn.add_argument(
        "--trials",
        type=_int_at_least(1, "--trials"),
        default=None,
        help="trials to learn from (default 30); with --resume, the run's new target",
    )
    learn.add_argument(
        "--seed",
        type=_seed,
        default=None,
        help="seed of every random choice (default: a new one, recorded in run.json)",
    )
    learn.add_argument(
        "--prior",
        default=None,
        metavar="PRIOR",
        help="bo-prior's prior mean: corners (default: the paper's), sim:VARIANT[@MODEL] (the "
        "simulated robot's map, made once and cached), or a map file (tensegrity sim map)",
    )
    learn.add_argument(
        "--prior-from",
        default=None,
        metavar="RUN_DIR",
        help="bo-prior's prior: what an earlier run learned (e.g. on the intact robot, to "
        "learn again after damage); its weight is fitted to the new trials",
    )
    learn.add_argument(
        "--profile",
        choices=list(PROFILES),
        default=None,
        help="learning settings (default paper; see docs/learning.md)",
    )
    learn.add_argument(
        "--maximiser",
        choices=list(MAXIMISER_NAMES),
        default=None,
        help="how the next gait is chosen (default: the profile's; cmaes as in the paper)",
    )
    learn.add_argument(
        "--out",
        type=_path,
        default=None,
        metavar="DIR",
        help="run directory to create, new or empty (default runs/DATE-ALGORITHM-seedN)",
    )
    learn.add_argument(
        "--resume",
        type=_path,
        default=None,
        metavar="DIR",
        help="continue the run in DIR (its settings; --trials may extend it)",
    )
    learn.add_argument(
        "--remeasure",
        type=_int_at_least(0, "--remeasure"),
        default=0,
        metavar="K",
        help="on a simulated robot, re-run the recommended gait K times on fresh noise (default 0)",
    )
    learn.add_argument("--no-plot", action="store_true", help="skip the learning-curve PNG")
    learn.add_argument(
        "--render-best",
        action="store_true",
        help="on a simulated robot, write best_gait.gif of the recommended gait",
    )
    learn.add_argument("--quiet", action="store_true", help="print nothing but the summary")
    learn.add_argument(
        "--auto",
        action="store_true",
        help="on a real robot, keep every trial without asking (a rig that resets itself)",
    )

    drive = sub.add_parser(
        "drive",
        help="run one gait for one trial and print its result",
        description="Run one gait for one trial and print the distance covered, the time it "
        "ran and the speed: distance over the whole trial length (3 s), in cm/s, as the "
        "paper scores it, also when the trial stopped early on yaw.",
    )
    drive.add_argument(
        "--robot",
        type=_robot_spec,
        default=DEFAULT_ROBOT,
        help=f"what runs the trial (default {DEFAULT_ROBOT}; {', '.join(ROBOTS)})",
    )
    _add_gait(drive)
    drive.add_argument(
        "--seconds",
        type=_seconds("--seconds", 60.0),
        default=3.0,
        help="trial length in seconds (default 3, at most 60)",
    )
    drive.add_argument(
        "--seed",
        type=_seed,
        default=0,
        help="on a simulated robot, the seed of its placement and noise (default 0)",
    )

    mon = sub.add_parser("monitor", help="show a strut board's live telemetry, once a second")
    mon.add_argument("--port", required=True, help="serial port or pyserial URL of the board")
    mon.add_argument(
        "--seconds",
        type=_seconds("--seconds", 1e9),
        default=None,
        help="stop after this long (default: until Ctrl-C)",
    )

    fl = sub.add_parser("flash", help="copy the firmware to a strut board and check it answers")
    fl.add_argument("--port", required=True, help="the board's serial port (mpremote's name)")
    fl.add_argument(
        "--board",
        default=None,
        help="board profile: tinypico, esp32s3, picow, virtual (default: the config's,"
        " else tinypico)",
    )
    fl.add_argument("--config", type=_path, default=None, help="board config JSON to write")
    fl.add_argument("--no-check", action="store_true", help="skip the info check after reset")
    fl.add_argument(
        "--mpy",
        action="store_true",
        help="precompile the firmware with mpy-cross for the board (saves RAM)",
    )
    fl.add_argument(
        "--key",
        choices=("auto", "new", "none"),
        default="auto",
        help="the board's signing key (protocol/SPEC.md 7): auto, this laptop's key for the"
        " board or else a new one; new, a new one (rotation); none, unsigned commands",
    )

    sim = sub.add_parser(
        "sim",
        help="the simulated robot: render a gait, map its speeds, calibrate the model, a board",
    )
    simsub = sim.add_subparsers(
        dest="sim_command", required=True, parser_class=_Parser, metavar="SIMCOMMAND"
    )
    render = simsub.add_parser(
        "render",
        help="write a GIF of a gait (offscreen)",
        description="Write a GIF of a gait, rendered offscreen with MUJOCO_GL (default egl).",
    )
    render.add_argument(
        "--gait",
        nargs=3,
        type=_unit_float,
        required=True,
        metavar=("V1", "V2", "V3"),
        help="motor speeds in [0, 1]",
    )
    render.add_argument("--out", type=_path, required=True, help="the GIF file to write")
    render.add_argument(
        "--variant",
        choices=["intact", "damaged", "rigid"],
        default="intact",
        help="which robot (default intact)",
    )
    render.add_argument(
        "--seconds",
        type=_seconds("--seconds", 60.0),
        default=3.0,
        help="how long to run the gait (default 3, at most 60)",
    )
    sb = simsub.add_parser(
        "board",
        help="the real firmware on a virtual board whose world is the simulated robot",
        description="Run this package's firmware, unchanged, in the MicroPython unix port, on a "
        "strict virtual board whose motors drive the simulated robot and whose MPU-6050 reads "
        "its IMU, in real time. Prints where to connect (the board's USB serial or TCP port) "
        "and the world's address (ground truth, placing the robot), and writes a robot file "
        "to learn with (--toml, default board.toml).",
    )
    sb.add_argument("--variant", choices=["intact", "damaged", "rigid"], default="intact")
    sb.add_argument(
        "--seed",
        type=_seed,
        default=0,
        help="the simulated robot's noise and the IMU's offsets (default 0)",
    )
    sb.add_argument(
        "--listen",
        default=None,
        metavar="tcp://HOST:PORT",
        help="the firmware's link is TCP (a Wi-Fi board) on this address",
    )
    sb.add_argument(
        "--pty",
        action="store_true",
        help="the firmware's link is its USB serial, a pseudo-terminal (default)",
    )
    sb.add_argument(
        "--world",
        default="tcp://127.0.0.1:0",
        metavar="tcp://HOST:PORT",
        help="the world's service address (default: a free port)",
    )
    sb.add_argument(
        "--board", default="tinypico", help="the board profile the firmware runs (default tinypico)"
    )
    sb.add_argument(
        "--toml",
        type=_path,
        default=Path("board.toml"),
        metavar="FILE",
        help="the robot file to write for tensegrity learn --robot FILE (default board.toml, "
        "here; rewritten at each start)",
    )
    sb.add_argument(
        "--model",
        choices=["v1", "v2"],
        default=None,
        help="the simulator model (default: the current default)",
    )
    smap = simsub.add_parser(
        "map",
        help="write the simulated robot's speed landscape, a prior for learning (--prior FILE)",
        description="Run the simulated robot at the 8 corners, the centre and a Sobol set of "
        "gaits, each on several noise seeds, and write the mean speeds as a prior map: "
        "tensegrity learn --algorithm bo-prior --prior FILE then expects what the simulator "
        "found, and trusts the real trials more as they come (Cully et al., Nature 2015). "
        "--prior sim:VARIANT makes the same map once and caches it.",
    )
    smap.add_argument(
        "--robot",
        default="sim:intact",
        help="the simulated robot, sim:VARIANT[@MODEL] (default sim:intact)",
    )
    smap.add_argument("--out", type=_path, required=True, help="the map file to write (.json)")
    smap.add_argument(
        "--points",
        type=_int_at_least(1, "--points"),
        default=64,
        help="Sobol gaits beside the corners and the centre (default 64)",
    )
    smap.add_argument(
        "--seeds",
        type=_int_at_least(1, "--seeds"),
        default=2,
        help="noise seeds each gait is run on (default 2)",
    )
    calib = simsub.add_parser(
        "calibrate",
        help="fit the model's unknown parameters to the paper's figures (CMA-ES)",
    )
    calib.add_argument(
        "--evaluations",
        type=_int_at_least(2, "--evaluations"),
        default=48,
        help="parameter sets to score in all (default 48; CMA-ES asks up to 8 at a time)",
    )
    calib.add_argument(
        "--seeds",
        type=_int_at_least(1, "--seeds"),
        default=4,
        help="noise seeds each parameter set is scored on (default 4)",
    )
    calib.add_argument(
        "--model",
        choices=("v1", "v2"),
        default="v2",
        help="the simulator model whose free parameters are fitted (default v2)",
    )
    calib.add_argument(
        "--out",
        type=_path,
        default=Path("calibration.jsonl"),
        help="every candidate's figures, one JSON line each (default calibration.jsonl)",
    )
    calib.add_argument(
        "--resume",
        action="store_true",
        help="continue the search journaled in --out (same model and seeds)",
    )
    calib.add_argument(
        "--validate",
        type=_int_at_least(0, "--validate"),
        default=5,
        metavar="K",
        help="re-score the K best candidates on unseen seeds and name the best of those "
        "(default 5; 0: skip)",
    )

    exp = sub.add_parser(
        "experiment",
        help="run a campaign of learning runs (the paper's: tensegrity experiment paper)",
        description="Run every replicate of a campaign, each an ordinary run directory, in "
        "processes on this machine or on a dask cluster, then write its report. An "
        "interrupted campaign continues with --resume DIR; a finished replicate is never run "
        "twice.",
    )
    exp.add_argument(
        "campaign",
        nargs="?",
        default=None,
        help="a built-in campaign (paper: the paper's experiments; resilience: learning again "
        "after damage with three priors) or a campaign TOML file",
    )
    exp.add_argument(
        "--replicates",
        type=_int_at_least(1, "--replicates"),
        default=None,
        help="replicates per condition (default: the campaign's, 20 for paper)",
    )
    exp.add_argument(
        "--trials",
        type=_int_at_least(1, "--trials"),
        default=None,
        help="trials per replicate (default: the campaign's, 30 for paper)",
    )
    exp.add_argument(
        "--out",
        type=_path,
        default=None,
        metavar="DIR",
        help="campaign directory to create (default campaigns/DATE-NAME)",
    )
    exp.add_argument(
        "--resume", type=_path, default=None, metavar="DIR", help="continue the campaign in DIR"
    )
    exp.add_argument(
        "--workers",
        type=_int_at_least(1, "--workers"),
        default=None,
        help="processes on this machine (default: all cores)",
    )
    exp.add_argument(
        "--scheduler",
        default=None,
        metavar="ADDRESS",
        help="run on a dask.distributed cluster (tcp://host:8786) instead; its "
        "workers must see DIR at the same path",
    )
    exp.add_argument("--no-report", action="store_true", help="skip the report at the end")
    exp.add_argument("--quiet", action="store_true", help="no progress bar")
    rep = sub.add_parser("report", help="write a campaign's figures and report (Markdown, HTML)")
    rep.add_argument("dir", type=_path, metavar="DIR", help="the campaign directory")

    proto = sub.add_parser(
        "protocol",
        help="test a board's protocol against protocol/SPEC.md",
        description="Property tests (hypothesis) of a live board, any implementation, at a "
        "pyserial URL: one line per rule, the smallest failing frame for a rule that fails. "
        "Motors run at most at 0.2 of full speed and are stopped at the end.",
    )
    psub = proto.add_subparsers(
        dest="protocol_command", required=True, parser_class=_Parser, metavar="PROTOCOLCOMMAND"
    )
    pcheck = psub.add_parser("check", help="check a board at a URL against SPEC.md")
    pcheck.add_argument(
        "--port", required=True, help="the board's pyserial URL (/dev/ttyUSB0, socket://...)"
    )
    pcheck.add_argument(
        "--key",
        type=_path,
        default=None,
        help="the board's key file (default: the one this laptop holds for the board's id, if "
        "it signs)",
    )
    pcheck.add_argument(
        "--examples",
        type=_int_at_least(1, "--examples"),
        default=25,
        help="generated cases per property rule (default 25)",
    )
    pcheck.add_argument("--baud", type=_int_at_least(1200, "--baud"), default=115200)

    qik = sub.add_parser(
        "qik",
        help="set up Pololu Qik 2s9v1 controllers: find their ids, give a new one its id",
        description="A new Qik 2s9v1 answers to device id 9; the tether's config names the ids "
        "of its controllers (0 and 1 by default). Give each controller its id with only it on "
        "the serial line.",
    )
    qsub = qik.add_subparsers(
        dest="qik_command", required=True, parser_class=_Parser, metavar="QIKCOMMAND"
    )
    scan = qsub.add_parser("scan", help="list the device ids that answer on the line")
    setid = qsub.add_parser("set-id", help="give the controller on the line a device id")
    for p_ in (scan, setid):
        p_.add_argument("--port", required=True, help="the serial port of the Qik line")
        p_.add_argument(
            "--baud",
            type=_int_at_least(1200, "--baud"),
            default=19200,
            help="baud rate (1200-38400; default 19200, as the authors)",
        )
    setid.add_argument(
        "--id", type=int, required=True, dest="new_id", metavar="ID", help="the id to store (0-127)"
    )
    setid.add_argument(
        "--from",
        type=int,
        default=None,
        dest="old_id",
        metavar="OLD",
        help="the controller's present id (default: the compact protocol, which every "
        "controller on the line obeys: connect only one)",
    )

    jr = sub.add_parser("journal", help="check or repair a run directory's trials.jsonl")
    jsub = jr.add_subparsers(
        dest="journal_command", required=True, parser_class=_Parser, metavar="JOURNALCOMMAND"
    )
    check = jsub.add_parser("check", help="list every problem; exit 1 if there is one")
    check.add_argument("dir", type=_path, metavar="DIR", help="the run directory")
    repair = jsub.add_parser(
        "repair",
        help="keep every valid trial, set bad lines aside in trials.rejected.jsonl",
    )
    repair.add_argument("dir", type=_path, metavar="DIR", help="the run directory")
    return parser


def _num(value: float, digits: int) -> str:
    """value with `digits` decimals, never '-0.000'."""
    text = f"{value:.{digits}f}"
    return text[1:] if text.startswith("-") and float(text) == 0 else text


def _duration(seconds: float) -> str:
    seconds = max(0, int(round(seconds)))
    if seconds < 60:
        return f"{seconds}s"
    minutes, s = divmod(seconds, 60)
    if minutes < 60:
        return f"{minutes}m{s:02d}s"
    hours, m = divmod(minutes, 60)
    return f"{hours}h{m:02d}m"


class _Progress:
    """A progress line with the best speed, the elapsed time and an estimate of the time left;
    one line per trial when not on a terminal; nothing when quiet."""

    def __init__(self, total: int, done: int, stream=sys.stderr, quiet: bool = False) -> None:
        self.total = total
        self.start_done = done
        self.stream = stream
        self.quiet = quiet
        self.tty = stream.isatty()
        self.best: float | None = None
        self.t0 = time.monotonic()

    def __call__(self, record) -> None:
        if record.value is not None:
            self.best = record.value if self.best is None else max(self.best, record.value)
        if self.quiet:
            return
        done = record.trial + (record.value is not None)
        width = 20
        filled = int(width * done / self.total)
        bar = "#" * filled + "." * (width - filled)
        x = " ".join(_num(v, 3) for v in record.x)
        speed = "-" if record.speed_cm_s is None else f"{_num(record.speed_cm_s, 2):>6s}"
        best = "-" if self.best is None else _num(self.best, 2)
        elapsed = time.monotonic() - self.t0
        new = done - self.start_done
        left = "?" if new <= 0 else _duration(elapsed / new * (self.total - done))
        line = (
            f"trial {done:3d}/{self.total} [{bar}] x=({x}) {speed} cm/s {record.status:7s} "
            f"best {best} cm/s  {_duration(elapsed)} elapsed, {left} left"
        )
        if self.tty:
            self.stream.write("\r" + line + "\x1b[K")
        else:
            self.stream.write(line + "\n")
        self.stream.flush()

    def close(self) -> None:
        if self.tty and not self.quiet:
            self.stream.write("\n")
            self.stream.flush()


def _say(*parts: object) -> None:
    print(*parts, file=sys.stderr, flush=True)


def _cmd_learn(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
    import datetime as _dt
    import secrets

    robot = args.robot or DEFAULT_ROBOT
    if args.resume is not None:
        from .journal import read_info

        robot = str(read_info(args.resume).get("settings", {}).get("robot", DEFAULT_ROBOT))
    _check_config(robot)  # a mistake in a robot file is said at once, before the heavy imports
    _import_numerics(robot)
    from .run import LearningRun, RunSettings

    if args.resume is not None:
        clashing = [
            f"--{name}"
            for name in (
                "robot",
                "algorithm",
                "seed",
                "profile",
                "maximiser",
                "out",
                "prior",
                "prior_from",
            )
            if getattr(args, name) is not None
        ]
        if clashing:
            parser.error(
                f"--resume takes its settings from DIR/run.json; {', '.join(clashing)} "
                "cannot be given with it (only --trials, to extend the run)"
            )
        run = LearningRun.resume(args.resume, trials=args.trials)
        robot = run.settings.robot
    else:
        seed = args.seed if args.seed is not None else secrets.randbelow(2**31)
        settings = RunSettings(
            robot=args.robot or DEFAULT_ROBOT,
            algorithm=args.algorithm or "bo-prior",
            profile=args.profile or "paper",
            maximiser=args.maximiser,
            trials=args.trials or 30,
            seed=seed,
            prior=args.prior,
            prior_from=args.prior_from,
        )
        robot = settings.robot
        _check_learn_options(args, robot)
        from .learn.priors import check_prior_spec

        check_prior_spec(args.prior)
        out = args.out
        if out is None:
            from .journal import new_directory

            stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
            out = new_directory("runs", f"{stamp}-{settings.algorithm}-seed{seed}")
        try:
            run = LearningRun.start(out, settings)
        except BaseException:
            if args.out is None:
                with contextlib.suppress(OSError):
                    out.rmdir()  # the directory made for it, if nothing was written there
            raise
    try:
        if args.resume is not None:
            _check_learn_options(args, robot)
        operator = _operator(robot, args.auto)
        if operator is not None:
            run.operator = operator
        for warning in run.journal.warnings:
            _say(f"tensegrity: warning: {warning}")
        s = run.settings
        if not args.quiet:
            if args.resume is not None:
                _say(f"resuming {run.path}: {run.n_trials_done} of {s.trials} trials done")
            else:
                _say(
                    f"run {run.path}: {s.algorithm}, profile {s.profile}, robot {s.robot}, "
                    f"seed {s.seed}, {s.trials} trials"
                )
        progress = _Progress(s.trials, run.n_trials_done, quiet=args.quiet)
        try:
            _checkpoint()
            with _sigterm_interrupts():
                run.run(on_record=progress)
        except KeyboardInterrupt as e:
            progress.close()
            stopped = "; motors stopped" if is_hardware(robot) else ""
            how = "terminated (SIGTERM)" if isinstance(e, Terminated) else "interrupted"
            _say(
                f"\n{how}{stopped}; every finished trial is saved. Resume with:\n"
                f"  tensegrity learn --resume {run.path}"
            )
            return 143 if isinstance(e, Terminated) else 130
        except TensegrityError as e:
            progress.close()
            notes = "".join(f"\n  ({note})" for note in getattr(e, "__notes__", ()))
            _say(
                f"tensegrity: error in trial {run.n_trials_done + 1} of {s.trials}: {e}{notes}\n"
                f"every finished trial is saved; once that is fixed, resume with:\n"
                f"  tensegrity learn --resume {run.path}"
            )
            return 1
        progress.close()
        _summary(run, args)
    finally:
        run.close()
    return 0


def _check_learn_options(args: argparse.Namespace, robot: str) -> None:
    """Options that do nothing on this robot are said so; what would fail at the end, fails now."""
    kind, _ = parse_robot_spec(robot)
    if args.render_best:
        if kind != "sim":
            _say(
                f"tensegrity: warning: --render-best does nothing on {robot}: only a simulated "
                "robot can be rendered"
            )
            args.render_best = False
        else:
            from .sim.render import check_backend

            check_backend()
    if args.remeasure and kind == "toml":
        raise TensegrityError(
            "--remeasure runs extra trials: on a real robot use tensegrity drive instead"
        )
    if args.auto and kind != "toml":
        args.auto = False  # simulated trials are always kept: nothing to say


def _summary(run, args: argparse.Namespace) -> None:
    import numpy as np

    best = run.best()
    rec = run.recommendation()
    n_attempts = len(run.journal.records)
    print(f"run directory: {run.path}")
    print(f"trials: {run.n_trials_done} ({n_attempts} attempts)")
    summary: dict[str, object] = {"trials": run.n_trials_done, "attempts": n_attempts}
    if best is not None:
        x, speed = best
        print(
            f"best trial: {' '.join(_num(v, 4) for v in x)}: {_num(speed, 2)} cm/s "
            "(the luckiest single trial)"
        )
        summary["best_trial"] = {"x": [float(v) for v in x], "speed_cm_s": speed}
    if rec is not None:
        print(
            f"recommended gait: {' '.join(_num(v, 4) for v in rec.x)}: model estimate "
            f"{_num(rec.estimate, 2)} cm/s (GP posterior mean; its trial gave "
            f"{_num(rec.observed, 2)})"
        )
        summary["recommended"] = {
            "x": [float(v) for v in rec.x],
            "estimate_cm_s": rec.estimate,
            "observed_cm_s": rec.observed,
        }
        if args.remeasure:
            speeds = run.remeasure(rec.x, args.remeasure)
            mean = float(np.mean(speeds))
            sd = float(np.std(speeds, ddof=1)) if len(speeds) > 1 else 0.0
            print(
                f"re-measured on fresh noise: {_num(mean, 2)} +- {_num(sd, 2)} cm/s "
                f"(mean +- sd of {len(speeds)} trials)"
            )
            summary["remeasured_cm_s"] = speeds
    run.journal.write_json("summary.json", summary)
    if not args.no_plot:
        from .experiments.figures import learning_curve_png

        png = learning_curve_png(
            run.journal.records,
            run.path / "learning_curve.png",
            title=f"{run.settings.algorithm} ({run.settings.profile}) on {run.settings.robot}",
        )
        print(f"learning curve: {png}")
    if args.render_best and rec is not None:
        from .sim.render import render_gait

        variant = parse_robot_spec(run.settings.robot)[1]
        gif = render_gait(rec.x, run.path / "best_gait.gif", variant=variant)
        print(f"recommended gait, rendered: {gif}")


def _operator(robot: str, auto: bool):
    """The config's operator (the simulator's world, for a board in it), else the console's
    for a real robot unless --auto; simulated trials need none."""
    if not is_hardware(robot):
        return None
    from .rigs import open_operator

    configured = open_operator(robot)
    if configured is not None:
        return configured
    if auto:
        return None
    from .prompts import ConsoleOperator

    return ConsoleOperator(ask=input, say=_say)


def _check_config(robot: str) -> None:
    """A robot file's every mistake, from the standard library alone (no numerics yet)."""
    if parse_robot_spec(robot)[0] == "toml":
        from .config import load

        load(robot)


def _cmd_drive(args: argparse.Namespace) -> int:
    _check_config(args.robot)
    _import_numerics(args.robot)
    import numpy as np

    x = np.array([args.v1, args.v2, args.v3])
    from .rigs import open_trials
    from .trial import RobotTrials

    source = open_trials(args.robot, args.seed)  # the same trial code for every robot
    if isinstance(source, RobotTrials):
        source.trial_s = args.seconds
        if hasattr(source.robot, "ttl_ms"):  # the board's own stop: the trial, and a margin
            source.robot.ttl_ms = min(60000, int(args.seconds * 1000) + 1000)
    try:
        result = source.run(x, 0)
    finally:
        source.close()
    turned = ", stopped on yaw" if result.stopped_on_yaw else ""
    print(
        f"gait {' '.join(_num(v, 3) for v in x)}: {_num(result.distance_cm, 2)} cm in "
        f"{_num(result.duration_s, 2)} s{turned}; speed {_num(result.speed_cm_s, 2)} cm/s "
        f"(distance / {args.seconds:g} s)"
    )
    return 0


def _cmd_monitor(args: argparse.Namespace) -> int:
    from .robots.strut import StrutRobot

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


def _cmd_sim_board(args: argparse.Namespace) -> int:
    with _sigint_deferred():
        from .sim.board import SimBoard
        from .sim.models import DEFAULT_MODEL, default_params
        from .vboard import parse_listen, prepare_root
    if args.listen and args.pty:
        raise TensegrityError("--listen and --pty are two links: give one")
    _, world_port = parse_listen(args.world)
    root = prepare_root(None, args.board, args.listen, name="sim-board")
    board = SimBoard(
        root,
        args.variant,
        args.seed,
        default_params(args.model or DEFAULT_MODEL),
        world_port=world_port,
    )
    port = args.listen.replace("tcp://", "socket://") if args.listen else board.device
    world = f"tcp://127.0.0.1:{board.world_port}"
    try:
        toml = _write_board_toml(args.toml, port, world, args)
    except BaseException:
        board.close()
        raise
    print(f"board: the firmware ({args.board}) on the simulated {args.variant} robot")
    print(f"connect: {port}")
    print(f"world: {world} (ground truth and placing the robot)")
    print(f"wrote {toml}: learn with  tensegrity learn --robot {toml}", flush=True)
    try:
        board.serve()
    except KeyboardInterrupt:
        pass
    finally:
        board.close()
    return 0


BOARD_TOML_MARK = "# written by tensegrity sim board"


def _write_board_toml(path: Path, port: str, world: str, args: argparse.Namespace) -> Path:
    """The robot file for the board just started; one that sim board did not write is kept."""
    if path.exists():
        try:
            ours = path.read_text(encoding="utf-8").startswith(BOARD_TOML_MARK)
        except (OSError, UnicodeDecodeError):
            ours = False
        if not ours:
            raise TensegrityError(
                f"--toml {path} exists and was not written by tensegrity sim board; give "
                "--toml another file"
            )
    text = (
        f"{BOARD_TOML_MARK} ({args.variant} robot, seed {args.seed}); it is rewritten at "
        "each start\n"
        f'[robot]\nkind = "strut"\nport = "{port}"\n\n'
        "# the simulator's ground truth; for the board's own odometry (IMU) instead, replace\n"
        '# the two lines below with the one line: kind = "imu"\n'
        f'[tracker]\nkind = "world"\nurl = "{world}"\n\n'
        "# the simulator puts the robot back in place between trials\n"
        f'[operator]\nkind = "world"\nurl = "{world}"\n'
    )
    try:
        path.write_text(text, encoding="utf-8")
    except OSError as e:
        raise TensegrityError(f"cannot write --toml {path}: {e.strerror or e}") from None
    return path


def _cmd_sim(args: argparse.Namespace) -> int:
    if args.sim_command == "board":
        return _cmd_sim_board(args)
    if args.sim_command == "render":
        from .sim.render import check_render_options, render_gait

        check_render_options(args.out, args.seconds, 20)
        path = render_gait(args.gait, args.out, variant=args.variant, seconds=args.seconds)
        print(f"wrote {path}")
        return 0
    if args.sim_command == "map":
        return _cmd_sim_map(args)
    from .sim.calibrate import calibrate_to_file, validate

    def log(score, replayed: bool) -> None:
        tag = "replayed" if replayed else "loss"
        _say(
            f"{tag} {score.loss:7.3f}  "
            + "  ".join(f"{k} {v:.3g}" for k, v in score.figures.items())
        )

    if args.resume and not args.out.is_file():
        raise TensegrityError(
            f"--resume: there is no calibration to continue in {args.out}; without --resume "
            "a new one starts there"
        )
    best = calibrate_to_file(
        args.out, args.evaluations, args.seeds, on_score=log, model=args.model, resume=args.resume
    )
    print(f"best on the training seeds: loss {best.loss:.3f}")
    print("  parameters: " + ", ".join(f"{k}={v:.4g}" for k, v in best.params.items()))
    print("  figures: " + ", ".join(f"{k} {v:.3g}" for k, v in best.figures.items()))
    if args.validate:
        _say(f"validating the {args.validate} best on unseen seeds (2000 on)")
        ranked = validate(args.out, best=args.validate, seeds=args.seeds)
        for train, val, _ in ranked:
            print(f"  training loss {train:.3f}  validation loss {val:.3f}")
        train, val, params = ranked[0]
        print(
            f"best on unseen seeds: validation loss {val:.3f} (training {train:.3f}): "
            + ", ".join(f"{k}={v:.4g}" for k, v in params.items())
        )
    return 0


def _cmd_sim_map(args: argparse.Namespace) -> int:
    import numpy as np

    from .learn.priors import PriorError, save_map, simulated_map
    from .robots import parse_robot_spec

    out = Path(args.out)
    if parse_robot_spec(args.robot)[0] != "sim":
        raise PriorError(f"--robot {args.robot!r}: a map is made on sim:VARIANT[@MODEL]")
    if out.suffix != ".json":
        raise PriorError(f"--out {out}: a map is a .json file")
    if out.exists():
        raise PriorError(f"--out {out} exists: give a new file")
    if not out.parent.is_dir():
        raise PriorError(f"--out {out}: the directory {out.parent} does not exist")
    n = 9 + args.points
    _say(f"running {args.robot} at {n} gaits on {args.seeds} seed(s): {n * args.seeds} trials")
    data = simulated_map(args.robot, points=args.points, seeds=args.seeds, cache=False)
    save_map(data, out)
    best = int(np.argmax(data.speeds))
    print(
        f"wrote {out}: {len(data.speeds)} gaits of {data.source}, speeds "
        f"{data.speeds.min():.2f} to {data.speeds.max():.2f} cm/s (best at "
        f"{', '.join(f'{v:.2f}' for v in data.X[best])}), "
        + (
            f"seed-to-seed spread {data.noise_cm_s:.2f} cm/s"
            if args.seeds > 1
            else f"one seed, so a spread of {data.noise_cm_s:.2f} cm/s is assumed"
        )
    )
    return 0


def _cmd_journal(args: argparse.Namespace) -> int:
    from . import journal

    if args.journal_command == "check":
        problems = journal.check(args.dir)
        for p in problems:
            print(f"{args.dir}: {p}")
        if problems:
            print(
                f"{len(problems)} problem(s); `tensegrity journal repair {args.dir}` keeps every "
                "valid trial and sets the rest aside"
            )
            return 1
        print(f"{args.dir}: no problems")
        return 0
    report = journal.repair(args.dir)
    if report.backup is None:
        print(f"{args.dir}: nothing to repair ({report.kept} trials)")
    else:
        print(
            f"{args.dir}: kept {report.kept} trials ({report.renumbered} renumbered), set "
            f"{report.rejected} line(s) aside in {journal.REJECTED_FILE}; the original is "
            f"{report.backup.name}"
        )
    return 0


def _cmd_experiment(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
    import datetime as _dt

    with _sigint_deferred():
        from .experiments.campaign import (
            CampaignRun,
            dask_executor,
            default_executor,
            load_campaign,
        )
    if args.resume is not None:
        given = [f"--{n}" for n in ("replicates", "trials", "out") if getattr(args, n) is not None]
        if args.campaign is not None or given:
            parser.error(
                "--resume takes the campaign from DIR/campaign.json; a campaign or "
                f"{', '.join(given) or 'its options'} cannot be given with it"
            )
        run = CampaignRun.open(args.resume)
    else:
        if args.campaign is None:
            parser.error("name a campaign (paper) or a campaign TOML file, or --resume DIR")
        campaign = load_campaign(args.campaign)
        if args.replicates is not None:
            campaign = campaign.with_(replicates=args.replicates)
        if args.trials is not None:
            campaign = campaign.with_(trials=args.trials)
        out = args.out
        if out is None:
            from .journal import new_directory

            stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
            out = new_directory("campaigns", f"{stamp}-{campaign.name}")
        run = CampaignRun.create(campaign, out)
    run.lock()  # another experiment on it is refused now, naming its pid, not per replicate
    c = run.campaign
    executor = dask_executor(args.scheduler) if args.scheduler else default_executor(args.workers)
    where = args.scheduler or f"{args.workers or os.cpu_count()} processes"
    if not args.quiet:
        _say(
            f"campaign {c.name} in {run.directory}: {len(c.conditions)} conditions x "
            f"{c.replicates} replicates x {c.trials} trials, on {where}"
        )
    bar = _Bar(quiet=args.quiet)
    # SIGTERM (a scheduler's, a service manager's, kill) stops the workers too: left alone they
    # would finish their jobs, then wait for more from a parent that is gone, forever
    try:
        with _sigterm_interrupts():
            try:
                run.run(executor, on_progress=bar)
            except KeyboardInterrupt:
                _stop_workers(executor)
                raise
            finally:
                executor.shutdown(wait=True, cancel_futures=True)
    except KeyboardInterrupt as e:
        bar.close()
        how = "terminated (SIGTERM)" if isinstance(e, Terminated) else "interrupted"
        _say(
            f"\n{how}; every finished trial is saved. Continue with:\n"
            f"  tensegrity experiment --resume {run.directory}"
        )
        return 143 if isinstance(e, Terminated) else 130
    bar.close()
    run.unlock()  # done: its report (and anyone's) may read it as finished
    print(f"campaign directory: {run.directory}")
    if not args.no_report:
        from .experiments.report import write_report

        paths = write_report(run.directory)
        print(f"report: {paths['markdown']} and {paths['html']}")
    return 0


class Terminated(KeyboardInterrupt):
    """SIGTERM, taken as Ctrl-C is: the motors stop, the journal is closed, exit 143."""


def _on_sigterm(signum, frame) -> None:
    raise Terminated


@contextlib.contextmanager
def _sigterm_interrupts():
    """SIGTERM raises Terminated in the main thread while the block runs."""
    main_thread = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, _on_sigterm) if main_thread else None
    try:
        yield
    finally:
        if main_thread:
            signal.signal(signal.SIGTERM, previous)


def _stop_workers(executor) -> None:
    """End a process pool's workers now (their journals keep every finished trial; a trial cut
    short is run again on --resume); a dask cluster's jobs are cancelled with the futures."""
    for process in list((getattr(executor, "_processes", None) or {}).values()):
        with contextlib.suppress(Exception):
            process.terminate()


class _Bar:
    """One progress bar over every trial of a campaign, with the time left."""

    def __init__(self, stream=sys.stderr, quiet: bool = False) -> None:
        self.stream, self.quiet = stream, quiet
        self.tty = stream.isatty()
        self.t0 = time.monotonic()
        self.first: int | None = None
        self.last_line = 0.0

    def __call__(self, done: int, total: int) -> None:
        if self.quiet:
            return
        if self.first is None:
            self.first = done
        now = time.monotonic()
        if not self.tty and now - self.last_line < 10 and done < total:
            return  # a log file gets a line every 10 s
        self.last_line = now
        elapsed = now - self.t0
        new = done - self.first
        left = "?" if new <= 0 else _duration(elapsed / new * (total - done))
        filled = int(30 * done / max(total, 1))
        line = (
            f"[{'#' * filled}{'.' * (30 - filled)}] {done}/{total} trials  "
            f"{_duration(elapsed)} elapsed, {left} left"
        )
        self.stream.write(("\r" + line + "\x1b[K") if self.tty else line + "\n")
        self.stream.flush()

    def close(self) -> None:
        if self.tty and not self.quiet:
            self.stream.write("\n")


def _cmd_report(args: argparse.Namespace) -> int:
    with _sigint_deferred():
        from .experiments.report import write_report
    paths = write_report(args.dir)
    if paths["incomplete"]:
        _say(f"tensegrity: warning: {args.dir}: {paths['incomplete']}")
    print(f"report: {paths['markdown']} and {paths['html']} (figures in {paths['directory']})")
    return 0


def _cmd_qik(args: argparse.Namespace) -> int:
    from .robots.qik import scan, set_device_id

    if args.qik_command == "scan":
        found = scan(args.port, args.baud)
        if not found:
            print(f"no Qik answered on {args.port} at {args.baud} baud")
            return 1
        for device, version in sorted(found.items()):
            print(f"device id {device}: firmware version {version}")
        return 0

    def power_cycle() -> None:
        input("the new id is stored; switch the controller off and on, then press Enter ")

    set_device_id(args.port, args.new_id, args.old_id, args.baud, power_cycle)
    print(f"the controller answers to device id {args.new_id}")
    return 0


def _cmd_protocol(args: argparse.Namespace) -> int:
    try:
        import hypothesis  # noqa: F401
    except ImportError:
        print(
            "tensegrity: error: protocol check needs hypothesis: pip install hypothesis",
            file=sys.stderr,
        )
        return 1
    import serial

    from .link import keys
    from .link.conformance import check

    key = None if args.key is None else keys.read_key(args.key)
    failed = 0
    try:
        for result in check(args.port, key, args.examples, args.baud):
            print(result.line(), flush=True)
            failed += not result.passed
    except serial.SerialException as e:
        raise TensegrityError(f"cannot talk to {args.port}: {e}") from e
    print(f"{'all rules passed' if not failed else f'{failed} rule(s) failed'}; motors stopped")
    return 1 if failed else 0


def _hardware_command(args: argparse.Namespace) -> bool:
    if args.command in ("monitor", "flash", "qik", "protocol"):
        return True
    robot = getattr(args, "robot", None) or ""
    if args.command == "learn" and getattr(args, "resume", None) is not None:
        try:
            from .journal import read_info

            robot = read_info(args.resume)["settings"]["robot"]
        except (TensegrityError, KeyError, TypeError):
            return False
    return is_hardware(robot)


_interrupted = False


def _on_sigint(signum: int, frame: object) -> None:
    global _interrupted
    _interrupted = True
    raise KeyboardInterrupt


def _checkpoint() -> None:
    """Raise the Ctrl-C that a library's catch-all swallowed while it was being imported."""
    if _interrupted:
        raise KeyboardInterrupt


@contextlib.contextmanager
def _sigint_deferred():
    """Hold Ctrl-C back while the numerical libraries import; it arrives right after.

    Some libraries swallow an interrupt in a catch-all while they import, and one that lands in
    an extension's own Python code makes CPython kill itself with SIGINT at exit, whatever the
    program did with it: blocking the signal for that second avoids both."""
    can_block = hasattr(signal, "pthread_sigmask") and (
        threading.current_thread() is threading.main_thread()
    )
    if can_block:
        signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        if can_block:
            signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})
    _checkpoint()


def _import_numerics(robot: str | None) -> None:
    """The heavy imports of a command, done at once with Ctrl-C deferred."""
    with _sigint_deferred():
        import numpy  # noqa: F401
        import scipy.linalg  # noqa: F401
        import scipy.optimize  # noqa: F401
        import scipy.stats.qmc  # noqa: F401  (the maximiser's Sobol points)

        from . import run  # noqa: F401

        if robot is not None and parse_robot_spec(robot)[0] == "sim":
            from .sim import load_mujoco

            load_mujoco()


def main(argv: list[str] | None = None) -> int:
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, _on_sigint)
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
        if args.command == "journal":
            return _cmd_journal(args)
        if args.command == "qik":
            return _cmd_qik(args)
        if args.command == "protocol":
            return _cmd_protocol(args)
        if args.command == "experiment":
            return _cmd_experiment(args, parser)
        if args.command == "report":
            return _cmd_report(args)
        if args.command == "flash":
            from .flash import flash

            info = flash(
                args.port,
                args.board,
                args.config,
                check=not args.no_check,
                log=_say,
                mpy=args.mpy,
                key=args.key,
            )
            if info:
                print(
                    f"flashed: board {info['board']!r}, id {info['board_id']:#x}, protocol "
                    f"{info['protocol']}, firmware {info['fw_major']}.{info['fw_minor']}."
                    f"{info['fw_patch']}, signed commands {'on' if info['signing'] else 'off'}"
                )
            else:
                print("flashed")
            return 0
    except (TensegrityError, ValueError) as e:
        print(f"tensegrity: error: {e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt as e:
        stopped = "; motors stopped" if _hardware_command(args) else ""
        how = "terminated (SIGTERM)" if isinstance(e, Terminated) else "interrupted"
        print(f"tensegrity: {how}{stopped}", file=sys.stderr)
        return 143 if isinstance(e, Terminated) else 130
    except EOFError:
        print(
            "tensegrity: error: the operator's input closed; use --auto for unattended runs",
            file=sys.stderr,
        )
        return 1
    parser.error(f"unknown command {args.command!r}")


if __name__ == "__main__":
    sys.exit(main())
