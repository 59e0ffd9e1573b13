"""The broker's memory bounded outside the queue budget: every per-client structure capped, released on leaving.

In-process: the caps refuse cleanly and the session goes on (BCM jobs, ISO-TP
queue), a re-added BCM job replaces its timer, BCM and ISO-TP frames go through
the emulated bus's transmit limit, and a client that leaves leaves nothing
behind. Against a live ``rover bus serve`` (a subprocess, so its RSS is its
own): each flood stays under :func:`bus.broker_limits.rss_bound_bytes`, and
rounds of flood and leave do not make it grow.
"""

from __future__ import annotations

import gc
import re
import selectors
import signal
import socket
import subprocess
import time
import tracemalloc
import weakref
from collections.abc import Callable
from pathlib import Path

import pytest
from support import Raw, rover_bus_serve, wait_until

from bus.broker import Broker
from bus.broker_bcm import TOO_MANY_JOBS, BcmJobs, BcmMode
from bus.broker_core import Client
from bus.broker_isotp import QUEUE_FULL, IsotpChannel, IsotpMode
from bus.broker_limits import (
    BCM_MAX_JOBS,
    CLIENT_STATE_MAX_BYTES,
    ISOTP_MAX_WAITING_PDUS,
    TX_QUEUE_FRAMES,
    frame_bits,
    rss_bound_bytes,
)
from bus.broker_nobus import NoBusMode
from bus.broker_protocol import ISOTP_MAX_PDU, MAX_COMMAND_BYTES, Frame

PDU_HEX = b"5A" * ISOTP_MAX_PDU  #: the longest PDU a sendpdu carries


def std_or_ext(i: int) -> bytes:
    """The i-th distinct CAN id as the protocol writes it (standard ids first, then extended)."""
    return b"%03X" % i if i <= 0x7FF else b"%08X" % i


def drive(sock: socket.socket, payload: bytes, timeout_s: float = 120.0) -> bytes:
    """Send ``payload`` and ``< echo >`` while reading every reply, until the echo's: what the broker answered."""
    data = memoryview(payload + b"< echo >")
    got, sent = bytearray(), 0
    sock.setblocking(False)
    sel = selectors.DefaultSelector()
    sel.register(sock, selectors.EVENT_READ | selectors.EVENT_WRITE)
    deadline = time.monotonic() + timeout_s
    try:
        while not got.endswith(b"< echo >"):
            assert time.monotonic() < deadline, f"no echo after {timeout_s} s ({sent} of {len(data)} bytes sent)"
            for _, events in sel.select(1.0):
                if events & selectors.EVENT_READ:
                    chunk = sock.recv(1 << 16)
                    if not chunk:
                        raise ConnectionError(f"broker closed the connection; got {bytes(got[-200:])!r}")
                    got += chunk
                if events & selectors.EVENT_WRITE and sent < len(data):
                    try:
                        sent += sock.send(data[sent : sent + (1 << 16)])
                    except BlockingIOError:
                        continue
                    if sent == len(data):
                        sel.modify(sock, selectors.EVENT_READ)
    finally:
        sel.close()
        sock.setblocking(True)
    return bytes(got)


def bcm_client(addr: Broker | tuple[str, int], channel: bytes = b"can0") -> Raw:
    return Raw(addr).opened(channel)  # BCM is the mode after open


def isotp_client(addr: Broker | tuple[str, int], tx: bytes, rx: bytes, channel: bytes = b"can0") -> Raw:
    c = Raw(addr).opened(channel)
    c.cmd(b"< isotpmode >", b"< ok >")
    c.sock.sendall(b"< isotpconf %s %s 0 0 0 >" % (tx, rx))
    c.cmd(b"< echo >", b"< echo >")
    return c


def client_of(broker: Broker, raw: Raw) -> Client:
    """The broker's Client for a test socket."""
    peer = "{}:{}".format(*raw.sock.getsockname())
    (c,) = [c for c in list(broker._clients.values()) if c.peer == peer]
    return c


