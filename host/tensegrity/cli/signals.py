"""Ctrl-C and SIGTERM: held back while the numerical libraries import, raised as
KeyboardInterrupt (SIGTERM as its subclass Terminated) so that every command stops its motors,
closes its journal and says how to continue."""

from __future__ import annotations

import contextlib
import signal
import threading

from ..robots import parse_robot_spec


class Terminated(KeyboardInterrupt):
    """SIGTERM, taken as Ctrl-C is: the motors stop, the journal is closed, exit 143."""


def _on_sigterm(signum, frame) -> None:
    raise Terminated


@contextlib.contextmanager
def sigterm_interrupts():
    """SIGTERM raises Terminated in the main thread while the block runs."""
    main_thread = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, _on_sigterm) if main_thread else None
    try:
        yield
    finally:
        if main_thread:
            signal.signal(signal.SIGTERM, previous)


_interrupted = False


def on_sigint(signum: int, frame: object) -> None:
    global _interrupted
    _interrupted = True
    raise KeyboardInterrupt


def checkpoint() -> None:
    """Raise the Ctrl-C that a library's catch-all swallowed while it was being imported."""
    if _interrupted:
        raise KeyboardInterrupt


@contextlib.contextmanager
def sigint_deferred():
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
    checkpoint()


def import_numerics(robot: str | None) -> None:
    """The heavy imports of a command, done at once with Ctrl-C deferred."""
    with sigint_deferred():
        import numpy  # noqa: F401
        import scipy.linalg  # noqa: F401
        import scipy.optimize  # noqa: F401
        import scipy.stats.qmc  # noqa: F401  (the maximiser's Sobol points)

        from .. import run  # noqa: F401

        if robot is not None and parse_robot_spec(robot)[0] == "sim":
            from ..sim import load_mujoco

            load_mujoco()
