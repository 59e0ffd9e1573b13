"""The run directory of ``rover evolve``: its layout, config, per-generation records and atomic checkpoint.

Layout::

    DIR/config.json              every parameter (GAParams), evaluator, versions
    DIR/generations.csv          generation,best,mean,std,best_threshold,mean_threshold,seconds
    DIR/genomes/best_gen_NNN.json   best genome of each generation (JSON genome file)
    DIR/last_population/ind_NNN.json  the whole last evaluated population, index order
    DIR/last_population/fitness.csv   index,fitness,rank of that population
    DIR/checkpoint.json          after every generation: next generation, population (Q14),
                                 both generators' states, the rows so far (written atomically)

Generations are numbered from 0 (the random initial population). Everything that
decides the result is in the checkpoint; on resume generations.csv is rewritten from it,
so a kill between writing a row and writing the checkpoint cannot leave a stray row.

A checkpoint is validated in full when it is read (:func:`parse_checkpoint`: generation range,
one row per generation numbered 0.., population shape and gene ranges, both generators'
states), so a hand-edited or damaged one is refused with one line before anything is written.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import platform
from collections.abc import Mapping
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from firmware_model.atomic_file import atomic_write_text
from firmware_model.errors import BadInputError
from firmware_model.genome import GENE_MAX_Q14, GENE_MIN_Q14, dequantize, load_file, to_json_text
from firmware_model.spec import N_GENES
from ga_host.ga import GAParams

CSV_COLUMNS = ("generation", "best", "mean", "std", "best_threshold", "mean_threshold", "seconds")
ROW_INT_FIELDS = ("trial_seed", "best_index")  #: per-row integers the checkpoint keeps besides the CSV columns
#: one generation's row (generations.csv, the checkpoint's ``rows``): column -> number; generation and the
#: :data:`ROW_INT_FIELDS` are ints
Row = dict[str, float]
MAX_CHECKPOINT_BYTES = 256 * 1024 * 1024  #: larger checkpoint files are refused before reading
CHECKPOINT_FORMAT = "rover-checkpoint"
CHECKPOINT_VERSION = 1
#: parameters that may differ between a run and its resumption (they do not change results)
RESUMABLE_CHANGES = ("generations",)


class RunDirError(BadInputError, ValueError):
    """A run directory that cannot be used as asked (exists, other config, corrupt)."""


def versions() -> dict[str, str]:
    """Versions of what decides the numbers: python, numpy, pymunk, this project."""
    out = {"python": platform.python_version(), "numpy": np.__version__}
    for dist in ("pymunk", "rover-hil"):
        try:
            out[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            out[dist] = "unknown"
    return out


def format_row(row: Row) -> list[str]:
    """A generations.csv row: floats with repr precision (exact round trip), ints as ints."""
    return [str(int(row[c])) if c == "generation" else repr(float(row[c])) for c in CSV_COLUMNS]


def rows_to_csv(rows: list[Row]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(CSV_COLUMNS)
    for r in rows:
        w.writerow(format_row(r))
    return buf.getvalue()


@dataclass
class Checkpoint:
    """The state between two generations: enough to continue bit for bit."""

    params: dict[str, Any]
    next_generation: int
    population_q14: npt.NDArray[np.int16]  #: (P, 43) int16: the population about to be evaluated
    rng_ga_state: Mapping[str, Any]
    rng_trials_state: Mapping[str, Any]
    rows: list[Row]


class RunDir:
    """One evolution's directory (see the module docstring for the layout)."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)

    @property
    def config_path(self) -> Path:
        return self.path / "config.json"

    @property
    def csv_path(self) -> Path:
        return self.path / "generations.csv"

    @property
    def checkpoint_path(self) -> Path:
        return self.path / "checkpoint.json"

    @property
    def genomes_dir(self) -> Path:
        return self.path / "genomes"

    @property
    def last_population_dir(self) -> Path:
        return self.path / "last_population"

    def best_genome_path(self, generation: int) -> Path:
        return self.genomes_dir / f"best_gen_{generation:03d}.json"

    # --- creation and config -------------------------------------------------
    def create(self, params: GAParams, evaluator: str) -> None:
        """Start a new run: refuse a directory that already holds anything."""
        if self.path.exists() and (not self.path.is_dir() or any(self.path.iterdir())):
            raise RunDirError(f"{self.path} already exists and is not empty (use --resume to continue it)")
        self.genomes_dir.mkdir(parents=True, exist_ok=True)
        self.write_config(params, evaluator)
        atomic_write_text(self.csv_path, rows_to_csv([]))

    def write_config(self, params: GAParams, evaluator: str) -> None:
        cfg = {
            "format": "rover-run",
            "version": 1,
            "params": params.to_dict(),
            "evaluator": evaluator,
            "versions": versions(),
            "resumes": [],
        }
        atomic_write_text(self.config_path, json.dumps(cfg, indent=2, sort_keys=True) + "\n")

    def record_resume(self, params: GAParams, evaluator: str, at_generation: int) -> list[str]:
        """Note a resumption in config.json (params may have more generations; versions of this process).

        Returns the names of packages whose versions differ from the run's creation (results
        may then differ from an unbroken run).
        """
        cfg = self.read_config()
        now = versions()
        changed = sorted(k for k, v in now.items() if cfg.get("versions", {}).get(k) != v)
        cfg["params"] = params.to_dict()
        cfg.setdefault("resumes", []).append({"at_generation": at_generation, "evaluator": evaluator, "versions": now})
        atomic_write_text(self.config_path, json.dumps(cfg, indent=2, sort_keys=True) + "\n")
        return changed

    def read_config(self) -> dict[str, Any]:
        if not self.config_path.is_file():
            raise RunDirError(f"{self.path} is not a run directory (no config.json)")
        try:
            cfg = json.loads(self.config_path.read_text())
            GAParams(**cfg["params"])
        except (json.JSONDecodeError, KeyError, TypeError) as exc:
            raise RunDirError(f"{self.config_path} is not a valid run config: {exc}") from exc
        return cfg

    def params(self) -> GAParams:
        return GAParams(**self.read_config()["params"])

    # --- per generation ------------------------------------------------------
    def write_best_genome(self, generation: int, genes: npt.NDArray[np.float64]) -> None:
        self.genomes_dir.mkdir(parents=True, exist_ok=True)
        atomic_write_text(self.best_genome_path(generation), to_json_text(genes))

    def append_row(self, row: Row) -> None:
        """One row at the end of generations.csv (in place, never through a symlink planted at its name)."""
        fd = os.open(self.csv_path, os.O_WRONLY | os.O_APPEND | os.O_NOFOLLOW | os.O_CLOEXEC)
        with open(fd, "a", newline="") as fh:
            csv.writer(fh, lineterminator="\n").writerow(format_row(row))

    def write_rows(self, rows: list[Row]) -> None:
        atomic_write_text(self.csv_path, rows_to_csv(rows))

    def read_rows(self) -> list[Row]:
        """generations.csv as dicts of floats (generation as int)."""
        if not self.csv_path.is_file():
            raise RunDirError(f"{self.path} has no generations.csv")
        with open(self.csv_path, newline="") as fh:
            reader = csv.DictReader(fh)
            if tuple(reader.fieldnames or ()) != CSV_COLUMNS:
                raise RunDirError(f"{self.csv_path}: unexpected columns {reader.fieldnames}")
            return [{k: (int(v) if k == "generation" else float(v)) for k, v in r.items()} for r in reader]

    def write_last_population(
        self, population: npt.NDArray[np.float64], fitness: npt.NDArray[np.float64], order: npt.NDArray[np.intp]
    ) -> None:
        d = self.last_population_dir
        d.mkdir(parents=True, exist_ok=True)
        for i, g in enumerate(population):
            atomic_write_text(d / f"ind_{i:03d}.json", to_json_text(g))
        ranks = np.empty(len(order), dtype=int)
        ranks[order] = np.arange(len(order))
        lines = ["index,fitness,rank"] + [
            f"{i},{float(f)!r},{int(r)}" for i, (f, r) in enumerate(zip(fitness, ranks, strict=True))
        ]
        atomic_write_text(d / "fitness.csv", "\n".join(lines) + "\n")

    def load_best_genome(self, generation: int) -> npt.NDArray[np.float64]:
        p = self.best_genome_path(generation)
        if not p.is_file():
            raise RunDirError(f"{self.path} has no best genome for generation {generation}")
        return load_file(p)

    def last_generation(self) -> int:
        """The highest generation with a best genome on disk."""
        files = sorted(self.genomes_dir.glob("best_gen_*.json"))
        if not files:
            raise RunDirError(f"{self.path} has no best genomes yet")
        return int(files[-1].stem.rsplit("_", 1)[1])

    # --- checkpoint ------------------------------------------------------------
    def write_checkpoint(self, cp: Checkpoint) -> None:
        obj = {
            "format": CHECKPOINT_FORMAT,
            "version": CHECKPOINT_VERSION,
            "params": cp.params,
            "next_generation": cp.next_generation,
            "population_q14": np.asarray(cp.population_q14, dtype=np.int16).tolist(),
            "rng_ga": cp.rng_ga_state,
            "rng_trials": cp.rng_trials_state,
            "rows": cp.rows,
        }
        atomic_write_text(self.checkpoint_path, json.dumps(obj) + "\n")

    def read_checkpoint(self) -> Checkpoint | None:
        """The checkpoint (validated in full: :func:`parse_checkpoint`), or None if the run has not finished
        a generation yet."""
        p = self.checkpoint_path
        if not p.exists() and not p.is_symlink():
            return None
        return parse_checkpoint(read_json_file(p, MAX_CHECKPOINT_BYTES, "a checkpoint"), str(p))


