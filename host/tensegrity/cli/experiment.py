"""tensegrity experiment: a campaign of learning runs, on this machine or a dask cluster."""

from __future__ import annotations

import argparse
import contextlib
import os

from .args import int_at_least, path_arg
from .output import Progress, say
from .signals import Terminated, sigint_deferred, sigterm_interrupts


def add_parser(sub) -> None:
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
        type=int_at_least(1, "--replicates"),
        default=None,
        help="replicates per condition (default: the campaign's, 20 for paper)",
    )
    exp.add_argument(
        "--trials",
        type=int_at_least(1, "--trials"),
        default=None,
        help="trials per replicate (default: the campaign's, 30 for paper)",
    )
    exp.add_argument(
        "--out",
        type=path_arg,
        default=None,
        metavar="DIR",
        help="campaign directory to create (default campaigns/DATE-NAME)",
    )
    exp.add_argument(
        "--resume", type=path_arg, default=None, metavar="DIR", help="continue the campaign in DIR"
    )
    exp.add_argument(
        "--workers",
        type=int_at_least(1, "--workers"),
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
    exp.set_defaults(run=run)


def run(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
    import datetime as _dt

    with sigint_deferred():
        from ..experiments.campaign import load_campaign
        from ..experiments.runner import CampaignRun, dask_executor, default_executor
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
            from ..journal import new_directory

            stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
            out = new_directory("campaigns", f"{stamp}-{campaign.name}")
        run = CampaignRun.create(campaign, out)
    run.lock()  # another experiment on it is refused now, naming its pid, not per replicate
    c = run.campaign
    executor = dask_executor(args.scheduler) if args.scheduler else default_executor(args.workers)
    where = args.scheduler or f"{args.workers or os.cpu_count()} processes"
    if not args.quiet:
        say(
            f"campaign {c.name} in {run.directory}: {len(c.conditions)} conditions x "
            f"{c.replicates} replicates x {c.trials} trials, on {where}"
        )
    progress = Progress(0, None, width=30, quiet=args.quiet, log_every_s=10)

    def bar(done: int, total: int) -> None:
        progress.update(done, total, suffix=f" {done}/{total} trials")

    # SIGTERM (a scheduler's, a service manager's, kill) stops the workers too: left alone they
    # would finish their jobs, then wait for more from a parent that is gone, forever
    try:
        with sigterm_interrupts():
            try:
                run.run(executor, on_progress=bar)
            except KeyboardInterrupt:
                _stop_workers(executor)
                raise
            finally:
                executor.shutdown(wait=True, cancel_futures=True)
    except KeyboardInterrupt as e:
        progress.close()
        how = "terminated (SIGTERM)" if isinstance(e, Terminated) else "interrupted"
        say(
            f"\n{how}; every finished trial is saved. Continue with:\n"
            f"  tensegrity experiment --resume {run.directory}"
        )
        return 143 if isinstance(e, Terminated) else 130
    progress.close()
    run.unlock()  # done: its report (and anyone's) may read it as finished
    print(f"campaign directory: {run.directory}")
    if not args.no_report:
        from ..experiments.report import write_report

        paths = write_report(run.directory)
        print(f"report: {paths['markdown']} and {paths['html']}")
    return 0


def _stop_workers(executor) -> None:
    """End a process pool's workers now (their journals keep every finished trial; a trial cut
    short is run again on --resume); a dask cluster's jobs are cancelled with the futures."""
    for process in list((getattr(executor, "_processes", None) or {}).values()):
        with contextlib.suppress(Exception):
            process.terminate()
