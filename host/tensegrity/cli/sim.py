"""tensegrity sim: render a gait, map the landscape, calibrate the model, run a virtual board."""

from __future__ import annotations

import argparse
from pathlib import Path

from .. import TensegrityError
from ..sim.models import DEFAULT_MODEL, MODELS
from .args import (
    SEED_MAX,
    Parser,
    int_at_least,
    path_arg,
    seconds_at_most,
    seed_number,
    unit_float,
    writable_file,
)
from .output import say
from .signals import sigint_deferred


def add_parser(sub) -> None:
    sim = sub.add_parser(
        "sim",
        help="the simulated robot: render a gait, map its speeds, calibrate the model, a board",
    )
    simsub = sim.add_subparsers(
        dest="sim_command", required=True, parser_class=Parser, metavar="SIMCOMMAND"
    )
    render = simsub.add_parser(
        "render",
        help="write a GIF of a gait (offscreen)",
        description="Write a GIF of a gait, rendered offscreen with MUJOCO_GL (default egl).",
    )
    render.add_argument(
        "--gait",
        nargs=3,
        type=unit_float,
        required=True,
        metavar=("V1", "V2", "V3"),
        help="motor speeds in [0, 1]",
    )
    render.add_argument("--out", type=path_arg, required=True, help="the GIF file to write")
    render.add_argument(
        "--variant",
        choices=["intact", "damaged", "rigid"],
        default="intact",
        help="which robot (default intact)",
    )
    render.add_argument(
        "--seconds",
        type=seconds_at_most("--seconds", 60.0),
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
        type=seed_number,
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
        type=path_arg,
        default=Path("board.toml"),
        metavar="FILE",
        help="the robot file to write for tensegrity learn --robot FILE (default board.toml, "
        "here; rewritten at each start)",
    )
    sb.add_argument(
        "--model",
        choices=MODELS,
        default=None,
        help="the simulator model (default: the current default)",
    )
    sb.add_argument(
        "--camera",
        action="store_true",
        help="also a simulated webcam over the robot, an MJPEG stream; the robot file's tracker "
        "is then the camera (calibrated from rendered board views, camera.json beside it)",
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
    smap.add_argument("--out", type=path_arg, required=True, help="the map file to write (.json)")
    smap.add_argument(
        "--points",
        type=int_at_least(1, "--points"),
        default=64,
        help="Sobol gaits beside the corners and the centre (default 64)",
    )
    smap.add_argument(
        "--seeds",
        type=int_at_least(1, "--seeds"),
        default=2,
        help="noise seeds each gait is run on (default 2)",
    )
    calib = simsub.add_parser(
        "calibrate",
        help="fit the model's unknown parameters to the paper's figures (CMA-ES)",
    )
    calib.add_argument(
        "--evaluations",
        type=int_at_least(2, "--evaluations"),
        default=48,
        help="parameter sets to score in all (default 48; CMA-ES asks up to 8 at a time)",
    )
    calib.add_argument(
        "--seeds",
        type=int_at_least(1, "--seeds"),
        default=4,
        help="noise seeds each parameter set is scored on (default 4)",
    )
    calib.add_argument(
        "--model",
        choices=MODELS,
        default=DEFAULT_MODEL,
        help=f"the simulator model whose free parameters are fitted (default {DEFAULT_MODEL})",
    )
    calib.add_argument(
        "--out",
        type=path_arg,
        default=Path("calibration.jsonl"),
        help="every candidate's figures, one JSON line each (default calibration.jsonl)",
    )
    calib.add_argument(
        "--search-seed",
        type=int_at_least(0, "--search-seed", SEED_MAX),
        default=0,
        help="CMA-ES's seed: searches with other seeds start alike and part (default 0)",
    )
    calib.add_argument(
        "--resume",
        action="store_true",
        help="continue the search journaled in --out (same model and seeds)",
    )
    calib.add_argument(
        "--validate",
        type=int_at_least(0, "--validate"),
        default=5,
        metavar="K",
        help="re-score the K best candidates on unseen seeds and name the best of those "
        "(default 5; 0: skip)",
    )
    sim.set_defaults(run=run)


def run(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
    if args.sim_command == "board":
        return _board(args)
    if args.sim_command == "render":
        from ..sim.render import check_render_options, render_gait

        check_render_options(args.out, args.seconds, 20)
        path = render_gait(args.gait, args.out, variant=args.variant, seconds=args.seconds)
        print(f"wrote {path}")
        return 0
    if args.sim_command == "map":
        return _map(args)
    from ..sim.calibrate import calibrate_to_file, validate

    def log(score, replayed: bool) -> None:
        tag = "replayed" if replayed else "loss"
        say(
            f"{tag} {score.loss:7.3f}  "
            + "  ".join(f"{k} {v:.3g}" for k, v in score.figures.items())
        )

    if args.resume and not args.out.is_file():
        raise TensegrityError(
            f"--resume: there is no calibration to continue in {args.out}; without --resume "
            "a new one starts there"
        )
    if not args.out.exists():
        writable_file(args.out, "--out")  # before the first candidate's minutes, not after
    best = calibrate_to_file(
        args.out,
        args.evaluations,
        args.seeds,
        on_score=log,
        model=args.model,
        resume=args.resume,
        search_seed=args.search_seed,
    )
    print(f"best on the training seeds: loss {best.loss:.3f}")
    print("  parameters: " + ", ".join(f"{k}={v:.4g}" for k, v in best.params.items()))
    print("  figures: " + ", ".join(f"{k} {v:.3g}" for k, v in best.figures.items()))
    if args.validate:
        say(f"validating the {args.validate} best on unseen seeds (2000 on)")
        ranked = validate(args.out, best=args.validate, seeds=args.seeds)
        for train, val, _ in ranked:
            print(f"  training loss {train:.3f}  validation loss {val:.3f}")
        train, val, params = ranked[0]
        print(
            f"best on unseen seeds: validation loss {val:.3f} (training {train:.3f}): "
            + ", ".join(f"{k}={v:.4g}" for k, v in params.items())
        )
    return 0


def _board(args: argparse.Namespace) -> int:
    with sigint_deferred():
        from ..sim.board import SimBoard
        from ..sim.models import default_params
        from ..vboard import parse_listen, prepare_root
    if args.listen and args.pty:
        raise TensegrityError("--listen and --pty are two links: give one")
    writable_file(args.toml, "--toml")  # and its folder the camera's calibration's, if --camera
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
    stream = None
    try:
        camera = None
        if args.camera:
            from ..sim.stream import WebcamStream

            calib = args.toml.parent / "camera.json"
            print(
                "camera: calibrating the simulated webcam from rendered board views ...", flush=True
            )
            stream = WebcamStream(board, calib).start()
            camera = (stream.url, calib.name, stream.markers.pair_gap_mm)
        toml = _write_board_toml(args.toml, port, world, args, camera)
    except BaseException:
        if stream is not None:
            stream.close()
        board.close()
        raise
    print(f"board: the firmware ({args.board}) on the simulated {args.variant} robot")
    print(f"connect: {port}")
    print(f"world: {world} (ground truth and placing the robot)")
    if stream is not None:
        print(f"camera: {stream.url} (MJPEG; the robot file's tracker)")
    print(f"wrote {toml}: learn with  tensegrity learn --robot {toml}", flush=True)
    try:
        board.serve()
    except KeyboardInterrupt:
        pass
    finally:
        if stream is not None:
            stream.close()
        board.close()
    return 0


BOARD_TOML_MARK = "# written by tensegrity sim board"


def _write_board_toml(
    path: Path, port: str, world: str, args: argparse.Namespace, camera=None
) -> Path:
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
        + (
            "# the simulator's ground truth; for the board's own odometry (IMU) instead, replace\n"
            '# the two lines below with the one line: kind = "imu"\n'
            f'[tracker]\nkind = "world"\nurl = "{world}"\n\n'
            if camera is None
            else "# the simulated webcam (tensegrity sim board --camera), seen by the tracker\n"
            f'[tracker]\nkind = "camera"\ndevice = "{camera[0]}"\ncalibration = "{camera[1]}"\n'
            f"pair_gap_mm = {camera[2]:g}\nmax_age_s = 1.0\n\n"
        )
        + "# the simulator puts the robot back in place between trials\n"
        f'[operator]\nkind = "world"\nurl = "{world}"\n'
    )
    try:
        path.write_text(text, encoding="utf-8")
    except OSError as e:
        raise TensegrityError(f"cannot write --toml {path}: {e.strerror or e}") from None
    return path


def _map(args: argparse.Namespace) -> int:
    import numpy as np

    from ..learn.priors import PriorError, save_map, simulated_map
    from ..robots import parse_robot_spec

    out = Path(args.out)
    if parse_robot_spec(args.robot)[0] != "sim":
        raise PriorError(f"--robot {args.robot!r}: a map is made on sim:VARIANT[@MODEL]")
    if out.suffix != ".json":
        raise PriorError(f"--out {out}: a map is a .json file")
    if out.exists():
        raise PriorError(f"--out {out} exists: give a new file")
    writable_file(out, "--out")  # before the hundreds of trials, not after
    n = 9 + args.points
    say(f"running {args.robot} at {n} gaits on {args.seeds} seed(s): {n * args.seeds} trials")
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