def read_json_file(p: Path, max_bytes: int, what: str) -> object:
    """The JSON value in run-directory file ``p`` (a regular file of at most ``max_bytes``), or RunDirError
    (one line naming the file) when it cannot be read or is not JSON; the caller validates the value."""
    try:
        if not p.is_file():
            raise RunDirError(f"{p} is not a regular file")
        if p.stat().st_size > max_bytes:
            raise RunDirError(f"{p} is over {max_bytes} bytes: not {what}")
        return json.loads(p.read_bytes().decode("utf-8"))
    except RunDirError:
        raise
    except OSError as exc:
        raise RunDirError(f"{p}: cannot read: {exc.strerror or exc}") from exc
    except (ValueError, RecursionError) as exc:  # JSON, UTF-8, integer digits, nesting
        raise RunDirError(f"{p} is corrupt: {' '.join(str(exc).split())[:160]}") from exc


def is_int(v: object) -> bool:
    """An int that is not a bool (JSON integers)."""
    return isinstance(v, int) and not isinstance(v, bool)


def is_finite_number(v: object) -> bool:
    """A finite int or float that is not a bool (JSON numbers)."""
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def _check_rng_state(state: object, what: str) -> None:
    if not isinstance(state, dict) or state.get("bit_generator") != "PCG64":
        raise RunDirError(f"{what}: not a PCG64 generator state")
    try:
        np.random.PCG64().state = state  # type: ignore[assignment]
    except (TypeError, ValueError, KeyError, OverflowError) as exc:
        raise RunDirError(f"{what}: bad generator state ({exc})") from exc


