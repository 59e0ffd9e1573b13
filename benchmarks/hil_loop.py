"""Benchmark of the closed HIL loop: sensory-motor cycles/s and per-cycle latency, over ``virtual`` and the broker.

Each run is one trial of ``--cycles`` (default 10,000) lock-step cycles of a random genome
that survives them (genome seed 0, terrain ``original``, trial seed 1), through the real
bench (``hil.bench.run_bench``):

* ``virtual``: ECU node in threads, plant in the main thread, one process;
* ``broker``: ``rover bus serve``, ``rover firmware run`` and ``rover plant run`` as three
  processes on a socketcand broker (TCP loopback).

Reported per path (median over ``--repeat`` runs): cycles/s as the plant measures it,
latency p50/p99 (sensor set ready -> motor command received), where the loop's time goes
(``plant_s``: sense + step of the N = 1 plant; ``bus_s``: encode + send + wait for the
command), and frames lost (must be 0: missed commands, ECU-side missed cycles and E2E
errors, stale or refused commands). Baselines: the same loop with a zero-cost plant (fixed
sensor words: what bus + ECU allow), the N = 1 plant alone (sense + step) and the ECU's
per-cycle work on the same frames without a bus. ``--profile`` adds a cProfile of a
virtual run (top functions by own time) on stderr.

    .venv/bin/python benchmarks/hil_loop.py [--cycles 10000] [--repeat 3] [--profile] [--json]
"""

from __future__ import annotations

import argparse
import cProfile
import io
import json
import pstats
import socket
import statistics
import sys
import time

import numpy as np

from bus.trace_stats import percentile
from firmware_model import genome
from plant.evaluate import TrialSpec

GENOME_SEED, TERRAIN, TRIAL_SEED = 0, "original", 1


def _genes() -> np.ndarray:
    return genome.quantize(genome.random_genes(np.random.default_rng(GENOME_SEED)))


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def frames_lost(run) -> int:
    """Every frame or cycle the loop lost, as the plant and the ECU count them."""
    pf, ef = run.loop["faults"], run.ecu["faults"]
    return (
        pf["missed_commands"]
        + pf["stale_commands"]
        + pf["command_e2e_errors"]
        + ef["missed_cycles"]
        + ef["e2e_crc"]
        + ef["e2e_sequence"]
        + ef["stale_cycles"]
    )


def one_run(spec: str, cycles: int) -> dict:
    from hil.bench import run_bench

    run = run_bench(_genes(), spec, TrialSpec(TERRAIN, 1, cycles, TRIAL_SEED))
    loop = run.loop
    return {
        "cycles": loop["cycles"],
        "cycles_per_s": loop["cycles_per_s"],
        "p50_ms": 1e3 * loop["latency_s"]["p50"],
        "p99_ms": 1e3 * loop["latency_s"]["p99"],
        "plant_ms_per_cycle": 1e3 * loop["time_split_s"]["plant_s"] / loop["cycles"],
        "bus_ms_per_cycle": 1e3 * loop["time_split_s"]["bus_s"] / loop["cycles"],
        "frames_sent": loop["faults"]["frames_sent"],
        "frames_lost": frames_lost(run),
    }


def bus_and_ecu_only(spec: str, cycles: int) -> dict:
    """The same loop with a zero-cost plant (fixed sensor words): the ceiling the bus + ECU allow."""
    from bus.e2e import E2ESender
    from bus.messages import MotorCommandReceiver, encode_sensor_frames
    from bus.socketcand_client import frame_sender
    from firmware_model.perceptron import SensorWords
    from hil.bench import HilBench

    words = SensorWords((1500,) * 12, (0, 1, 0, 0, 1, 0), 3000, 2048)
    with HilBench(spec) as bench:
        bench.upload(genome.pack(_genes()))
        bus = bench.open_bus()
        send, tx, rx, lat = frame_sender(bus), E2ESender(), MotorCommandReceiver(), []
        t0 = time.perf_counter()
        for k in range(cycles):
            t = time.perf_counter()
            send(encode_sensor_frames(k, words, tx))
            while True:
                msg = bus.recv(1.0)
                if msg is None:
                    raise RuntimeError(f"no MOTOR_CMD for cycle {k}")
                cmd = rx.feed(msg)
                if cmd is not None and cmd.cycle == k:
                    break
            lat.append(time.perf_counter() - t)
        elapsed = time.perf_counter() - t0
    lat.sort()
    p50, p99 = percentile(lat, 0.50), percentile(lat, 0.99)
    assert p50 is not None and p99 is not None
    return {
        "cycles_per_s": cycles / elapsed,
        "p50_ms": 1e3 * p50,
        "p99_ms": 1e3 * p99,
    }


def plant_alone(cycles: int) -> float:
    """cycles/s of the N = 1 plant without a controller (neutral-ish constant motor words)."""
    from plant.arena import load_terrain
    from plant.world import BatchPlant

    plant = BatchPlant(load_terrain(TERRAIN), TRIAL_SEED, np.array([0]), cycles)
    motor = np.array([[20000, 16384]])
    t = time.perf_counter()
    n = 0
    while n < cycles and not plant.done[0]:
        plant.sense()
        plant.step(motor)
        n += 1
    return n / (time.perf_counter() - t)


