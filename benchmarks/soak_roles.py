"""The broker soak's second set of hostile roles (issue 23), and its end checks; used by ``broker_soak.py``.

Each role is a thread on the soak's channel; every id it puts on the bus is above the HIL's (``bus/rover.dbc``:
0x100-0x201, 0x7DF, 0x7E0, 0x7E8), so under ``--bitrate`` it loses arbitration to every HIL frame:

* ``churn-rst`` (two threads): connect, open, switch modes (raw, BCM, ISO-TP, control), subscribe, add a job,
  configure ISO-TP and send a PDU, sometimes stop mid-command, then reset the connection (SO_LINGER 0: RST)
  while frames flow;
* ``bcm-distinct``: rounds of ``add`` of ``BCM_MAX_JOBS`` + 64 distinct extended ids (0x1FFC0000.., base id
  0x7FF; a 1000 s interval, so they never send), each round expecting exactly 64 ``too many bcm jobs``;
* ``bcm-readd``: one id (0x7F4) re-added with a huge interval, thousands of times a batch;
* ``bcm-cyclic`` (only under ``--bitrate``): 1 us jobs on 0x7F8-0x7FE, the connection renewed every 30 s;
* ``isotp-flood``: ISO-TP on 0x6F0/0x6F8 (no peer: only First Frames, one a second) sending 4 KiB PDUs as fast
  as the broker takes them (``isotp transmit queue full``), and ``isotp-pair``: a sender on 0x7F2 with a
  receiver on 0x7F3, so whole PDUs flow at full bus load (the receiver counts them);
* ``malformed``: one connection through raw, BCM, control and ISO-TP mode with malformed commands in each (bad
  hex, wrong arity, oversized tokens, out-of-range values, ``isotpconf`` with TX == RX) and, now and then, a
  command longer than the broker takes (it closes the connection: reconnect).

Every role counts the ``< error ... >`` replies it sees (``counts[role][reply]``).
"""

from __future__ import annotations

import json
import os
import random
import re
import selectors
import socket
import struct
import subprocess
import threading
import time
from collections import Counter, defaultdict
from pathlib import Path
from typing import Any

from bus.broker_core import DEFAULT_MAX_CONNECTIONS, DEFAULT_MEMORY_BUDGET_BYTES
from bus.broker_limits import BCM_MAX_JOBS, rss_bound_bytes
from bus.broker_protocol import ISOTP_MAX_PDU, MAX_COMMAND_BYTES

ERROR = re.compile(rb"< error ([^>]*?) ?>")
PDU_HEX = b"5A" * ISOTP_MAX_PDU
BEYOND_CAP = 64
MALFORMED = {
    b"rawmode": b"< send 12g 1 0 >< send 7F5 >< send 7F5 9 1 2 3 4 5 6 7 8 9 >< send 7F5 2 1 >< send 1FFFFFFFF 1 0 >"
    b"< send 7F5 1 100 >< send +7F5 1 0 >< send 0x7F5 1 0 >< send 7F5 1 " + b"0" * 200 + b" >< senderror x >",
    b"bcmmode": b"< add 0 0 7F5 >< add -1 0 7F5 1 00 >< add 0 99999999999999999999 7F5 1 00 >< add 0 1 7F5 3 00 >"
    b"< update 7F5 >< delete >< delete 7F5 7F6 >< subscribe 0 0 >< subscribe a b c >< filter 0 0 7F5 2 FF >"
    b"< unsubscribe zz >< muxfilter 0 0 7F5 1 FF >< add 0 0 " + b"F" * 300 + b" 1 00 >",
    b"controlmode": b"< statistics >< statistics abc >< statistics -5 >< statistics 1 2 >"
    b"< statistics 999999999999999999999999 >< send 7F5 1 00 >< frobnicate >",
    b"isotpmode": b"< sendpdu 00 >< isotpconf 6F1 6F1 0 0 0 >< isotpconf 6F1 >< isotpconf 6F1 1FFFFFF1 0 0 0 >"
    b"< isotpconf 6F1 6F9 FFFFFFFF 0 0 >< isotpconf 6F1 6F9 0 99 0 >< isotpconf zz 6F9 0 0 0 >"
    b"< isotpconf 6F1 6F9 0 0 0 >< sendpdu >< sendpdu Z >< sendpdu 123 >< sendpdu 00 11 >"
    b"< sendpdu " + b"00" * (ISOTP_MAX_PDU + 1) + b" >< sendpdu " + b"ZZ" * 100 + b" >",
}
ALWAYS = b"\xff\xfe junk outside < < > >< >< echo x >< open >< open a b >< rawmode x ><" + b"A" * 2000 + b">"


