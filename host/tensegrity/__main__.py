"""`python -m tensegrity` and the `tensegrity` command's entry point (run)."""

import sys


def run() -> int:
    """The command; a Ctrl-C while its modules import is one line too, not a traceback."""
    try:
        from .cli.main import main
    except KeyboardInterrupt:
        print("tensegrity: interrupted", file=sys.stderr)
        return 130
    return main()


if __name__ == "__main__":
    sys.exit(run())
