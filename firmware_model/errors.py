"""The project's one error family: every user-visible failure is a :class:`RoverError`.

The base lives here because ``firmware_model`` imports no other project package, so every
package can derive from it. A family says what happened *for the user* and carries the
``rover`` command's exit code (README.md, "Exit codes"):

=====  ==========================  =============================================================
code   family                      meaning
=====  ==========================  =============================================================
0      --                          ok
1      :class:`CheckFailedError`   a check failed: replay mismatch, upload refused, a disturbed run
2      :class:`BadInputError`      usage or bad input (files, numbers, bus specs, run directories)
3      :class:`LoopLostError`      the loop could not go on: ECU or plant lost, the bus failed
130    (KeyboardInterrupt)         interrupted (SIGINT / Ctrl-C or SIGTERM, every command)
=====  ==========================  =============================================================

The signal policy lives here too, so the ``rover`` command and the bench's child processes share it:
:func:`stop_on_signals` turns the first SIGINT or SIGTERM into :class:`Interrupted` (a
``KeyboardInterrupt``), so every ``finally`` runs -- children stopped, temporary directories removed,
partial outputs never left half-written -- and the caller exits :data:`EXIT_INTERRUPTED`; :func:`signals_held`
holds a signal for the few steps that must be done together. A second signal
while the command is stopping does not cut the stop short (SIGKILL does; what a SIGKILL leaves behind,
the next start cleans: :mod:`firmware_model.scratch`).

Concrete errors derive from one family (and, where callers have long caught a builtin, from
that builtin too: :class:`firmware_model.genome.GenomeError` is also a ``ValueError``).
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator
from types import FrameType

EXIT_OK = 0
EXIT_CHECK_FAILED = 1
EXIT_BAD_INPUT = 2
EXIT_LOOP_LOST = 3
EXIT_INTERRUPTED = 130
#: the signals that stop a command cleanly, each with exit code :data:`EXIT_INTERRUPTED`
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


class RoverError(Exception):
    """Base of every error the project raises for a user-visible condition; the message is one line."""

    exit_code: int = EXIT_BAD_INPUT


class BadInputError(RoverError):
    """Usage or bad input: a file, number, bus spec or run directory the command cannot take."""

    exit_code = EXIT_BAD_INPUT


class CheckFailedError(RoverError):
    """The command ran but a check failed: a replay mismatch, a refused upload, a disturbed run."""

    exit_code = EXIT_CHECK_FAILED


class LoopLostError(RoverError):
    """The loop could not go on: the ECU or the plant was lost, or the bus failed under a node."""

    exit_code = EXIT_LOOP_LOST


class Interrupted(KeyboardInterrupt):
    """A stop signal arrived (:func:`stop_on_signals`); ``signame`` is ``SIGINT`` or ``SIGTERM``."""

    def __init__(self, signum: int) -> None:
        self.signame = signal.Signals(signum).name
        super().__init__(self.signame)


@contextlib.contextmanager
def stop_on_signals() -> Iterator[None]:
    """Inside the block the first SIGINT or SIGTERM raises :class:`Interrupted`; later ones are let pass (the
    stop goes on); on leaving, the previous handlers are back. Outside the main thread (where Python
    runs no signal handler) it does nothing.

    SIGINT is set explicitly: a process started in the background by a non-interactive shell inherits
    SIGINT *ignored*, and Python keeps it ignored, so a ``kill -INT`` would otherwise do nothing."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    stopping: list[int] = []

    def on_signal(signum: int, frame: FrameType | None) -> None:
        if not stopping:
            stopping.append(signum)
            if _HELD:  # inside signals_held(): raised where that block ends
                _HELD[-1].append(signum)
                return
            raise Interrupted(signum)

    saved = {s: signal.getsignal(s) for s in STOP_SIGNALS}
    for s in STOP_SIGNALS:
        signal.signal(s, on_signal)
    try:
        yield
    finally:
        for s, handler in saved.items():
            signal.signal(s, signal.SIG_DFL if handler is None else handler)  # None: not set from Python


#: the signals :func:`signals_held` is holding (main thread only), innermost block last
_HELD: list[list[int]] = []


@contextlib.contextmanager
def signals_held() -> Iterator[None]:
    """Inside :func:`stop_on_signals`, a stop signal arriving in this block does not interrupt it: it is raised
    (:class:`Interrupted`) where the block ends -- for steps that must happen together or not at all (a trace
    file and the thread that writes it: either both exist for the ``finally`` to stop, or neither). If the block
    raises, that exception goes on instead. Outside the main thread it does nothing."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    _HELD.append([])
    try:
        yield
    finally:
        pending = _HELD.pop()
    if pending:
        raise Interrupted(pending[0])


__all__ = [
    "EXIT_BAD_INPUT",
    "EXIT_CHECK_FAILED",
    "EXIT_INTERRUPTED",
    "EXIT_LOOP_LOST",
    "EXIT_OK",
    "STOP_SIGNALS",
    "BadInputError",
    "CheckFailedError",
    "Interrupted",
    "LoopLostError",
    "RoverError",
    "signals_held",
    "stop_on_signals",
]
