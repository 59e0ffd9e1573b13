"""Which genome a genome argument names: a genome file, a genome image, or a run directory (the one resolver).

Every command that takes a genome (``eval``, ``hil``, ``upload``, ``genome pack``, ``firmware export``, ``render``,
``animate``, ``trace replay --genome``, the analyses, ``report``'s pictures) resolves it here, so a run directory
means the same everywhere (CONTRACT.md): its **hall-of-fame best** (``hall_of_fame.json``: the best-ever genome on
the run's fixed validation trials), else -- a run from before the hall of fame, or one stopped before its first
generation was recorded -- its **last generation's best** (``genomes/best_gen_NNN.json``). The analyses may ask for
the last generation's best on purpose (:data:`LAST_BEST`, the paper's "best controller from the last generation
of each run"); it is a second, named choice, never a silent one. :attr:`GenomeSource.description` says which
genome was taken (file and which individual), for the command's line on stderr.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt

from firmware_model.genome import GenomeError, load_any_q14, load_file, quantize
from firmware_model.spec import GENOME_MAGIC
from ga_host.halloffame import HOF_FILE, HallOfFame
from ga_host.rundir import RunDir, RunDirError

HALL_OF_FAME = "hall-of-fame"  #: a run directory's genome: the hall-of-fame best (the default everywhere)
LAST_BEST = "last-best"  #: a run directory's last generation's best (the paper's analyses' choice)
RUN_GENOME_CHOICES = (HALL_OF_FAME, LAST_BEST)


@dataclass(frozen=True)
class GenomeSource:
    """The genome a genome argument named, and what it was."""

    genes_q14: npt.NDArray[np.int16]
    label: str  #: a short name for tables: the file's stem, ``RUN@hof`` or ``RUN@G`` (the last best of generation G)
    description: str  #: which genome was taken: ``run dir X: the hall-of-fame best (...)`` or the file
    run_dir: bool = False  #: named by a run directory (the commands say on stderr which genome it stood for)

    @property
    def genes(self) -> npt.NDArray[np.float64]:
        """The genes as floats on the Q14 grid (what the analyses compute with)."""
        from firmware_model.genome import dequantize

        return dequantize(self.genes_q14)


def resolve_genome(path: str | Path, run_genome: str = HALL_OF_FAME) -> GenomeSource:
    """The genome named by ``path``: a JSON genome file, a genome image or a run directory (``run_genome`` says
    which of its genomes; the hall-of-fame best by default). Raises :class:`GenomeError` for a bad file,
    :class:`RunDirError` for a directory that is not a usable run directory, both one line naming ``path``."""
    p = Path(path)
    if p.is_dir():
        return run_dir_genome(p, run_genome)
    if not p.exists():
        raise GenomeError(f"{path}: no such file (a genome file, image or run directory)")
    if not p.is_file():
        raise GenomeError(f"{path}: not a regular file (a genome file, image or run directory)")
    try:
        genes = load_any_q14(p)
    except GenomeError as exc:  # named once: the reader's messages mostly name the file already
        raise exc if str(path) in str(exc) else GenomeError(f"{path}: {exc}") from exc
    return GenomeSource(genes, p.stem, str(path))


def run_dir_genome(path: str | Path, run_genome: str = HALL_OF_FAME) -> GenomeSource:
    """The genome of run directory ``path``: the hall-of-fame best, else (or for ``LAST_BEST``) its last
    generation's best; RunDirError (one line) for an empty directory, one that is no run directory, or a run
    without a genome yet."""
    if run_genome not in RUN_GENOME_CHOICES:
        raise ValueError(f"run_genome must be one of {RUN_GENOME_CHOICES}, got {run_genome!r}")
    p = Path(path)
    run = RunDir(p)
    if not run.config_path.is_file():
        empty = p.is_dir() and not any(p.iterdir())
        what = "an empty directory is not a run directory" if empty else "not a run directory"
        raise RunDirError(
            f"{path}: not a usable run directory: {what} (no config.json; a genome argument is a genome file, an "
            "image or a run directory of rover evolve)"
        )
    run.read_config()
    if run_genome == HALL_OF_FAME:
        hof = HallOfFame.read(p)  # validated in full: a damaged one is one line
        genome_file = HallOfFame.genome_path(p)
        if hof is not None and hof.best is not None and genome_file.is_file():
            b = hof.best
            return GenomeSource(
                _q14(genome_file),
                f"{p.name}@hof",
                f"run dir {path}: the hall-of-fame best ({HOF_FILE}: generation {b['generation']}, validation "
                f"fitness {b['validation_fitness']:.4f}; {genome_file})",
                run_dir=True,
            )
    try:
        gen = run.last_generation()
    except RunDirError:
        raise RunDirError(
            f"{path}: not a usable run directory: no genome yet (no {HOF_FILE}, no genomes/best_gen_*.json)"
        ) from None
    why = "" if run_genome == LAST_BEST else f"; no hall of fame in {HOF_FILE}"
    return GenomeSource(
        _q14(run.best_genome_path(gen)),
        f"{p.name}@{gen}",
        f"run dir {path}: the last generation's best (generation {gen}{_fitness(run, gen)}; "
        f"{run.best_genome_path(gen)}{why})",
        run_dir=True,
    )


def run_genome_image(path: str | Path, run_genome: str = HALL_OF_FAME) -> tuple[bytes, GenomeSource | None]:
    """``path`` as the bytes a UDS download sends: a genome image exactly as it is (the ECU's own verification
    decides; no source), anything else resolved (:func:`resolve_genome`) and packed."""
    from firmware_model.genome import pack, read_bounded

    p = Path(path)
    if p.is_file():
        data = read_bounded(p)  # GenomeError (naming the file) beyond a genome file's size
        if data[: len(GENOME_MAGIC)] == GENOME_MAGIC:
            return data, None
        try:
            src = resolve_genome(p, run_genome)
        except GenomeError as exc:  # neither an image (no magic) nor a genome file
            raise GenomeError(f"{exc}: not a genome file or image") from exc
    else:
        src = resolve_genome(p, run_genome)
    return pack(src.genes_q14), src


def _q14(path: Path) -> npt.NDArray[np.int16]:
    return quantize(load_file(path))  # GenomeError names the file


def _fitness(run: RunDir, gen: int) -> str:
    """``, fitness F on its generation's trials`` from generations.csv, or nothing when the row is not there."""
    try:
        rows = [r for r in run.read_rows() if r["generation"] == gen]
    except (RunDirError, ValueError, OSError):
        return ""
    return f", fitness {rows[-1]['best']:.4f} on its generation's trials" if rows else ""