class Roles:
    """The new hostile roles of one soak (``soak``: its ``connect``, ``stop``, ``addr``)."""

    def __init__(self, soak: Any, bitrate: int) -> None:
        self.soak = soak
        self.bitrate = bitrate
        self.lock = threading.Lock()
        self.counts: dict[str, Counter[str]] = defaultdict(Counter)
        self.events: dict[str, Counter[str]] = defaultdict(Counter)  # connects, rounds, closes by the broker ...

    def threads(self) -> list[threading.Thread]:
        targets = [self._churn_rst, self._churn_rst, self._bcm_distinct, self._bcm_readd, self._malformed]
        targets += [self._isotp_flood, self._isotp_pair_rx, self._isotp_pair_tx]
        if self.bitrate:
            targets.append(self._bcm_cyclic)
        return [threading.Thread(target=self._guard, args=(t,), daemon=True) for t in targets]

    def _guard(self, target: Any) -> None:
        """Run a role; an OSError (the broker closed it, a timeout) reconnects after a pause."""
        while not self.soak.stop.is_set():
            try:
                target()
            except OSError as exc:
                self.note(target.__name__.strip("_").replace("_", "-"), f"reconnect ({type(exc).__name__})")
                self.soak.stop.wait(0.5)

    def note(self, role: str, event: str, n: int = 1) -> None:
        with self.lock:
            self.events[role][event] += n

    def open(self, role: str, mode: bytes | None) -> socket.socket:
        """A client on the soak's channel in ``mode`` (None: BCM, the mode after open)."""
        s = self.soak.connect(role, mode=mode)
        if mode is None:  # connect() without a mode does not open either
            s.sendall(b"< open soak >")
            if b"< ok >" not in s.recv(64):
                raise ConnectionResetError("open refused")
        self.note(role, "connects")
        return s

    def drive(self, s: socket.socket, role: str, payload: bytes, timeout_s: float = 60.0) -> bool:
        """Send ``payload`` and ``< echo >`` while reading everything, until the echo (or EOF or timeout)."""
        data, sent, tail = memoryview(payload + b"< echo >"), 0, b""
        sel = selectors.DefaultSelector()
        s.setblocking(False)
        sel.register(s, selectors.EVENT_READ | selectors.EVENT_WRITE)
        deadline = time.monotonic() + timeout_s
        try:
            while time.monotonic() < deadline and not self.soak.stop.is_set():
                for _, ev in sel.select(0.5):
                    if ev & selectors.EVENT_READ:
                        chunk = s.recv(1 << 16)
                        if not chunk:
                            self._count(role, tail)
                            self.note(role, "closed by the broker")
                            raise ConnectionResetError("closed by the broker")
                        buf = tail + chunk
                        end = buf.rfind(b">") + 1
                        self._count(role, buf[:end])
                        if b"< echo >" in buf[:end]:
                            return True
                        tail = buf[end:][-MAX_COMMAND_BYTES:]
                    if ev & selectors.EVENT_WRITE and sent < len(data):
                        try:
                            sent += s.send(data[sent : sent + (1 << 16)])
                        except BlockingIOError:
                            continue
                        if sent == len(data):
                            sel.modify(s, selectors.EVENT_READ)
            if not self.soak.stop.is_set():
                self.note(role, "no echo in time")
            return False
        finally:
            sel.close()
            s.setblocking(True)

    def _count(self, role: str, text: bytes) -> None:
        found = ERROR.findall(text)
        if found:
            with self.lock:
                self.counts[role].update(m.decode("ascii", "replace") for m in found)

    @staticmethod
    def reset(s: socket.socket) -> None:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
        s.close()

    # --- the roles ---------------------------------------------------------------------------
    def _churn_rst(self) -> None:
        rng = random.Random()
        steps = [
            b"< rawmode >< send 7F5 2 1 2 >",
            b"< subscribe 0 0 180 >< subscribe 0 0 100 >< add 0 10000 7F5 1 00 >< filter 0 0 7F6 1 FF >",
            b"< isotpmode >< isotpconf 7F6 7F7 0 0 0 >< sendpdu " + b"11" * 64 + b" >",
            b"< controlmode >< statistics 1 >",
            b"< bcmmode >< subscribe 0 0 110 >< add 0 1000 7F5 2 1 2 >",
            b"< rawmode >< send 7F5 8 1 2",  # reset mid-command
        ]
        while not self.soak.stop.is_set():
            s = self.soak.connect("churn-rst", mode=None)
            s.sendall(b"< open soak >")
            for step in rng.sample(steps, rng.randint(1, len(steps))):
                s.sendall(step)
                if rng.random() < 0.5:
                    time.sleep(rng.uniform(0, 0.02))  # frames flow meanwhile
            self.reset(s)
            self.note("churn-rst", "resets")
            time.sleep(rng.uniform(0.005, 0.03))

    def _bcm_distinct(self) -> None:
        while not self.soak.stop.is_set():
            s = self.open("bcm-distinct", None)
            before = self.counts["bcm-distinct"]["too many bcm jobs"]
            n = BCM_MAX_JOBS + BEYOND_CAP
            adds = b"".join(b"< add 1000 0 %08X 1 00 >" % (0x1FFC0000 + i) for i in range(n))
            if self.drive(s, "bcm-distinct", adds + b"< subscribe 0 0 7F5 >< update 1FFC0000 1 01 >"):
                got = self.counts["bcm-distinct"]["too many bcm jobs"] - before
                self.note("bcm-distinct", "rounds")
                if got != BEYOND_CAP + 1:
                    self.note("bcm-distinct", f"round with {got} refusals, not {BEYOND_CAP + 1}")
                self.drive(s, "bcm-distinct", b"".join(b"< delete %08X >" % (0x1FFC0000 + i) for i in range(n)))
            if random.random() < 0.5:
                self.reset(s)
            else:
                s.close()
            self.soak.stop.wait(0.5)

    def _bcm_readd(self) -> None:
        s = self.open("bcm-readd", None)
        batch = b"< add 9999999999 0 7F4 1 00 >" * 5000
        while not self.soak.stop.is_set():
            if self.drive(s, "bcm-readd", batch):
                self.note("bcm-readd", "re-adds", 5000)
        s.close()

    def _bcm_cyclic(self) -> None:
        s = self.open("bcm-cyclic", None)
        jobs = b"".join(b"< add 0 1 %03X 8 1 2 3 4 5 6 7 8 >" % i for i in range(0x7F8, 0x7FF))
        self.drive(s, "bcm-cyclic", jobs)
        renew = time.monotonic() + 30
        while not self.soak.stop.is_set() and time.monotonic() < renew:
            self.drive(s, "bcm-cyclic", b"", timeout_s=2)
            self.soak.stop.wait(1)
        self.reset(s)

    def _isotp_flood(self) -> None:
        s = self.open("isotp-flood", b"isotpmode")
        self.drive(s, "isotp-flood", b"< isotpconf 6F0 6F8 0 0 0 >")
        batch = b"< sendpdu %s >" % PDU_HEX * 16
        while not self.soak.stop.is_set():
            if self.drive(s, "isotp-flood", batch):
                self.note("isotp-flood", "PDUs offered", 16)
        s.close()

    def _isotp_pair_tx(self) -> None:
        s = self.open("isotp-pair", b"isotpmode")
        self.drive(s, "isotp-pair", b"< isotpconf 7F2 7F3 0 0 0 >")
        batch = b"< sendpdu %s >" % PDU_HEX * 8
        while not self.soak.stop.is_set():
            if self.drive(s, "isotp-pair", batch):
                self.note("isotp-pair", "PDUs offered", 8)
        s.close()

    def _isotp_pair_rx(self) -> None:
        s = self.open("isotp-pair", b"isotpmode")
        s.sendall(b"< isotpconf 7F3 7F2 0 0 0 >")
        s.settimeout(0.5)
        tail = b""
        while not self.soak.stop.is_set():
            try:
                chunk = s.recv(1 << 16)
            except TimeoutError:
                continue
            if not chunk:
                raise ConnectionResetError("closed by the broker")
            self.note("isotp-pair", "PDUs received", (tail + chunk).count(b"< pdu "))
            self._count("isotp-pair", chunk)
            tail = chunk[-5:]  # a "< pdu " split between two reads counted once
        s.close()

    def _malformed(self) -> None:
        s = self.open("malformed", None)  # BCM after open
        mode = b"bcmmode"
        rng = random.Random()
        while not self.soak.stop.is_set():
            if rng.random() < 0.02:  # longer than the broker takes: it closes the connection
                self.drive(s, "malformed", b"< send 7F5 " + b"1" * (MAX_COMMAND_BYTES + 10))
            self.drive(s, "malformed", MALFORMED[mode] + ALWAYS)
            self.note("malformed", f"batches in {mode.decode()}")
            mode = rng.choice([m for m in MALFORMED if m != mode])
            self.drive(s, "malformed", b"< %s >" % mode)
            time.sleep(0.01)
        s.close()