def ecu_work_us(cycles: int = 5000) -> dict:
    """Per-cycle cost of the frames and the ECU without a bus: encode 4 frames; assemble + step + encode the command."""
    from bus.e2e import E2ESender
    from bus.messages import encode_sensor_frames
    from firmware_model.ecu import Ecu
    from firmware_model.perceptron import SensorWords
    from hil.ecu_node import EcuNode

    class _NullBus:
        def send(self, msg: object) -> None:
            pass

    ecu = Ecu()
    ecu.stage(genome.pack(_genes()))
    ecu.activate_staged()
    node = EcuNode(_NullBus(), ecu, uds=False)  # type: ignore[arg-type]
    tx, words = E2ESender(), SensorWords((1500,) * 12, (0, 1, 0, 0, 1, 0), 3000, 2048)
    t0 = time.perf_counter()
    frames = [encode_sensor_frames(k, words, tx) for k in range(cycles)]
    t1 = time.perf_counter()
    for fs in frames:
        for f in fs:
            node.on_frame(f)
    t2 = time.perf_counter()
    return {"encode_sensor_frames_us": 1e6 * (t1 - t0) / cycles, "ecu_receive_step_reply_us": 1e6 * (t2 - t1) / cycles}


def profile_virtual(cycles: int, top: int = 18) -> str:
    from hil.bench import run_bench

    pr = cProfile.Profile()
    pr.enable()
    run_bench(_genes(), "virtual:bench-profile", TrialSpec(TERRAIN, 1, cycles, TRIAL_SEED))
    pr.disable()
    buf = io.StringIO()
    pstats.Stats(pr, stream=buf).sort_stats("tottime").print_stats(top)
    return buf.getvalue()


def _median(runs: list[dict]) -> dict:
    return {k: statistics.median(r[k] for r in runs) for k in runs[0]} | {"runs": len(runs)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0], allow_abbrev=False)
    ap.add_argument("--cycles", type=int, default=10_000)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--profile", action="store_true", help="cProfile a virtual run (stderr)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    for name in ("UdsClient", "isotp", "Connection[rover-tester]", "bus.broker"):
        import logging

        logging.getLogger(name).setLevel(logging.CRITICAL)
    out: dict = {"cycles": args.cycles, "repeat": args.repeat}
    paths = {
        "virtual": lambda i: f"virtual:bench{i}",
        "broker": lambda i: f"socketcand://127.0.0.1:{_free_port()}/bench",
    }
    for name, spec in paths.items():
        runs = []
        for i in range(args.repeat):
            r = one_run(spec(i), args.cycles)
            runs.append(r)
            print(
                f"{name:8s} run {i}: {r['cycles_per_s']:7.0f} cycles/s  p50 {r['p50_ms']:.3f} ms  "
                f"p99 {r['p99_ms']:.3f} ms  lost {r['frames_lost']}",
                file=sys.stderr,
            )
        out[name] = _median(runs)
        out[name]["frames_lost_max"] = max(r["frames_lost"] for r in runs)
    for name, spec in paths.items():
        out[f"{name}_bus_and_ecu_only"] = _median(
            [bus_and_ecu_only(spec(100 + i), args.cycles) for i in range(args.repeat)]
        )
    out["plant_alone_cycles_per_s"] = statistics.median(plant_alone(args.cycles) for _ in range(args.repeat))
    out["ecu_work"] = ecu_work_us()
    if args.profile:
        print(profile_virtual(min(args.cycles, 3000)), file=sys.stderr)
    if args.json:
        json.dump(out, sys.stdout, indent=2)
        print()
        return 0
    print(f"HIL loop, {args.cycles} lock-step cycles, median of {args.repeat} runs")
    print(f"{'path':8s} {'cycles/s':>9s} {'p50 ms':>8s} {'p99 ms':>8s} {'plant ms':>9s} {'bus ms':>8s} {'lost':>5s}")
    for name in paths:
        r = out[name]
        print(
            f"{name:8s} {r['cycles_per_s']:9.0f} {r['p50_ms']:8.3f} {r['p99_ms']:8.3f} "
            f"{r['plant_ms_per_cycle']:9.3f} {r['bus_ms_per_cycle']:8.3f} {r['frames_lost_max']:5d}"
        )
    for name in paths:
        r = out[f"{name}_bus_and_ecu_only"]
        print(
            f"{name:8s} bus + ECU only (zero-cost plant): {r['cycles_per_s']:.0f} cycles/s, "
            f"p50 {r['p50_ms']:.3f} ms, p99 {r['p99_ms']:.3f} ms"
        )
    print(f"N = 1 plant alone (sense + step): {out['plant_alone_cycles_per_s']:.0f} cycles/s")
    print("per-cycle frame/ECU work without a bus: " + ", ".join(f"{k} {v:.1f}" for k, v in out["ecu_work"].items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
