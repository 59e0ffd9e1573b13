"""Bus speed: frame codec cost, frames/s one way and ping-pong round trip, on ``virtual`` and through the broker.

    .venv/bin/python benchmarks/bus_throughput.py [--runs 5] [--frames 50000] [--pings 5000] [--cycles 5000] [--json]

Figures (medians over ``--runs``):

* ``codec_us_per_cycle``: one cycle's 4 sensor frames + 1 command encoded, E2E-protected,
  checked, assembled and decoded (``cycle_with_e2e_us``); and the bare pack+unpack of the same
  five frames, generated codecs vs. cantools ``encode``/``decode``.
* ``virtual``: python-can ``virtual`` bus, sender and echo responder as two threads.
* ``broker``: ``rover bus serve`` as its own process, this process and one child process as
  python-can socketcand clients (``tcp_tune=True``): frames/s one way (first to last frame seen
  by the receiver), ping-pong round trip p50/p99, and a closed HIL-like loop (4 sensor frames
  out, the child assembles the set and answers with MOTOR_CMD) in cycles/s.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import statistics
import subprocess
import sys
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

STOP_ID = 0x7FF

CHILD = r"""
import sys, time, can
from bus.spec import open_bus
from bus.e2e import E2ESender
from bus.messages import SensorAssembler, encode_motor_command
mode, url = sys.argv[1], sys.argv[2]
bus = open_bus(url)
print("ready", flush=True)
if mode == "sink":
    n = int(sys.argv[3]); first = None
    for i in range(n):
        m = bus.recv(30)
        if m is None:
            print("timeout", i, flush=True); sys.exit(1)
        if first is None:
            first = time.perf_counter()
    print(f"elapsed {time.perf_counter() - first:.6f} {n - 1}", flush=True)
elif mode == "echo":
    while True:
        m = bus.recv(30)
        if m is None or m.arbitration_id == 0x7FF:
            break
        bus.send(m)
elif mode == "ecu":
    asm, tx = SensorAssembler(), E2ESender()
    while True:
        m = bus.recv(30)
        if m is None or m.arbitration_id == 0x7FF:
            break
        done = asm.feed(m)
        if done is not None:
            cycle, words = done
            bus.send(encode_motor_command(cycle, words.speed, words.wheel, tx))