def fresh_client_answers(addr: tuple[str, int], channel: str) -> bool:
    """A new client gets ``< hi >``, opens the channel and has its ``< echo >`` answered."""
    try:
        with socket.create_connection(addr, timeout=10) as s:
            got = b""
            s.sendall(f"< open {channel} >< echo >".encode())
            while b"< echo >" not in got:
                chunk = s.recv(4096)
                if not chunk:
                    return False
                got += chunk
            return got.startswith(b"< hi >") and b"< ok >" in got
    except OSError:
        return False


def vm_mib(pid: int, field: str = "VmRSS") -> float:
    """``field`` of /proc/PID/status in MiB (VmRSS now, VmHWM the peak)."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith(field + ":"):
            return int(line.split()[1]) / 1024
    return float("nan")


def cpu_s(pid: int) -> float:
    f = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(f[11]) + int(f[12])) / os.sysconf("SC_CLK_TCK")


def serve_flags() -> list[str]:
    """``rover bus serve``'s bounds, stated explicitly (the RSS bound is computed from them)."""
    return [
        "--memory-budget-mib",
        str(DEFAULT_MEMORY_BUDGET_BYTES >> 20),
        "--max-connections",
        str(DEFAULT_MAX_CONNECTIONS),
    ]


def hil_once(cmd: list[str], cwd: Path, expected: dict[str, Any]) -> tuple[str, str | None]:
    """One ``rover hil`` run: ("ok" | "flagged" | "differ" | "failed", a note). Flagged: exit 1, its own verdict
    that the run was disturbed (it may differ from ``rover eval``); exit 0 and different is "differ"."""
    try:
        p = subprocess.run(cmd, capture_output=True, text=True, cwd=cwd, timeout=600)
    except subprocess.TimeoutExpired:
        return "failed", "timed out after 600 s"
    last = p.stderr.strip().splitlines()[-1] if p.stderr.strip() else f"rc {p.returncode}"
    if p.returncode == 1 and "the HIL run was not clean" in last:
        return "flagged", f"flagged: {last}"
    if p.returncode == 3 and "ECU lost" in last:  # LoopLostError: stopped, no result given
        return "lost", f"lost: {last}"
    if p.returncode != 0:
        return "failed", last
    got = json.loads(p.stdout)
    if {k: got[k] for k in expected} == expected:
        return "ok", None
    keys = [k for k in expected if got[k] != expected[k]]
    return "differ", f"differs in {keys}; ecu_state {got.get('ecu_state')}, faults {got.get('faults')}"


