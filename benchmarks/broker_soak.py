"""Broker soak: mixed hostile clients for minutes beside a `rover hil` run, which must stay bit-identical.

    .venv/bin/python benchmarks/broker_soak.py [--duration 600] [--sleepers 200] [--bitrate 500000] [--sample 30]

Starts ``rover bus serve`` (own process, ``--bitrate`` bus emulation unless 0) and, on one channel:

* ``--sleepers`` raw-mode clients that never read (small receive buffers);
* a flooder sending 0x7FF frames as fast as TCP takes it (the bus emulation lets it have what the bus
  leaves: the lowest priority), and TesterPresent (0x7DF) at 1,000 frames/s, both never reading (a flood
  of ids below the HIL's UDS response 0x7E8 at full bus load starves it, on a real bus too);
* a reply flooder sending ``<><><>...`` and never reading;
* a junk client: malformed, CAN FD and remote-frame sends and frames on an unused id at full rate
  (it reads and discards);
* handshake stallers (connect, never ``open``; reconnect when closed) and a connection churner;
* a healthy pair: one raw client sends a numbered 0x180 frame every 10 ms, the other receives every
  one (gaps are counted) and measures its latency (send to receive, same clock);
* the roles of ``benchmarks/soak_roles.py`` (issue 23): RST churn through every mode, BCM floods (distinct ids
  beyond the per-client cap, one id re-added, 1 us cyclic jobs under ``--bitrate``), ISO-TP floods of 4 KiB
  PDUs, malformed commands in every mode;
* ``rover hil`` over the same channel in a loop, each result checked equal to ``rover eval``'s.

Every ``--sample`` seconds one line: broker RSS (VmRSS), the healthy client's latency (p50 / p99 / max
over the window) and frames lost, hil runs ok / flagged / differing / failed. At the end: RSS after every
hostile client left, lines dropped per client role (from the broker's disconnect log), the refusals and
events per new role, the broker's final stats, and the verdicts (exit 1 if one fails): the broker alive
(running, and a fresh client answered), its peak RSS (VmHWM) within the stated bound
(``bus.broker_limits.rss_bound_bytes``: the idle broker's RSS at start as the baseline, the default memory
budget and max connections), every HIL run equal to ``rover eval`` or flagged (``rover hil`` exit 1 on a
disturbed run; exit 0 and different is a failure), no healthy frame lost.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import select
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from collections import defaultdict
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks.soak_roles import (  # noqa: E402
    Roles,
    cpu_s,
    fresh_client_answers,
    hil_once,
    judge,
    print_roles,
    serve_flags,
    vm_mib,
)
from bus.trace_stats import percentile  # noqa: E402
from firmware_model import genome  # noqa: E402

ROVER = [sys.executable, "-m", "ga_host.cli.main"]
CHANNEL = "soak"
HEALTHY_ID = 0x180
#: malformed, CAN FD and remote-frame sends, and valid frames on an id nobody uses (traffic on the HIL's own ids,
#: e.g. First Frames to DIAG_REQ or fake sensor frames, corrupts a run on a real bus as well: not part of the soak)
JUNK = b"< send 1 9 >< send 125 C 1 2 >< send 2 4  >< send 12g 1 0 >< send 7F0 8 10 20 36 1 2 3 4 5 >"
HIL_ARGS = ["--terrain", "rough", "--trials", "2", "--cycles", "300", "--seed", "5", "--json"]


class Soak:
    def __init__(self, args: argparse.Namespace) -> None:
        self.args = args
        self.stop = threading.Event()
        self.roles: dict[int, str] = {}  # local port -> role
        self.lock = threading.Lock()
        self.latencies: list[float] = []
        self.sent_at: dict[int, float] = {}
        self.healthy_rx = 0
        self.healthy_lost = 0
        self.hil = {"ok": 0, "flagged": 0, "lost": 0, "differ": 0, "failed": 0}
        self.hil_errors: list[str] = []
        self.broker_log: list[str] = []
        self.hostile: list[socket.socket] = []
        self.new_roles = Roles(self, args.bitrate)

    # --- broker ----------------------------------------------------------------------
    def start_broker(self) -> None:
        cmd = [*ROVER, "bus", "serve", "--port", "0", *serve_flags()]
        if self.args.bitrate:
            cmd += ["--bitrate", str(self.args.bitrate)]
        self.broker = subprocess.Popen(cmd, stderr=subprocess.PIPE, text=True, cwd=ROOT)
        assert self.broker.stderr is not None
        line = ""
        while "serving" not in line:
            line = self.broker.stderr.readline()
            if not line:
                raise SystemExit("broker did not start")
        m = re.search(r"127\.0\.0\.1:(\d+)/", line)
        assert m is not None
        self.addr = ("127.0.0.1", int(m.group(1)))
        threading.Thread(target=self._drain_log, daemon=True).start()

    def _drain_log(self) -> None:
        assert self.broker.stderr is not None
        for line in self.broker.stderr:
            self.broker_log.append(line.rstrip())

    def connect(self, role: str, mode: bytes | None = b"rawmode", rcvbuf: int | None = None) -> socket.socket:
        s = socket.socket()
        if rcvbuf:
            s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf)
        s.settimeout(10)
        s.connect(self.addr)
        with self.lock:
            self.roles[s.getsockname()[1]] = role
        s.recv(64)  # < hi >
        if mode is not None:
            s.sendall(f"< open {CHANNEL} >".encode())
            s.recv(64)
            s.sendall(b"< " + mode + b" >")
            s.recv(64)
        return s

    # --- hostile clients ---------------------------------------------------------------
    def _blast(self, role: str, payload: bytes, read: bool) -> None:
        s = self.connect(role)
        self.hostile.append(s)
        s.settimeout(0.5)
        while not self.stop.is_set():
            try:
                s.sendall(payload)
                if read:
                    while select.select([s], [], [], 0)[0] and s.recv(1 << 16):
                        pass
            except TimeoutError:
                continue
            except OSError:
                return

    def _paced(self, role: str, line: bytes, rate: float) -> None:
        """``rate`` frames/s of ``line`` (in 10 ms batches), never reading."""
        s = self.connect(role)
        self.hostile.append(s)
        n, nxt = max(1, round(rate / 100)), time.monotonic()
        while not self.stop.is_set():
            try:
                s.sendall(line * n)
            except OSError:
                return
            nxt += 0.01
            time.sleep(max(0.0, nxt - time.monotonic()))

    def _stallers(self, n: int = 10) -> None:
        socks: list[socket.socket] = []
        while not self.stop.is_set():
            while len(socks) < n:
                socks.append(self.connect("staller", mode=None))
            ready, _, _ = select.select(socks, [], [], 0.5)
            for s in ready:
                if not s.recv(4096):
                    s.close()
                    socks.remove(s)
        for s in socks:
            s.close()

    def _churn(self) -> None:
        while not self.stop.is_set():
            s = self.connect("churn")
            s.close()
            time.sleep(0.05)

    # --- healthy pair and the hil run ---------------------------------------------------
    def _healthy_tx(self) -> None:
        s = self.connect("healthy")
        threading.Thread(target=self._discard, args=(s,), daemon=True).start()
        i, period = 0, 0.01
        nxt = time.monotonic()
        while not self.stop.is_set():
            with self.lock:
                self.sent_at[i] = time.monotonic()
            s.sendall(f"< send {HEALTHY_ID:03X} 4 {' '.join(f'{b:x}' for b in i.to_bytes(4, 'big'))} >".encode())
            i += 1
            nxt += period
            time.sleep(max(0.0, nxt - time.monotonic()))
        s.close()

    def _discard(self, s: socket.socket) -> None:
        s.settimeout(0.5)
        while not self.stop.is_set():
            try:
                if not s.recv(1 << 16):
                    return
            except TimeoutError:
                continue
            except OSError:
                return

    def _healthy_rx(self) -> None:
        s = self.connect("healthy")
        s.settimeout(0.5)
        buf, expect = b"", 0
        pat = re.compile(rb"< frame %03X \d+\.\d+ ([0-9A-F]{8}) >" % HEALTHY_ID)
        while not self.stop.is_set():
            try:
                chunk = s.recv(1 << 16)
            except TimeoutError:
                continue
            if not chunk:
                return
            now = time.monotonic()
            buf += chunk
            end = buf.rfind(b">") + 1
            for m in pat.finditer(buf[:end]):
                k = int(m.group(1), 16)
                with self.lock:
                    t0 = self.sent_at.pop(k, None)
                    if t0 is not None:
                        self.latencies.append(now - t0)
                    self.healthy_lost += max(0, k - expect)
                    self.healthy_rx += 1
                expect = k + 1
            buf = buf[end:]
        s.close()

    def _hil_loop(self, gfile: str, expected: dict, warmup: float) -> None:
        self.stop.wait(warmup)
        url = f"socketcand://{self.addr[0]}:{self.addr[1]}/{CHANNEL}"
        while not self.stop.is_set():
            kind, note = hil_once([*ROVER, "hil", gfile, "--bus", url, *HIL_ARGS], ROOT, expected)
            self.hil[kind] += 1
            if note:
                self.hil_errors.append(note)

    # --- the run -------------------------------------------------------------------------
    def run(self) -> dict:
        a = self.args
        tmp = tempfile.mkdtemp(prefix="soak-")
        gfile = os.path.join(tmp, "g.json")
        genome.save_file(gfile, genome.random_genes(np.random.default_rng(15)))
        ev = subprocess.run([*ROVER, "eval", gfile, *HIL_ARGS], capture_output=True, text=True, cwd=ROOT, check=True)
        expected = json.loads(ev.stdout)
        self.start_broker()
        pid = self.broker.pid
        rss0 = vm_mib(pid)
        print(
            f"broker pid {pid} on {self.addr[0]}:{self.addr[1]}, bitrate {a.bitrate or 'none'}, "
            f"{a.sleepers} sleepers; RSS at start {rss0:.1f} MiB; load {os.getloadavg()}",
            flush=True,
        )
        sleepers = [self.connect("sleeper", rcvbuf=4096) for _ in range(a.sleepers)]
        threads = [
            threading.Thread(
                target=self._blast, args=("flooder", b"< send 7FF 8 ff ff ff ff ff ff ff ff >" * 200, False)
            ),
            threading.Thread(target=self._paced, args=("tester-flood", b"< send 7DF 8 2 3e 80 0 0 0 0 0 >", 1000)),
            threading.Thread(target=self._blast, args=("reply-flooder", b"<>" * 4096, False)),
            threading.Thread(target=self._blast, args=("junk", JUNK * 50, True)),
            threading.Thread(target=self._stallers),
            threading.Thread(target=self._churn),
            threading.Thread(target=self._healthy_tx),
            threading.Thread(target=self._healthy_rx),
            threading.Thread(target=self._hil_loop, args=(gfile, expected, a.warmup)),
            *self.new_roles.threads(),
        ]
        for t in threads:
            t.daemon = True
            t.start()
        samples = []
        t0 = t_prev = time.monotonic()
        cpu0 = cpu_s(pid)
        print(
            f"{'t_s':>6} {'rss_mib':>8} {'cpu_%':>6} {'lat_p50_ms':>10} {'lat_p99_ms':>10} {'lat_max_ms':>10} "
            f"{'healthy_rx':>10} {'lost':>5}  hil ok/flagged/lost/differ/failed",
            flush=True,
        )
        while (el := time.monotonic() - t0) < a.duration:
            time.sleep(min(a.sample, a.duration - el))
            with self.lock:
                lat, self.latencies = self.latencies, []
                rx, lost = self.healthy_rx, self.healthy_lost
            lat.sort()
            q = [1e3 * v if (v := percentile(lat, p)) is not None else float("nan") for p in (0.50, 0.99)]
            t_now, cpu1 = time.monotonic(), cpu_s(pid)
            cpu_pct, cpu0, t_prev = 100 * (cpu1 - cpu0) / (t_now - t_prev), cpu1, t_now
            row = {
                "t_s": round(t_now - t0, 1),
                "rss_mib": round(vm_mib(pid), 1),
                "cpu_pct": round(cpu_pct),
                "lat_p50_ms": round(float(q[0]), 2),
                "lat_p99_ms": round(float(q[1]), 2),
                "lat_max_ms": round(max(lat) * 1e3, 2) if lat else None,
                "healthy_rx": rx,
                "lost": lost,
                "hil": dict(self.hil),
            }
            samples.append(row)
            h = self.hil
            print(
                f"{row['t_s']:>6} {row['rss_mib']:>8} {row['cpu_pct']:>6} {row['lat_p50_ms']:>10} "
                f"{row['lat_p99_ms']:>10} "
                f"{row['lat_max_ms']!s:>10} {rx:>10} {lost:>5} {h['ok']:>5}/"
                + "/".join(str(h[k]) for k in list(h)[1:]),
                flush=True,
            )
        self.stop.set()
        for s in (*sleepers, *self.hostile):
            s.close()
        for t in threads:
            t.join(timeout=620)
        time.sleep(5)  # let the broker settle after every client left (a measurement pause, not a sync)
        rss_after, peak = vm_mib(pid), vm_mib(pid, "VmHWM")
        alive = self.broker.poll() is None and fresh_client_answers(self.addr, CHANNEL)
        self.broker.send_signal(signal.SIGTERM)
        self.broker.wait(20)
        time.sleep(0.5)
        return self.report(rss0, peak, rss_after, samples, alive)

    def report(self, rss0: float, peak: float, rss_after: float, samples: list[dict], alive: bool) -> dict:
        drops: dict[str, list[int]] = defaultdict(list)
        bad: dict[str, int] = defaultdict(int)
        pat = re.compile(r"client 127\.0\.0\.1:(\d+) dropped \(([^)]*)\); (\d+) lines dropped for it, (\d+) malformed")
        for line in self.broker_log:
            m = pat.search(line)
            if m:
                role = self.roles.get(int(m.group(1)), "other (hil)")
                drops[role].append(int(m.group(3)))
                bad[role] += int(m.group(4))
        final = next((ln for ln in reversed(self.broker_log) if "stopped;" in ln), "")
        per_role = {
            r: {
                "clients_logged": len(v),
                "lines_dropped_total": sum(v),
                "lines_dropped_max": max(v),
                "malformed_commands": bad[r],
            }
            for r, v in sorted(drops.items())
        }
        lat_all = [s["lat_p99_ms"] for s in samples]
        verdicts, bound = judge(alive, rss0, peak, self.hil, self.healthy_lost)
        out = {
            "rss_start_mib": rss0,
            "rss_peak_mib": peak,
            "rss_after_disconnect_mib": rss_after,
            "healthy_lost": self.healthy_lost,
            "healthy_rx": self.healthy_rx,
            "healthy_p99_ms_worst_window": max(lat_all) if lat_all else None,
            "healthy_p50_ms_median_window": statistics.median(s["lat_p50_ms"] for s in samples) if samples else None,
            "hil": self.hil,
            "hil_errors": self.hil_errors[:5],
            "per_role": per_role,
            "broker_final": final,
            "rss_bound_mib": bound,
            "refusals": {r: dict(c) for r, c in sorted(self.new_roles.counts.items())},
            "events": {r: dict(c) for r, c in sorted(self.new_roles.events.items())},
            "verdicts": verdicts,
        }
        print(f"RSS start {rss0:.1f} MiB, peak {peak:.1f} MiB, after all clients left {rss_after:.1f} MiB")
        print(
            f"healthy: {self.healthy_rx} frames received, {self.healthy_lost} lost; "
            f"p50 median of windows {out['healthy_p50_ms_median_window']} ms, worst window p99 "
            f"{out['healthy_p99_ms_worst_window']} ms"
        )
        print(f"rover hil: {self.hil} (each compared with rover eval) {sorted(set(self.hil_errors))[:3]}")
        print("lines dropped per client role (broker's disconnect log):")
        for r, d in per_role.items():
            print(
                f"  {r:<14} clients {d['clients_logged']:>5}  dropped total {d['lines_dropped_total']:>10}  "
                f"max/client {d['lines_dropped_max']:>9}  malformed {d['malformed_commands']:>9}"
            )
        print_roles(self.new_roles)
        print(final)
        print("\n".join(f"{'PASS' if ok else 'FAIL'}  {v}" for v, ok in verdicts.items()))
        return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0], allow_abbrev=False)
    ap.add_argument("--duration", type=float, default=600.0, help="seconds (default 600)")
    ap.add_argument("--sleepers", type=int, default=200, help="raw clients that never read (default 200)")
    ap.add_argument("--bitrate", type=int, default=500_000, help="broker bus emulation, 0 = none (default 500000)")
    ap.add_argument("--sample", type=float, default=30.0, help="seconds between sample lines (default 30)")
    ap.add_argument(
        "--warmup",
        type=float,
        default=15.0,
        help="seconds of hostile traffic before the first rover hil run: the broker's start-up transient, "
        "200 sleepers filling their kernel buffers and queues until shed (default 15)",
    )
    ap.add_argument("--json", metavar="FILE", help="also write the figures as JSON")
    a = ap.parse_args()
    if a.duration <= 0 or a.sample <= 0 or a.sleepers < 0:
        print("broker_soak: --duration and --sample must be > 0, --sleepers >= 0", file=sys.stderr)
        return 2
    out = Soak(a).run()
    if a.json:
        Path(a.json).write_text(json.dumps(out, indent=1))
    return 0 if all(out["verdicts"].values()) else 1


if __name__ == "__main__":
    sys.exit(main())
