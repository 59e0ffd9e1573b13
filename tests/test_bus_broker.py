"""The socketcand broker: protocol details, isolation of bad/slow/vanished clients, python-can across processes."""

from __future__ import annotations

import os
import re
import signal
import socket
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import can
import pytest
from support import Raw, rover_bus_serve

from bus.broker import Broker, format_frame, parse_send
from bus.broker_core import BrokerCounters
from bus.broker_protocol import MAX_COMMAND_BYTES
from bus.spec import open_bus

ROOT = Path(__file__).resolve().parents[1]


def test_handshake_replies_are_exact_and_separate(broker: Broker) -> None:
    r = Raw(broker)
    assert r.sock.recv(256) == b"< hi >"  # alone, as python-can's exact compare needs
    r.sock.sendall(b"< open can0 >")
    assert r.sock.recv(256) == b"< ok >"
    r.sock.sendall(b"< rawmode >")
    assert r.sock.recv(256) == b"< ok >"
    r.cmd(b"< echo >", b"< echo >")
    r.cmd(b"< frobnicate >", b"< error unknown command >")
    r.cmd(b"< echo >", b"< echo >")  # an unknown command does not disconnect
    r.close()


def test_frame_format_and_no_echo_to_sender(broker: Broker) -> None:
    a, b, c = Raw(broker).raw_mode(), Raw(broker).raw_mode(), Raw(broker).raw_mode(b"other")
    a.sock.sendall(b"< send 123 3 1 a2 ff >< send 1ABCDEF0 0 >")
    for peer in (b,):
        line = peer.read_until(b">")
        assert re.fullmatch(rb"< frame 123 \d+\.\d{6} 01A2FF >", line), line
        assert re.fullmatch(rb"< frame 1ABCDEF0 \d+\.\d{6}  >", peer.read_until(b">"))
    a.cmd(b"< echo >", b"< echo >")  # nothing of its own frames came back first
    c.cmd(b"< echo >", b"< echo >")  # another channel saw nothing
    for x in (a, b, c):
        x.close()


def test_parse_and_format_helpers() -> None:
    assert parse_send([b"send", b"7E0", b"8", *[b"0"] * 8]) == (0x7E0, False, bytes(8))
    assert parse_send([b"send", b"00000001", b"1", b"ff"]) == (1, True, b"\xff")
    assert format_frame(0x7E8, False, b"\x02\x7e", 12.5) == b"< frame 7E8 12.500000 027E >"


@pytest.mark.parametrize(
    ("bad", "kind"),
    [
        (b"< send 123 9 1 2 3 4 5 6 7 8 9 >", "fd_frame"),
        (b"< send 125 C 1 2 3 4 5 6 7 8 9 a b c >", "fd_frame"),  # python-can's CAN FD send
        (b"< send 125 4  >", "remote_frame"),  # python-can's remote frame: DLC without data
        (b"< send 800 1 0 >", "bad_command"),
        (b"< send 12g 1 0 >", "bad_command"),
        (b"< send 123 1 100 >", "bad_command"),
        (b"< send 123 1 +f >", "bad_command"),  # strict: upstream's sscanf would take +f as 0x0F
        (b"< send 0x12 1 0 >", "bad_command"),
    ],
)
def test_malformed_send_is_counted_and_the_client_stays(broker: Broker, bad: bytes, kind: str) -> None:
    good_rx = Raw(broker).raw_mode()
    tx = Raw(broker).raw_mode()
    tx.sock.sendall(bad + b"< send 100 1 7 >")
    assert good_rx.read_until(b">").endswith(b" 07 >")  # the bad one never reached the bus, the next did
    tx.cmd(b"< echo >", b"< echo >")  # no reply to the bad send (upstream only logs it), still connected
    assert broker.stats["bad_commands"] == 1 and broker.stats["frames_in"] == 1
    if kind != "bad_command":
        assert broker.stats[kind] == 1
    for x in (good_rx, tx):
        x.close()


def test_counters_report_the_same_keys_in_the_same_order() -> None:
    """``Broker.stats`` (and ``rover bus serve``'s last line) is the counters by name, in this order."""
    counters = BrokerCounters()
    for kind in ("bad_command", "fd_frame", "remote_frame", "fd_frame"):
        counters.count_bad(kind)
    assert counters.as_dict() == {
        "connections": 0,
        "refused": 0,
        "handshake_timeouts": 0,
        "frames_in": 0,
        "frames_out": 0,
        "dropped": 0,
        "protocol_errors": 0,
        "client_faults": 0,
        "bad_commands": 4,
        "fd_frame": 2,
        "remote_frame": 1,
        "garbage_bytes": 0,
        "accept_errors": 0,
        "error_frames": 0,
        "peak_queued_bytes": 0,
        "cap_refusals": 0,
        "tx_dropped": 0,
    }
    assert list(counters.as_dict()) == [
        "connections",
        "refused",
        "handshake_timeouts",
        "frames_in",
        "frames_out",
        "dropped",
        "protocol_errors",
        "client_faults",
        "bad_commands",
        "fd_frame",
        "remote_frame",
        "garbage_bytes",
        "accept_errors",
        "error_frames",
        "peak_queued_bytes",
        "cap_refusals",
        "tx_dropped",
    ]