# --- the caps, in process ----------------------------------------------------------------------
def test_bcm_jobs_capped_with_a_clean_refusal_and_the_session_goes_on(broker: Broker) -> None:
    bcm = bcm_client(broker)
    n_tx = BCM_MAX_JOBS - 10
    jobs = b"".join(b"< add 1000 0 %s 1 00 >" % std_or_ext(i) for i in range(n_tx))
    subs = b"".join(b"< subscribe 0 0 %s >" % std_or_ext(0x1000 + i) for i in range(10))
    assert drive(bcm.sock, jobs + subs) == b"< echo >"  # all taken, silently (as upstream)
    refused = drive(bcm.sock, b"< add 0 0 7FF 0 >< update 7FE 0 >< subscribe 0 0 7FD >< filter 0 0 7FC 1 FF >")
    assert refused == TOO_MANY_JOBS * 4 + b"< echo >"
    ok = b"< add 0 5000 000 1 01 >< update 001 1 02 >< subscribe 0 0 00001000 >< unsubscribe 00001001 >"
    assert drive(bcm.sock, ok + b"< delete 002 >< add 0 0 7FF 0 >< subscribe 0 0 7FD >") == b"< echo >"
    mode = client_of(broker, bcm).mode
    assert isinstance(mode, BcmMode) and len(mode.jobs) == BCM_MAX_JOBS
    assert broker.stats["cap_refusals"] == 4 and broker.stats["bad_commands"] == 0
    rx = Raw(broker).raw_mode()
    assert b" 000 " in rx.line(timeout=10)  # the session goes on: its replaced job sends


def test_readding_a_bcm_job_replaces_its_timer() -> None:
    jobs = BcmJobs()
    for i in range(100_000):  # the same id, a huge interval: each add voids the last timer
        jobs.command(b"add", [b"9999999999", b"0", b"123", b"1", b"%02X" % (i & 0xFF)], float(i))
    assert len(jobs) == 1 and jobs.timer_entries() <= 2 + 64
    jobs.command(b"add", [b"0", b"100000", b"123", b"1", b"AA"], 0.0)  # re-added at 0.1 s: one timer, one frame
    sends, _ = jobs.due(0.1)
    assert sends == [Frame(0x123, False, b"\xaa")]
    for _ in range(1000):  # delete and re-add, subscriptions re-made while throttled: nothing piles up either
        jobs.command(b"delete", [b"123"], 1.0)
        jobs.command(b"add", [b"5", b"0", b"123", b"0"], 1.0)
        jobs.command(b"subscribe", [b"1000", b"0", b"456"], 1.0)
        for _ in range(3):
            jobs.on_frame(Frame(0x456, False, b"\x01"), 0.0, 1.0)
    assert len(jobs) == 2 and jobs.timer_entries() <= 2 * 2 + 64


def test_isotp_queue_capped_with_a_clean_refusal_and_the_session_goes_on(broker: Broker) -> None:
    tester = isotp_client(broker, b"7E0", b"7E8")  # no ECU: the first PDU waits for a flow control
    n = ISOTP_MAX_WAITING_PDUS + 1 + 20
    got = drive(tester.sock, b"< sendpdu %s >" % PDU_HEX * n)
    assert got == QUEUE_FULL * 20 + b"< echo >"
    mode = client_of(broker, tester).mode
    assert isinstance(mode, IsotpMode) and mode.channel is not None
    assert mode.channel.waiting()[0] <= ISOTP_MAX_WAITING_PDUS
    assert broker.stats["cap_refusals"] == 20
    # no flow control comes: each PDU times out in turn (1 s each), and then the channel takes PDUs again
    wait_until(lambda: mode.channel.waiting() == (0, 0) and mode.deadline() is None, 60, "the queue to drain")
    ecu = isotp_client(broker, b"7E8", b"7E0")
    assert drive(tester.sock, b"< sendpdu %s >" % PDU_HEX) == b"< echo >"
    assert ecu.read_until(b">", timeout=10).endswith(b" " + PDU_HEX + b" >")


# --- the transmit limit (--bitrate) -------------------------------------------------------------
def test_bcm_cyclic_frames_go_through_the_transmit_limit() -> None:
    bitrate = 125_000
    with Broker(port=0, bitrate=bitrate) as broker:
        rx = Raw(broker).raw_mode()
        bcm = bcm_client(broker)
        jobs = b"".join(b"< add 0 1 %03X 8 1 2 3 4 5 6 7 8 >" % (0x100 + i) for i in range(32))  # every 1 us
        assert drive(bcm.sock, jobs) == b"< echo >"
        stamps = [float(rx.line(timeout=10).split()[3]) for _ in range(200)]  # meanwhile the jobs ran on
        spacing = frame_bits(Frame(0x100, False, bytes(8))) / bitrate
        assert stamps[-1] - stamps[0] >= 0.99 * spacing * (len(stamps) - 1)  # never faster than the bus
        bus = broker._channels.by_name["can0"].bus
        assert bus is not None and bus.queue_len(client_of(broker, bcm)) < TX_QUEUE_FRAMES
        assert bus.peak_queue_len < TX_QUEUE_FRAMES and broker.stats["tx_dropped"] > 0
        bcm.close()
        wait_until(lambda: broker.client_count == 1, 10, "the BCM client dropped")
        assert not bus.queues  # its waiting frames went with it


