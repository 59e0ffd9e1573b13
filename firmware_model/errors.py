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
130    (KeyboardInterrupt)         interrupted (Ctrl-C, SIGTERM)
=====  ==========================  =============================================================

Concrete errors derive from one family (and, where callers have long caught a builtin, from
that builtin too: :class:`firmware_model.genome.GenomeError` is also a ``ValueError``).
"""

from __future__ import annotations

EXIT_OK = 0
EXIT_CHECK_FAILED = 1
EXIT_BAD_INPUT = 2
EXIT_LOOP_LOST = 3
EXIT_INTERRUPTED = 130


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


__all__ = [
    "EXIT_BAD_INPUT",
    "EXIT_CHECK_FAILED",
    "EXIT_INTERRUPTED",
    "EXIT_LOOP_LOST",
    "EXIT_OK",
    "BadInputError",
    "CheckFailedError",
    "LoopLostError",
    "RoverError",
]