def test_garbage_outside_brackets_is_discarded_as_upstream(broker: Broker) -> None:
    rx, tx = Raw(broker).raw_mode(), Raw(broker).raw_mode()
    tx.sock.sendall(b"hello there\n< send 100 1 8 > junk")
    assert rx.read_until(b">").endswith(b" 08 >")
    tx.cmd(b"< echo >", b"< echo >")
    assert broker.stats["garbage_bytes"] == len(b"hello there\n") + len(b" junk")
    rx.close()
    tx.close()


def test_overlong_command_gets_an_error_and_a_disconnect(broker: Broker) -> None:
    rx, tx = Raw(broker).raw_mode(), Raw(broker).raw_mode()
    bad = Raw(broker).raw_mode()
    bad.sock.sendall(b"<" + b"x" * (MAX_COMMAND_BYTES + 10))
    assert bad.closed()
    assert b"< error command too long >" in bad.buf
    tx.sock.sendall(b"< send 100 1 7 >")
    assert rx.read_until(b">").endswith(b" 07 >")
    assert broker.stats["protocol_errors"] == 1
    for x in (rx, tx, bad):
        x.close()


def test_many_clients_each_get_everyone_elses_frames(broker: Broker) -> None:
    clients = [Raw(broker).raw_mode() for _ in range(8)]
    for k, c in enumerate(clients):
        c.sock.sendall(b"".join(b"< send %03X 1 %x >" % (0x100 + k, i) for i in range(50)))
    for k, c in enumerate(clients):
        seen: dict[int, list[int]] = {}
        for _ in range(7 * 50):
            m = re.fullmatch(rb"< frame ([0-9A-F]{3}) \d+\.\d{6} ([0-9A-F]{2}) >", c.read_until(b">"))
            assert m is not None
            seen.setdefault(int(m.group(1), 16), []).append(int(m.group(2), 16))
        assert seen == {0x100 + j: list(range(50)) for j in range(8) if j != k}  # per sender in order, no echo
    for c in clients:
        c.close()


def slow_dropped(broker: Broker) -> int:
    return sum(c.dropped for c in list(broker._clients.values()))


def test_slow_client_cannot_stall_the_others() -> None:
    with Broker(port=0, max_queue_bytes=64 * 1024) as broker:
        tx, rx = Raw(broker).raw_mode(), Raw(broker).raw_mode()
        slow = Raw(broker, rcvbuf=4096).raw_mode()  # and it never reads
        n, batch = 40000, 500  # 1.4 MB: more than queue + kernel buffers of the slow client
        got = 0
        for start in range(0, n, batch):  # the reader keeps pace batch by batch; the slow one never reads
            tx.sock.sendall(b"".join(b"< send 100 2 %x %x >" % (i >> 8, i & 0xFF) for i in range(start, start + batch)))
            while got < start + batch:
                line = rx.read_until(b">", timeout=10)
                assert line.endswith(b" %04X >" % (got & 0xFFFF)), (got, line)
                got += 1
        assert broker.stats["dropped"] > 0  # the slow client's queue overflowed, counted
        assert broker.stats["frames_out"] == broker.stats["frames_in"] * 2  # every frame queued for both
        assert 0 < slow_dropped(broker) == broker.stats["dropped"]  # only the slow one lost (its oldest) frames
        assert max(c.out.cost() for c in list(broker._clients.values())) <= 64 * 1024
        assert broker.client_count == 3
        for x in (tx, rx, slow):
            x.close()


def test_vanished_client_is_dropped(broker: Broker) -> None:
    a, b = Raw(broker).raw_mode(), Raw(broker).raw_mode()
    gone = Raw(broker).raw_mode()
    gone.sock.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, b"\x01\x00\x00\x00\x00\x00\x00\x00")
    gone.close()  # RST
    a.sock.sendall(b"< send 101 1 5 >")
    assert b.read_until(b">").endswith(b" 05 >")
    deadline = time.monotonic() + 5
    while broker.client_count != 2 and time.monotonic() < deadline:
        time.sleep(0.01)
    assert broker.client_count == 2
    a.close()
    b.close()


SENDER = textwrap.dedent("""
    import sys, can
    from bus.spec import open_bus
    bus = open_bus(sys.argv[1])
    n = int(sys.argv[2])
    print("ready", flush=True)
    sys.stdin.readline()
    for i in range(n):
        bus.send(can.Message(arbitration_id=0x100 + (i % 7), data=i.to_bytes(4, "little"), is_extended_id=False))
    print("sent", flush=True)
    sys.stdin.readline()
    bus.shutdown()
""")

