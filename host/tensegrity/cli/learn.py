"""tensegrity learn: learn a gait by trial and error, journaled, resumable."""

from __future__ import annotations

import argparse
import contextlib

from .. import TensegrityError
from ..learn.profiles import ALGORITHMS, MAXIMISER_NAMES, PROFILES
from ..robots import DEFAULT_ROBOT, ROBOTS, is_hardware, parse_robot_spec
from .args import check_config, int_at_least, path_arg, robot_spec, seed_number
from .output import Progress, num, say
from .signals import Terminated, checkpoint, import_numerics, sigterm_interrupts


def add_parser(sub) -> None:
    learn = sub.add_parser(
        "learn",
        help="learn a gait by trial and error",
        description="Learn a gait by trial and error. Every trial is saved as it finishes; "
        "an interrupted run continues with --resume DIR.",
    )
    learn.add_argument(
        "--robot",
        type=robot_spec,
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
        type=int_at_least(1, "--trials"),
        default=None,
        help="trials to learn from (default 30); with --resume, the run's new target",
    )
    learn.add_argument(
        "--seed",
        type=seed_number,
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
        type=path_arg,
        default=None,
        metavar="DIR",
        help="run directory to create, new or empty (default runs/DATE-ALGORITHM-seedN)",
    )
    learn.add_argument(
        "--resume",
        type=path_arg,
        default=None,
        metavar="DIR",
        help="continue the run in DIR (its settings; --trials may extend it)",
    )
    learn.add_argument(
        "--remeasure",
        type=int_at_least(0, "--remeasure"),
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
        "--record",
        action="store_true",
        help="a camera tracker saves each trial's annotated video in DIR/video/",
    )
    learn.add_argument(
        "--auto",
        action="store_true",
        help="on a real robot, keep every trial without asking (a rig that resets itself)",
    )
    learn.set_defaults(run=run)