def test_isotp_frames_go_through_the_transmit_limit_and_arrive_whole() -> None:
    with Broker(port=0, bitrate=500_000) as broker:
        tester = isotp_client(broker, b"7E0", b"7E8")
        ecu = isotp_client(broker, b"7E8", b"7E0")
        assert drive(tester.sock, b"< sendpdu %s >" % PDU_HEX * 3) == b"< echo >"
        for _ in range(3):  # ~590 frames each, block size 0, STmin 0: can-isotp makes them all at once
            assert ecu.read_until(b">", timeout=60).endswith(b" " + PDU_HEX + b" >")
        bus = broker._channels.by_name["can0"].bus
        assert bus is not None and bus.peak_queue_len <= TX_QUEUE_FRAMES
        assert broker.stats["tx_dropped"] == 0  # ISO-TP waits for room, it never loses a frame


# --- leaving ------------------------------------------------------------------------------------
def test_a_client_that_leaves_leaves_nothing_behind() -> None:
    with Broker(port=0, bitrate=125_000) as broker:
        bcm = bcm_client(broker, b"jobs")
        full = b"".join(b"< add 0 1 %s 8 1 2 3 4 5 6 7 8 >" % std_or_ext(i) for i in range(BCM_MAX_JOBS))
        assert drive(bcm.sock, full) == b"< echo >"
        tester = isotp_client(broker, b"7E0", b"7E8", b"isotp")
        drive(tester.sock, b"< sendpdu %s >" % PDU_HEX * (ISOTP_MAX_WAITING_PDUS + 1))
        names = [Raw(broker).opened(b"name%d" % i) for i in range(50)]  # distinct channel names
        modes = [weakref.ref(client_of(broker, x).mode) for x in (bcm, tester)]

        def filling() -> bool:  # holds nothing once it returns (the frame on the wire names its sender)
            bus = broker._channels.by_name["jobs"].bus
            assert bus is not None
            return bus.queue_len(client_of(broker, bcm)) > 1

        wait_until(filling, 30, "the BCM jobs filling their transmit queue")
        for x in (bcm, tester, *names):
            x.close()
        wait_until(lambda: broker.client_count == 0, 10, "every client dropped")
        gc.collect()
        assert [m() for m in modes] == [None, None]  # jobs, timers, the ISO-TP stack and its queue: gone
        assert broker._channels.by_name == {} and not broker._timed and broker.queued_bytes == 0
        assert not broker._out.dirty and not broker._out.recheck


def _bcm_at_the_cap() -> BcmJobs:
    jobs, half = BcmJobs(), BCM_MAX_JOBS // 2
    for i in range(half):  # armed transmit jobs, and throttled filters each holding a pending frame and a timer
        jobs.command(b"add", [b"1000", b"0", std_or_ext(0x1000 + i), b"8", *[b"FF"] * 8], 0.0)
        jobs.command(b"filter", [b"1000", b"0", std_or_ext(i), b"8", *[b"FF"] * 8], 0.0)
        for k in range(3):
            jobs.on_frame(Frame(i, i > 0x7FF, bytes([k]) * 8), 0.0, 0.0)
    while jobs.timer_entries() < 2 * BCM_MAX_JOBS + 60:  # void entries too, as many as the sweep leaves
        jobs.command(b"add", [b"1000", b"0", std_or_ext(0x1000), b"8", *[b"FF"] * 8], 0.0)
    assert len(jobs) == BCM_MAX_JOBS
    return jobs


