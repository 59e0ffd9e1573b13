"""The host: the paper's GA, evaluators, run directories, analyses, and the ``rover`` CLI.

Modules: ``ga`` (the paper's GA operators), ``evolution`` (the generation loop), ``rundir`` (run
directories and checkpoints), ``progress``, ``evaluators`` (the ``Evaluator`` base class, in-process, the
registry of kinds: plug-ins are entry points of the group ``rover_hil.evaluators``), ``evaluator_pool`` (the
local process pool and the chunk plumbing it shares with Dask), ``evaluator_dask``, ``evaluator_hil`` (the
``hil`` plug-in, over the bench of :mod:`hil`), ``analyses``, ``results`` (the analyses' result types and their
JSON), ``robustness_results`` (Fig. 5's), ``behaviour`` (how controllers drive and how their trials end) over
``behaviour_record`` (its per-cycle observer), ``plots``, ``report``; ``cli/`` is the ``rover`` command (nothing
outside it imports it).
"""
