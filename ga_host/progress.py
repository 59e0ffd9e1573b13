"""Progress reporting on stderr: a tqdm bar on a terminal, plain lines in a log.

An evolution's shows the generation, best and mean fitness, the best individual's threshold, the
rate (seconds per generation) and the ETA, both from :class:`GenerationRate`; :class:`WorkProgress` a piece
of work of known size; :class:`CountProgress` a count without a total (frames recorded). Nothing here goes
to stdout.

The first generation of a session carries the warm-up (the pool's worker processes started on the first
submit, each importing the plant, building its arenas and loading the numba kernels -- compiling them, on a
fresh checkout): measured at 1.7-4.1 s against 0.3-0.6 s for the next ones (20 x 2 x 1000 on 2 workers, load
5-6 on two cores) and 11 s against 0.2 s on a fresh checkout (1 worker). The old rate, elapsed / generations,
kept it in every ETA (2x too high still at the second line when the warm-up is three generations' time), so
the rate leaves it out as soon as a later generation has been timed; after the first generation alone the
ETA is shown as an upper bound (``eta <=N s``).
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from typing import Protocol, TextIO

Clock = Callable[[], float]  #: seconds, monotonic (``time.perf_counter``; a test passes its own)


class GenerationRate:
    """Seconds per generation and the ETA of the generations still to run, the warm-up left out.

    :meth:`start` at the loop's start, :meth:`done` after each generation. The rate is the mean time of the
    generations after the session's first (which carries the warm-up); with only the first one timed, its
    time, and the ETA is an upper bound (:attr:`upper_bound`)."""

    def __init__(self, clock: Clock = time.perf_counter) -> None:
        self._clock = clock
        self._t0 = self._t_first = self._now = 0.0
        self._total = self._done = self._ran = 0

    def start(self, total: int, initial: int) -> None:
        self._total, self._done, self._ran = total, initial, 0
        self._t0 = self._clock()

    def done(self) -> None:
        """One more generation finished (now)."""
        now = self._clock()
        self._done += 1
        self._ran += 1
        if self._ran == 1:
            self._t_first = now
        self._now = now

    @property
    def upper_bound(self) -> bool:
        """True while the rate is the first generation's alone (warm-up included): the ETA is at most that."""
        return self._ran < 2

    @property
    def seconds_per_generation(self) -> float:
        if self._ran == 0:
            return 0.0
        if self._ran == 1:
            return self._t_first - self._t0
        return (self._now - self._t_first) / (self._ran - 1)

    @property
    def eta_s(self) -> float:
        return self.seconds_per_generation * max(0, self._total - self._done)

    def text(self) -> str:
        """``0.23 s/gen eta 12 s`` (``eta <=45 s`` after the first generation alone)."""
        bound = "<=" if self.upper_bound and self._done < self._total else ""
        return f"{self.seconds_per_generation:.2f} s/gen eta {bound}{self.eta_s:.0f} s"


class Progress(Protocol):
    """What the evolution loop reports to."""

    def start(self, total: int, initial: int) -> None: ...

    def update(self, row: dict[str, float]) -> None: ...

    def close(self) -> None: ...


class NullProgress:
    """Reports nothing."""

    def start(self, total: int, initial: int) -> None:
        pass

    def update(self, row: dict[str, float]) -> None:
        pass

    def close(self) -> None:
        pass


class BarProgress:
    """tqdm bar over generations with best / mean / threshold in the postfix."""

    #: tqdm's bar without its own rate and remaining time (they would count the warm-up): ours are in the postfix
    BAR_FORMAT = "{desc}: {percentage:3.0f}%|{bar}| {n_fmt}/{total_fmt} [{elapsed}{postfix}]"

    def __init__(self, stream: TextIO | None = None, clock: Clock = time.perf_counter) -> None:
        self._stream = stream or sys.stderr
        self._bar = None
        self._rate = GenerationRate(clock)

    def start(self, total: int, initial: int) -> None:
        from tqdm import tqdm

        self._rate.start(total, initial)
        self._bar = tqdm(
            total=total,
            initial=initial,
            file=self._stream,
            unit="gen",
            desc="evolve",
            dynamic_ncols=True,
            bar_format=self.BAR_FORMAT,
        )

    def update(self, row: dict[str, float]) -> None:
        assert self._bar is not None, "start() first"
        self._rate.done()
        self._bar.set_postfix_str(
            f"gen {int(row['generation'])} best {row['best']:.4f} mean {row['mean']:.4f} "
            f"thr {row['best_threshold']:.3f}; {self._rate.text()}",
            refresh=False,
        )
        self._bar.update(1)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()


