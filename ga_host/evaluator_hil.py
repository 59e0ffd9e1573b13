"""Plug-in: ``rover evolve --evaluator hil --bus SPEC`` -- the GA evaluating through the HIL bench.

Registers the ``hil`` evaluator kind (:class:`hil.bench.HilEvaluator`: each genome uploaded
by UDS and run on firmware + plant over the bus, one genome after another). Slow; for
verifying a few individuals, since it must give the fast path's results bit for bit.
"""

from __future__ import annotations

from ga_host.evaluators import Evaluator, register_evaluator

DEFAULT_BUS = "virtual:hil"


def _hil_factory(bus: str | None = None, scheduler: str | None = None, **_: object) -> Evaluator:
    if scheduler:
        raise ValueError("--scheduler is for the fast path; the HIL evaluator runs on one bench")
    from hil.bench import HilEvaluator

    return HilEvaluator(bus=bus or DEFAULT_BUS)


register_evaluator("hil", _hil_factory)
