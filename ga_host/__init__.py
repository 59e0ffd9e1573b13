"""The host: the paper's GA, evaluators, run directories, analyses, and the ``rover`` CLI.

Modules: ``ga`` (the paper's GA operators), ``evolution`` (the generation loop), ``rundir`` (run
directories and checkpoints), ``progress``, ``evaluators`` (in-process, process pool, Dask; plug-ins
``evaluator_*``, among them ``evaluator_hil`` over the bench of :mod:`hil`), ``analyses``, ``plots``,
``report``; ``cli/`` is the ``rover`` command (nothing outside it imports it).
"""