bus.shutdown()
"""


def percentile(values: list[float], q: float) -> float:
    """:func:`bus.trace_stats.percentile` (the project's one, nearest rank) of unsorted, non-empty ``values``."""
    from bus.trace_stats import percentile as nearest_rank

    value = nearest_rank(sorted(values), q)
    assert value is not None
    return value


# --- codec ---------------------------------------------------------------------------
def bench_codec(cycles: int) -> dict[str, float]:
    from bus.dbc import MOTOR_FRAME, SENSOR_FRAMES, codec, message
    from bus.e2e import E2ESender
    from bus.messages import MotorCommandReceiver, SensorAssembler, encode_motor_command, encode_sensor_frames
    from firmware_model.perceptron import SensorWords

    words = SensorWords(tuple(range(0, 4095, 342)), (1, 0, 1, 0, 1, 1), 2047, 17)
    plant, ecu, asm, cmd_rx = E2ESender(), E2ESender(), SensorAssembler(), MotorCommandReceiver()
    t = time.perf_counter()
    for c in range(cycles):
        for f in encode_sensor_frames(c, words, plant):
            asm.feed(f)
        cmd_rx.feed(encode_motor_command(c, 100, 200, ecu))
    full = (time.perf_counter() - t) / cycles * 1e6
    # the bare codecs on the same five frames: generated pack+unpack vs cantools encode+decode
    frames = [*encode_sensor_frames(0, words, E2ESender()), encode_motor_command(0, 100, 200, E2ESender())]
    names = (*SENSOR_FRAMES, MOTOR_FRAME)
    msgs = [message(n) for n in names]
    codecs = [codec(n) for n in names]
    decoded = [m.decode(bytes(f.data), decode_choices=False) for m, f in zip(msgs, frames, strict=True)]
    values = [c.unpack(bytes(f.data)) for c, f in zip(codecs, frames, strict=True)]
    t = time.perf_counter()
    for _ in range(cycles):
        for c, v in zip(codecs, values, strict=True):
            c.unpack(c.pack(*v))
    fast = (time.perf_counter() - t) / cycles * 1e6
    t = time.perf_counter()
    for _ in range(cycles):
        for m, d in zip(msgs, decoded, strict=True):
            m.decode(m.encode(d, strict=True), decode_choices=False)
    slow = (time.perf_counter() - t) / cycles * 1e6
    return {"cycle_with_e2e_us": full, "generated_codec_us": fast, "cantools_codec_us": slow}


# --- virtual -------------------------------------------------------------------------
def bench_virtual(frames: int, pings: int) -> dict[str, float]:
    import can

    from bus.spec import open_bus

    chan = f"bench{os.getpid()}"
    a, b = open_bus(f"virtual:{chan}"), open_bus(f"virtual:{chan}")
    out: dict[str, float] = {}
    try:
        msg = can.Message(arbitration_id=0x100, data=bytes(8), is_extended_id=False)
        got = [0.0, 0.0]

        def sink() -> None:
            for i in range(frames):
                if b.recv(10) is None:
                    return
                if i == 0:
                    got[0] = time.perf_counter()
            got[1] = time.perf_counter()

        th = threading.Thread(target=sink)
        th.start()
        for _ in range(frames):
            a.send(msg)
        th.join()
        out["frames_per_s"] = (frames - 1) / (got[1] - got[0])

        def echo() -> None:
            while True:
                m = b.recv(10)
                if m is None or m.arbitration_id == STOP_ID:
                    return
                b.send(m)

        th = threading.Thread(target=echo)
        th.start()
        rtt = []
        for _ in range(pings):
            t = time.perf_counter()
            a.send(msg)
            a.recv(10)
            rtt.append(time.perf_counter() - t)
        a.send(can.Message(arbitration_id=STOP_ID, is_extended_id=False))
        th.join()
        out["rtt_p50_us"] = percentile(rtt, 0.5) * 1e6
        out["rtt_p99_us"] = percentile(rtt, 0.99) * 1e6
    finally:
        a.shutdown()
        b.shutdown()
    return out


# --- broker --------------------------------------------------------------------------
def start_broker() -> tuple[subprocess.Popen, int]:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.Popen(
        [sys.executable, "-m", "ga_host.cli.main", "bus", "serve", "--port", "0"],
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        cwd=ROOT,
    )
    line = ""
    while "serving" not in line:
        line = proc.stderr.readline()
        if not line:
            raise RuntimeError("broker did not start")
    return proc, int(re.search(r":(\d+)/", line).group(1))


def child(mode: str, url: str, *args: str) -> subprocess.Popen:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    p = subprocess.Popen(
        [sys.executable, "-c", CHILD, mode, url, *args], stdout=subprocess.PIPE, text=True, env=env, cwd=ROOT
    )
    if p.stdout.readline().strip() != "ready":
        raise RuntimeError(f"{mode} child failed")
    time.sleep(0.05)  # past the broker's rawmode grace
    return p


def bench_broker(url: str, frames: int, pings: int, cycles: int) -> dict[str, float]:
    import can

    from bus.e2e import E2ESender
    from bus.messages import MotorCommandReceiver, encode_sensor_frames
    from bus.spec import open_bus
    from firmware_model.perceptron import SensorWords

    out: dict[str, float] = {}
    bus = open_bus(url)
    try:
        stop = can.Message(arbitration_id=STOP_ID, is_extended_id=False)
        sink = child("sink", url, str(frames))
        msg = can.Message(arbitration_id=0x100, data=bytes(8), is_extended_id=False)
        for _ in range(frames):
            bus.send(msg)
        line = sink.stdout.readline().split()
        sink.wait(30)
        out["frames_per_s"] = int(line[2]) / float(line[1])

        echo = child("echo", url)
        rtt = []
        for _ in range(pings):
            t = time.perf_counter()
            bus.send(msg)
            bus.recv(10)
            rtt.append(time.perf_counter() - t)
        bus.send(stop)
        echo.wait(30)
        out["rtt_p50_us"] = percentile(rtt, 0.5) * 1e6
        out["rtt_p99_us"] = percentile(rtt, 0.99) * 1e6

        ecu = child("ecu", url)
        words = SensorWords(tuple(range(0, 4095, 342)), (1, 0, 1, 0, 1, 1), 2047, 17)
        tx, rx = E2ESender(), MotorCommandReceiver()
        t = time.perf_counter()
        for c in range(cycles):
            for f in encode_sensor_frames(c, words, tx):
                bus.send(f)
            while True:
                m = bus.recv(10)
                if m is None:
                    raise RuntimeError(f"no answer to cycle {c}")
                cmd = rx.feed(m)
                if cmd is not None and cmd.cycle == c:
                    break
        out["closed_loop_cycles_per_s"] = cycles / (time.perf_counter() - t)
        bus.send(stop)
        ecu.wait(30)
    finally:
        bus.shutdown()
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0], allow_abbrev=False)
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--frames", type=int, default=50000)
    ap.add_argument("--pings", type=int, default=5000)
    ap.add_argument("--cycles", type=int, default=5000)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()

    runs: dict[str, list[dict[str, float]]] = {"codec_us_per_cycle": [], "virtual": [], "broker": []}
    broker, port = start_broker()
    url = f"socketcand://127.0.0.1:{port}/bench"
    try:
        for r in range(args.runs):
            runs["codec_us_per_cycle"].append(bench_codec(args.cycles))
            runs["virtual"].append(bench_virtual(args.frames, args.pings))
            runs["broker"].append(bench_broker(url, args.frames, args.pings, args.cycles))
            print(f"run {r + 1}/{args.runs}: " + json.dumps({k: v[-1] for k, v in runs.items()}), file=sys.stderr)
    finally:
        broker.terminate()
        broker.wait(10)
    med = {k: {f: statistics.median(run[f] for run in v) for f in v[0]} for k, v in runs.items()}
    result = {
        "medians": med,
        "runs": args.runs,
        "frames": args.frames,
        "pings": args.pings,
        "cycles": args.cycles,
        "cpus": os.cpu_count(),
    }
    if args.json:
        print(json.dumps(result, indent=2, sort_keys=True))
        return 0
    print(f"medians of {args.runs} runs ({os.cpu_count()} CPUs)")
    c = med["codec_us_per_cycle"]
    print(
        f"one cycle (4 sensor frames + 1 command) encoded, E2E-protected, checked, decoded: "
        f"{c['cycle_with_e2e_us']:.1f} us"
    )
    print(
        f"bare codecs, same 5 frames, pack+unpack: generated {c['generated_codec_us']:.1f} us   "
        f"cantools {c['cantools_codec_us']:.1f} us"
    )
    for k in ("virtual", "broker"):
        m = med[k]
        print(
            f"{k:<8} one way {m['frames_per_s']:>9.0f} frames/s   round trip p50 {m['rtt_p50_us']:.0f} us  "
            f"p99 {m['rtt_p99_us']:.0f} us"
        )
    print(f"broker closed loop (4 sensor frames + 1 command): {med['broker']['closed_loop_cycles_per_s']:.0f} cycles/s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