def run(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
    import datetime as _dt
    import secrets

    robot = args.robot or DEFAULT_ROBOT
    if args.resume is not None:
        from ..journal import read_info

        robot = str(read_info(args.resume).get("settings", {}).get("robot", DEFAULT_ROBOT))
    check_config(robot)  # a mistake in a robot file is said at once, before the heavy imports
    import_numerics(robot)
    from ..run import LearningRun, RunSettings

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
        from ..learn.priors import check_prior_spec

        check_prior_spec(args.prior)
        out = args.out
        if out is None:
            from ..journal import new_directory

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
        if args.record:
            run.source.record_dir = run.path / "video"
        for warning in run.journal.warnings:
            say(f"tensegrity: warning: {warning}")
        s = run.settings
        if not args.quiet:
            if args.resume is not None:
                say(f"resuming {run.path}: {run.n_trials_done} of {s.trials} trials done")
            else:
                say(
                    f"run {run.path}: {s.algorithm}, profile {s.profile}, robot {s.robot}, "
                    f"seed {s.seed}, {s.trials} trials"
                )
        progress = _TrialProgress(s.trials, run.n_trials_done, quiet=args.quiet)
        try:
            checkpoint()
            with sigterm_interrupts():
                run.run(on_record=progress)
        except KeyboardInterrupt as e:
            progress.close()
            stopped = "; motors stopped" if is_hardware(robot) else ""
            how = "terminated (SIGTERM)" if isinstance(e, Terminated) else "interrupted"
            say(
                f"\n{how}{stopped}; every finished trial is saved. Resume with:\n"
                f"  tensegrity learn --resume {run.path}"
            )
            return 143 if isinstance(e, Terminated) else 130
        except TensegrityError as e:
            progress.close()
            notes = "".join(f"\n  ({note})" for note in getattr(e, "__notes__", ()))
            say(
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


class _TrialProgress:
    """The run's progress line: the trial, its gait, its speed and status, the best so far."""

    def __init__(self, total: int, done: int, quiet: bool = False) -> None:
        self.bar = Progress(total, done, quiet=quiet)
        self.best: float | None = None

    def __call__(self, record) -> None:
        if record.value is not None:
            self.best = record.value if self.best is None else max(self.best, record.value)
        done = record.trial + (record.value is not None)
        x = " ".join(num(v, 3) for v in record.x)
        speed = "-" if record.speed_cm_s is None else f"{num(record.speed_cm_s, 2):>6s}"
        best = "-" if self.best is None else num(self.best, 2)
        self.bar.update(
            done,
            prefix=f"trial {done:3d}/{self.bar.total} ",
            suffix=f" x=({x}) {speed} cm/s {record.status:7s} best {best} cm/s",
        )

    def close(self) -> None:
        self.bar.close()


def _check_learn_options(args: argparse.Namespace, robot: str) -> None:
    if args.record:
        from ..config import load

        if not robot.endswith(".toml") or load(robot)["tracker"]["kind"] != "camera":
            raise ValueError(
                f'--record needs a camera tracker ([tracker] kind = "camera"); robot {robot} '
                "has none"
            )
    """Options that do nothing on this robot are said so; what would fail at the end, fails now."""
    kind, _ = parse_robot_spec(robot)
    if args.render_best:
        if kind != "sim":
            say(
                f"tensegrity: warning: --render-best does nothing on {robot}: only a simulated "
                "robot can be rendered"
            )
            args.render_best = False
        else:
            from ..sim.render import check_backend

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
    suspects = run.optimizer.suspects
    for s in suspects:
        gait = " ".join(num(v, 4) for v in s.x)
        if s.remeasured is None:
            verdict = "not re-run yet: not data"
        elif s.confirmed:
            verdict = f"its re-run gave {num(s.remeasured, 2)}: confirmed, the re-run is data"
        else:
            verdict = f"its re-run gave {num(s.remeasured, 2)}: not data (a glitch)"
        print(f"held back: {gait}: {num(s.value, 2)} cm/s, far above every other trial; {verdict}")
    if suspects:
        summary["held_back"] = [
            {
                "x": [float(v) for v in s.x],
                "speed_cm_s": s.value,
                "remeasured_cm_s": s.remeasured,
                "confirmed": s.confirmed,
            }
            for s in suspects
        ]
    if best is not None:
        x, speed = best
        print(
            f"best trial: {' '.join(num(v, 4) for v in x)}: {num(speed, 2)} cm/s "
            "(the luckiest single trial)"
        )
        summary["best_trial"] = {"x": [float(v) for v in x], "speed_cm_s": speed}
    if rec is not None:
        print(
            f"recommended gait: {' '.join(num(v, 4) for v in rec.x)}: model estimate "
            f"{num(rec.estimate, 2)} cm/s (GP posterior mean; its trial gave "
            f"{num(rec.observed, 2)})"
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
                f"re-measured on fresh noise: {num(mean, 2)} +- {num(sd, 2)} cm/s "
                f"(mean +- sd of {len(speeds)} trials)"
            )
            summary["remeasured_cm_s"] = speeds
    run.journal.write_json("summary.json", summary)
    if not args.no_plot:
        from ..experiments.figures import learning_curve_png

        png = learning_curve_png(
            run.journal.records,
            run.path / "learning_curve.png",
            title=f"{run.settings.algorithm} ({run.settings.profile}) on {run.settings.robot}",
        )
        print(f"learning curve: {png}")
    if args.render_best and rec is not None:
        from ..sim.render import render_gait

        variant = parse_robot_spec(run.settings.robot)[1]
        gif = render_gait(rec.x, run.path / "best_gait.gif", variant=variant)
        print(f"recommended gait, rendered: {gif}")


def _operator(robot: str, auto: bool):
    """The config's operator (the simulator's world, for a board in it), else the console's
    for a real robot unless --auto; simulated trials need none."""
    if not is_hardware(robot):
        return None
    from ..rigs import open_operator

    configured = open_operator(robot)
    if configured is not None:
        return configured
    if auto:
        return None
    from ..prompts import ConsoleOperator

    return ConsoleOperator(ask=input, say=say)