def _check_rows(rows: object, next_generation: int, where: str) -> list[Row]:
    if not isinstance(rows, list) or len(rows) != next_generation:
        n = len(rows) if isinstance(rows, list) else type(rows).__name__
        raise RunDirError(f"{where}: {n} rows for next_generation {next_generation} (one per generation)")
    for i, row in enumerate(rows):
        if not isinstance(row, dict):
            raise RunDirError(f"{where}: row {i} is not an object")
        if row.get("generation") != i or not is_int(row.get("generation")):
            raise RunDirError(f"{where}: row {i} has generation {row.get('generation')!r}, expected {i}")
        for k in CSV_COLUMNS[1:]:
            v = row.get(k)
            if not is_finite_number(v):
                raise RunDirError(f"{where}: row {i}: {k} = {v!r} is not a finite number")
        for k in ROW_INT_FIELDS:
            if k in row and (not is_int(row[k]) or row[k] < 0):
                raise RunDirError(f"{where}: row {i}: {k} = {row[k]!r} is not an integer >= 0")
    return rows


def parse_checkpoint(obj: object, where: str) -> Checkpoint:
    """A checkpoint's JSON object -> :class:`Checkpoint`, every field checked; RunDirError (one line) for the
    first bad one."""
    if not isinstance(obj, dict):
        raise RunDirError(f"{where}: a checkpoint is a JSON object, got {type(obj).__name__}")
    if obj.get("format") != CHECKPOINT_FORMAT or obj.get("version") != CHECKPOINT_VERSION:
        raise RunDirError(f"{where}: not a {CHECKPOINT_FORMAT} v{CHECKPOINT_VERSION} file")
    missing = [
        k for k in ("params", "next_generation", "population_q14", "rng_ga", "rng_trials", "rows") if k not in obj
    ]
    if missing:
        raise RunDirError(f"{where} is corrupt: missing {', '.join(missing)}")
    params = obj["params"]
    try:
        if not isinstance(params, dict):
            raise TypeError("not an object")
        ga = GAParams(**params)
        ga.validate()
    except (TypeError, ValueError) as exc:
        raise RunDirError(f"{where}: bad params ({exc})") from exc
    nxt = obj["next_generation"]
    if not is_int(nxt) or not 1 <= nxt <= ga.generations:
        raise RunDirError(f"{where}: next_generation {nxt!r} outside 1..{ga.generations}")
    pop = obj["population_q14"]
    if (
        not isinstance(pop, list)
        or len(pop) != ga.population
        or not all(isinstance(r, list) and len(r) == N_GENES and all(is_int(x) for x in r) for r in pop)
    ):
        raise RunDirError(f"{where}: population_q14 is not {ga.population} rows of {N_GENES} integer genes")
    arr = np.array(pop, dtype=object).astype(np.int64) if pop else np.zeros((0, N_GENES), np.int64)
    bad = np.argwhere((arr < GENE_MIN_Q14) | (arr > GENE_MAX_Q14))
    if bad.size:
        r, c = bad[0]
        raise RunDirError(
            f"{where}: individual {r} gene {c} = {arr[r, c]} outside [{GENE_MIN_Q14[c]}, {GENE_MAX_Q14[c]}]"
        )
    _check_rng_state(obj["rng_ga"], f"{where}: rng_ga")
    _check_rng_state(obj["rng_trials"], f"{where}: rng_trials")
    return Checkpoint(
        params=params,
        next_generation=nxt,
        population_q14=arr.astype(np.int16),
        rng_ga_state=obj["rng_ga"],
        rng_trials_state=obj["rng_trials"],
        rows=_check_rows(obj["rows"], nxt, where),
    )


def check_same_run(stored: GAParams, asked: dict[str, object], what: str) -> None:
    """Raise RunDirError when an explicitly asked parameter differs from the stored run's (except resumables)."""
    s = stored.to_dict()
    for k, v in asked.items():
        if v is None or k in RESUMABLE_CHANGES:
            continue
        if s.get(k) != v:
            raise RunDirError(f"{what} was run with {k}={s.get(k)!r}; --resume cannot change it to {v!r}")


def population_from_q14(population_q14: npt.NDArray[np.int16]) -> npt.NDArray[np.float64]:
    """Checkpointed Q14 population -> the float population (exact: it lives on the Q14 grid)."""
    return dequantize(np.asarray(population_q14, dtype=np.int16))