RECEIVER = textwrap.dedent("""
    import sys
    from bus.spec import open_bus
    bus = open_bus(sys.argv[1])
    n = int(sys.argv[2])
    print("ready", flush=True)
    for i in range(n):
        m = bus.recv(10)
        if m is None:
            print(f"timeout after {i}", flush=True); sys.exit(1)
        if int.from_bytes(m.data, "little") != i or m.arbitration_id != 0x100 + (i % 7):
            print(f"order broken at {i}: {m}", flush=True); sys.exit(1)
    print(f"ok {n}", flush=True)
    bus.shutdown()
""")


def _python(script: str, *args: str) -> subprocess.Popen:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.Popen(
        [sys.executable, "-c", script, *args],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
        env=env,
        cwd=ROOT,
    )


@pytest.mark.timeout(90)
def test_two_processes_exchange_100000_frames_in_order(broker: Broker) -> None:
    n = 100_000
    rx = _python(RECEIVER, broker.url(), str(n))
    tx = _python(SENDER, broker.url(), str(n))
    try:
        assert rx.stdout.readline().strip() == "ready"
        assert tx.stdout.readline().strip() == "ready"
        t0 = time.perf_counter()
        tx.stdin.write("go\n")
        tx.stdin.flush()
        assert tx.stdout.readline().strip() == "sent"
        assert rx.stdout.readline().strip() == f"ok {n}"
        elapsed = time.perf_counter() - t0
        print(f"100k frames through the broker in {elapsed:.2f} s ({n / elapsed:.0f} frames/s)")
        tx.stdin.write("done\n")
        tx.stdin.flush()
        assert rx.wait(10) == 0 and tx.wait(10) == 0
        assert broker.stats["dropped"] == 0
    finally:
        for p in (rx, tx):
            if p.poll() is None:
                p.kill()


@pytest.mark.timeout(60)
def test_client_killed_mid_stream(broker: Broker) -> None:
    n = 1_000_000
    victim = _python(RECEIVER, broker.url(), str(n))
    tx = _python(SENDER, broker.url(), str(n))
    watcher = open_bus(broker.url())
    try:
        assert victim.stdout.readline().strip() == "ready"
        assert tx.stdout.readline().strip() == "ready"
        tx.stdin.write("go\n")
        tx.stdin.flush()
        assert watcher.recv(5) is not None  # the stream is flowing
        victim.send_signal(signal.SIGKILL)
        victim.wait(5)
        tx.kill()  # the sender too, mid-stream
        tx.wait(5)
        deadline = time.monotonic() + 5
        while broker.client_count > 1 and time.monotonic() < deadline:
            time.sleep(0.01)
        assert broker.client_count == 1
        other = open_bus(broker.url())
        try:
            while watcher.recv(0.2) is not None:
                pass  # drain the killed sender's backlog
            other.send(can.Message(arbitration_id=0x7E0, data=b"\x02\x10\x02", is_extended_id=False))
            got = watcher.recv(5)
            assert got is not None and got.arbitration_id == 0x7E0
        finally:
            other.shutdown()
    finally:
        watcher.shutdown()
        for p in (victim, tx):
            if p.poll() is None:
                p.kill()


def test_rover_bus_serve_as_a_subprocess() -> None:
    proc = rover_bus_serve()
    try:
        line = ""
        while "serving" not in line:
            line = proc.stderr.readline()
            assert line, "broker exited"
        port = int(re.search(r"127\.0\.0\.1:(\d+)/", line).group(1))
        a, b = open_bus(f"socketcand://127.0.0.1:{port}/x"), open_bus(f"socketcand://127.0.0.1:{port}/x")
        try:
            a.send(can.Message(arbitration_id=0x110, data=bytes(8), is_extended_id=False))
            got = b.recv(5)
            assert got is not None and got.arbitration_id == 0x110 and not got.is_extended_id
        finally:
            a.shutdown()
            b.shutdown()
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(10) == 130  # interrupted (README, "Exit codes")
    finally:
        if proc.poll() is None:
            proc.kill()


def test_client_gets_an_error_not_a_busy_loop_when_the_broker_goes() -> None:
    b = Broker(port=0).start()
    bus = open_bus(b.url())
    try:
        b.stop()
        t = time.process_time()
        with pytest.raises(can.CanOperationError, match="closed the connection"):
            for _ in range(1000):
                bus.recv(0.5)
        assert time.process_time() - t < 0.5  # no spinning before the error
    finally:
        bus.shutdown()


def test_port_in_use_is_a_user_error(broker: Broker) -> None:
    from ga_host.cli.main import main

    assert main(["bus", "serve", "--port", str(broker.address[1])]) == 2