def judge(alive: bool, rss0: float, peak: float, hil: dict[str, int], lost: int) -> tuple[dict[str, bool], float]:
    """The soak's verdicts, and the stated RSS bound in MiB (the idle broker's RSS at start as the baseline)."""
    bound = rss_bound_bytes(round(rss0 * (1 << 20)), DEFAULT_MEMORY_BUDGET_BYTES, DEFAULT_MAX_CONNECTIONS) / (1 << 20)
    h = hil
    verdicts = {
        "broker alive (running, a fresh client answered)": alive,
        f"peak RSS (VmHWM) {peak:.1f} MiB <= stated bound {bound:.1f} MiB": peak <= bound,
        f"every HIL run equal or flagged ({h['ok']} equal, {h['flagged']} flagged (exit 1, disturbed), "
        f"{h['lost']} ECU lost (exit 3, no result), {h['differ']} differ with exit 0, {h['failed']} failed "
        "otherwise)": not (h["differ"] or h["failed"]),
        "at least one HIL run equal to rover eval": h["ok"] > 0,
        f"no healthy frame lost ({lost} lost)": not lost,
    }
    return verdicts, bound


def print_roles(roles: Roles) -> None:
    print("refusals (< error ... > replies) and events per new role:")
    for r in sorted(set(roles.counts) | set(roles.events)):
        print(f"  {r:<14} {dict(roles.counts.get(r, {}))}  {dict(roles.events.get(r, {}))}")
