"""`python -m tensegrity` and the `tensegrity` command's entry point (run)."""

import sys


def run() -> int:
    """The command; a Ctrl-C while its modules import, or before main() has its own handler in
    place, is one line too, not a traceback (nothing has run yet: nothing to stop)."""
    try:
        from .cli.main import main

        return main()
    except KeyboardInterrupt:
        print("tensegrity: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(run())