class LogProgress:
    """One plain line per generation (for logs and pipes, where a bar would be noise)."""

    def __init__(self, stream: TextIO | None = None, clock: Clock = time.perf_counter) -> None:
        self._stream = stream or sys.stderr
        self._total = 0
        self._done = 0
        self._rate = GenerationRate(clock)

    def start(self, total: int, initial: int) -> None:
        self._total, self._done = total, initial
        self._rate.start(total, initial)

    def update(self, row: dict[str, float]) -> None:
        self._done += 1
        self._rate.done()
        print(
            f"evolve gen {int(row['generation'])} ({self._done}/{self._total}) best {row['best']:.4f} "
            f"mean {row['mean']:.4f} thr {row['best_threshold']:.3f} mean-thr {row['mean_threshold']:.3f} "
            f"{self._rate.text()}",
            file=self._stream,
            flush=True,
        )

    def close(self) -> None:
        pass


def make_progress(mode: str) -> Progress:
    """``auto`` (bar on a terminal, lines otherwise), ``bar``, ``log`` or ``none``."""
    if mode == "auto":
        mode = "bar" if sys.stderr.isatty() else "log"
    return {"bar": BarProgress, "log": LogProgress, "none": NullProgress}[mode]()


class WorkProgress:
    """Progress of one long piece of work measured in units (rover-cycles, chunks, cycles) on stderr.

    A tqdm bar on a terminal; otherwise one line per tenth of the work (``desc 30 % (3000/10000 unit) 4 s``),
    the 100 % line when it is complete (never for work that failed half-way); nothing when ``quiet``.
    :meth:`add` takes units done since the last call; :meth:`close` ends the bar.
    """

    def __init__(self, desc: str, total: int, unit: str, *, quiet: bool = False, stream: TextIO | None = None) -> None:
        self._stream = stream or sys.stderr
        self.desc, self.total, self.unit = desc, max(1, int(total)), unit
        self.done = 0
        self._quiet = quiet
        self._t0 = time.perf_counter()
        self._next_line = -(-self.total // 10)  #: the first tenth, rounded up: ceil(total / 10)
        self._bar = None
        if not quiet and self._stream.isatty():
            from tqdm import tqdm

            self._bar = tqdm(total=self.total, file=self._stream, unit=unit, desc=desc, dynamic_ncols=True)

    def add(self, n: int) -> None:
        self.done += int(n)
        if self._quiet:
            return
        if self._bar is not None:
            self._bar.update(int(n))
            return
        if self.done >= self._next_line:  # each tenth once; the last line when the work is complete
            self._line()
            tenths = self.done * 10 // self.total  # the next line at the next tenth, ceil((tenths + 1) * total / 10)
            self._next_line = -(-(tenths + 1) * self.total // 10) if self.done < self.total else 1 << 62

    def _line(self) -> None:
        pct = 100 * self.done // self.total
        print(
            f"{self.desc} {pct} % ({self.done}/{self.total} {self.unit}) {time.perf_counter() - self._t0:.0f} s",
            file=self._stream,
            flush=True,
        )

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None
        self._quiet = True  # closed: report nothing more


class PartsBar:
    """A ``progress(done, total)`` callback (the evaluator's, a trace reader's) on a :class:`WorkProgress` (made
    on first call)."""

    def __init__(self, desc: str, quiet: bool, unit: str = "parts") -> None:
        self.desc, self.quiet, self.unit = desc, quiet, unit
        self._bar: WorkProgress | None = None

    def __call__(self, done: int, total: int) -> None:
        if self._bar is None:
            self._bar = WorkProgress(self.desc, total, self.unit, quiet=self.quiet)
        self._bar.add(done - self._bar.done)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()


COUNT_LINE_INTERVAL_S = 5.0  #: a :class:`CountProgress` in a log: one line at most this often


class CountProgress:
    """A count without a known total (frames recorded) on stderr: a tqdm counter on a terminal; otherwise a
    line ``desc: N unit (T s)`` at most every ``COUNT_LINE_INTERVAL_S``; nothing when ``quiet``.
    :meth:`set` takes the count so far."""

    def __init__(self, desc: str, unit: str, *, quiet: bool = False, stream: TextIO | None = None) -> None:
        self._stream = stream or sys.stderr
        self.desc, self.unit, self.done = desc, unit, 0
        self._quiet = quiet
        self._t0 = self._last_line = time.perf_counter()
        self._bar = None
        if not quiet and self._stream.isatty():
            from tqdm import tqdm

            self._bar = tqdm(file=self._stream, unit=unit, desc=desc, dynamic_ncols=True)

    def set(self, done: int) -> None:
        step, self.done = int(done) - self.done, int(done)
        if self._quiet:
            return
        if self._bar is not None:
            self._bar.update(step)
            return
        now = time.perf_counter()
        if now - self._last_line >= COUNT_LINE_INTERVAL_S:
            self._last_line = now
            print(f"{self.desc}: {self.done} {self.unit} ({now - self._t0:.0f} s)", file=self._stream, flush=True)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None
        self._quiet = True
