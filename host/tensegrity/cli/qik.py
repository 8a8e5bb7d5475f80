"""tensegrity qik: find the tether's Qik controllers and give a new one its device id."""

from __future__ import annotations

import argparse

from .args import Parser, int_at_least


def add_parser(sub) -> None:
    qik = sub.add_parser(
        "qik",
        help="set up Pololu Qik 2s9v1 controllers: find their ids, give a new one its id",
        description="A new Qik 2s9v1 answers to device id 9; the tether's config names the ids "
        "of its controllers (0 and 1 by default). Give each controller its id with only it on "
        "the serial line.",
    )
    qsub = qik.add_subparsers(
        dest="qik_command", required=True, parser_class=Parser, metavar="QIKCOMMAND"
    )
    scan = qsub.add_parser("scan", help="list the device ids that answer on the line")
    setid = qsub.add_parser("set-id", help="give the controller on the line a device id")
    for p_ in (scan, setid):
        p_.add_argument("--port", required=True, help="the serial port of the Qik line")
        p_.add_argument(
            "--baud",
            type=int_at_least(1200, "--baud"),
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
    qik.set_defaults(run=run)


def run(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
    from ..robots.qik import scan, set_device_id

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
