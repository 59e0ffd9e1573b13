"""The host: the paper's GA, evaluators, run directories, analyses, and the ``rover`` CLI.

Modules:

* ``ga`` -- the paper's GA (II.B): parameters, ranking, truncation selection, elitism, mutation
* ``evolution`` -- the generation loop: GA + evaluator + run directory, resumable
* ``rundir`` -- the run directory of ``rover evolve``: layout, config, per-generation records, checkpoint
* ``halloffame`` -- the best-ever genome, by re-evaluation on one fixed validation trial set
* ``progress`` -- progress of an evolution on stderr: a tqdm bar on a terminal, one line per generation in a log
* ``evaluators`` -- the ``Evaluator`` base class, in-process, the registry of kinds (plug-ins: ``rover_hil.evaluators``)
* ``evaluator_pool`` -- the local process pool (``--workers N``) and the chunk plumbing it shares with Dask
* ``evaluator_dask`` -- the Dask evaluator (``--scheduler ADDRESS``): the pool's chunks on a cluster
* ``evaluator_hil`` -- the ``hil`` plug-in: the GA evaluating through the bench of :mod:`hil`
* ``genome_source`` -- the one resolver of a genome argument: a genome file, an image or a run directory (its
  hall-of-fame best, else its last generation's best), and what it took
* ``analyses`` -- the paper's analyses as computations (Fig. 4, Fig. 6) and the controller loaders they share
* ``results`` -- the analyses' result types (Fig. 4, Fig. 6, the sweep) as frozen dataclasses and their JSON
* ``robustness_results`` -- Fig. 5's result types: per terrain over arena seeds, per arena over controllers
* ``robustness`` -- Fig. 5: the best controllers from random poses on each terrain, over several arenas
* ``threshold_sweep`` -- the threshold landscape: fitness as the threshold gene alone is swept
* ``behaviour`` -- ``rover analyze behaviour``: how controllers drive and how and where their trials end
* ``behaviour_record`` -- the per-cycle recorder of ``behaviour``: what every rover of a batch did
* ``plots`` -- the paper's figures with matplotlib (PNG): Fig. 4 curves, Fig. 5 bars, Fig. 6 swap, the sweep
* ``animation`` -- one trial animated: the footprint over the arena, ground rays by activation, visited squares
* ``animation_frames`` -- the animation's frames: the arena drawn once, the moving parts and the state line per frame
* ``html_report`` -- ``rover report``: one self-contained HTML page of one or several runs
* ``report`` -- ``docs/results.md`` from the run directories and the analyses' JSON, beside the paper
* ``cli`` -- (subpackage) the ``rover`` command; nothing outside it imports it
"""