def _isotp_at_the_cap() -> IsotpChannel:
    ch = IsotpChannel([b"7E0", b"7E8", b"0", b"0", b"0"])
    ch.send(bytes(ISOTP_MAX_PDU))
    ch.process(0)  # the first frame of the first PDU, waiting for the bus
    for _ in range(ISOTP_MAX_WAITING_PDUS):
        ch.send(bytes(ISOTP_MAX_PDU))
    (first,), _ = ch.process(1)  # on the bus
    assert first.data[:3] == b"\x1f\xff\x00"
    ch.on_frame(Frame(0x7E8, False, b"\x30\x00\x00"))  # flow control: block size 0, STmin 0
    ch.process(0)  # every consecutive frame of it made at once (and the next PDU's first), waiting for the bus
    assert ch.waiting()[1] >= -(-(ISOTP_MAX_PDU - 6) // 7)
    return ch


def _client_at_rest() -> Client:
    c = Client(socket.socket(), "127.0.0.1:65535", 0.0, NoBusMode())  # what the broker keeps of any connection
    c.sock.close()
    return c


def test_one_clients_state_at_the_caps_fits_client_state_max_bytes() -> None:
    """What CLIENT_STATE_MAX_BYTES (and so the stated RSS bound) rests on, measured with tracemalloc."""
    input_bytes = MAX_COMMAND_BYTES + (1 << 16)  # its unparsed input at most: a partial command and one recv
    grown = {}
    gc.collect()
    tracemalloc.start()
    try:
        for make in (_bcm_at_the_cap, _isotp_at_the_cap, _client_at_rest):
            gc.collect()  # the last one's cycles (the ISO-TP stack's) gone first
            before = tracemalloc.get_traced_memory()[0]
            keep = make()
            gc.collect()
            grown[make.__name__] = tracemalloc.get_traced_memory()[0] - before
            del keep
    finally:
        tracemalloc.stop()
    print(f"one client's state at the caps (bytes): {grown}, input buffer {input_bytes}")
    mode = max(grown["_bcm_at_the_cap"], grown["_isotp_at_the_cap"])
    assert mode + grown["_client_at_rest"] + input_bytes <= CLIENT_STATE_MAX_BYTES


# --- a live broker's RSS ------------------------------------------------------------------------
BUDGET_MIB = 1
MAX_CONNECTIONS = 4


def _rss_kib(pid: int, field: str = "VmRSS") -> int:
    m = re.search(field + r":\s+(\d+) kB", Path(f"/proc/{pid}/status").read_text())
    assert m is not None
    return int(m.group(1))


def _flood_bcm_distinct(addr: tuple[str, int]) -> None:
    c = bcm_client(addr)
    drive(c.sock, b"".join(b"< add 1000 0 %s 1 00 >" % std_or_ext(i) for i in range(30_000)))
    c.close()


def _flood_bcm_readd(addr: tuple[str, int]) -> None:
    c = bcm_client(addr)
    drive(c.sock, b"< add 9999999999 0 123 1 00 >" * 40_000)
    c.close()


def _flood_isotp(addr: tuple[str, int]) -> None:
    c = isotp_client(addr, b"7E0", b"7E8")
    drive(c.sock, b"< sendpdu %s >" % PDU_HEX * 3000)
    c.close()


def _flood_bcm_bitrate(addr: tuple[str, int]) -> None:
    c = bcm_client(addr)
    jobs = b"".join(b"< add 0 1 %s 8 1 2 3 4 5 6 7 8 >" % std_or_ext(i) for i in range(2000))  # every 1 us
    drive(c.sock, jobs)
    end = time.monotonic() + 1.5
    while time.monotonic() < end:  # the jobs run: 1.5 s of cyclic frames far beyond what the bus carries
        drive(c.sock, b"")
    c.close()


FLOODS: dict[str, tuple[Callable[[tuple[str, int]], None], tuple[str, ...]]] = {
    "bcm_distinct_ids": (_flood_bcm_distinct, ()),
    "bcm_readd_huge_interval": (_flood_bcm_readd, ()),
    "isotp_sendpdu": (_flood_isotp, ()),
    "bcm_bitrate": (_flood_bcm_bitrate, ("--bitrate", "125000")),
}


@pytest.mark.timeout(300)
@pytest.mark.parametrize("flood", list(FLOODS))
def test_live_broker_rss_bounded_under_flood_and_not_growing_after_clients_leave(flood: str) -> None:
    run, extra = FLOODS[flood]
    proc = rover_bus_serve("--memory-budget-mib", str(BUDGET_MIB), "--max-connections", str(MAX_CONNECTIONS), *extra)
    try:
        line = ""
        while "serving" not in line:
            line = proc.stderr.readline()
            assert line, "broker exited"
        m = re.search(r"127\.0\.0\.1:(\d+)/", line)
        assert m is not None
        addr = ("127.0.0.1", int(m.group(1)))
        probe = bcm_client(addr)  # the first client: what serving one costs is part of the baseline
        probe.cmd(b"< echo >", b"< echo >")
        probe.close()
        baseline = _rss_kib(proc.pid) << 10
        bound = rss_bound_bytes(baseline, BUDGET_MIB << 20, MAX_CONNECTIONS)
        after = []
        for _ in range(3):  # flood, leave; again
            run(addr)
            sync = bcm_client(addr)  # the broker has seen the flooder go by the time it answers a newcomer
            sync.cmd(b"< echo >", b"< echo >")
            sync.close()
            peak = _rss_kib(proc.pid, "VmHWM") << 10
            assert peak <= bound, f"{flood}: peak RSS {peak >> 20} MiB over the bound {bound >> 20} MiB"
            after.append(_rss_kib(proc.pid) << 10)
        print(f"{flood}: baseline {baseline >> 10} KiB, after each round {[a >> 10 for a in after]} KiB")
        assert after[-1] <= after[0] + (2 << 20), f"{flood}: RSS keeps growing after clients leave: {after}"
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(10)
            except subprocess.TimeoutExpired:
                proc.kill()
