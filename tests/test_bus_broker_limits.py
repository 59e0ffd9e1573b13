"""The broker bounded under hostile clients (seconds, not the soak's minutes): each beside healthy clients.

Non-readers and reply flooders against the global memory budget, handshake
staller, connection limit, file-descriptor exhaustion, a flooder on an emulated
500 kbit/s bus; plus the queue and arbitration logic on their own.
"""

from __future__ import annotations

import contextlib
import os
import re
import resource
import select
import selectors
import signal
import socket
import time
from pathlib import Path

import can
import pytest
from support import Raw, rover_bus_serve

from bus.broker import Broker
from bus.broker_budget import REPLY_BACKLOG_BYTES
from bus.broker_core import BrokerCounters
from bus.broker_limits import LINE_OVERHEAD_BYTES, TX_QUEUE_FRAMES, BusEmulator, OutQueue, frame_bits
from bus.broker_protocol import MAX_COMMAND_BYTES, Frame
from bus.broker_session import Sessions
from bus.spec import BusSpecError, open_bus

ROOT = Path(__file__).resolve().parents[1]
SMALL_SNDBUF = 4096  #: so the broker's own queues, not the kernel's buffers, hold a non-reader's backlog


def wait_for(pred, timeout: float = 5.0) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(0.01)
    return pred()


def pump(tx: Raw, rx: Raw, n: int, batch: int = 500, can_id: int = 0x100) -> None:
    """tx sends n numbered frames; rx reads every one, in order, batch by batch."""
    got = 0
    for start in range(0, n, batch):
        tx.sock.sendall(
            b"".join(
                b"< send %03X 2 %x %x >" % (can_id, i >> 8 & 0xFF, i & 0xFF)
                for i in range(start, min(n, start + batch))
            )
        )
        while got < min(n, start + batch):
            line = rx.read_until(b">", timeout=10)
            assert line.endswith(b" %04X >" % (got & 0xFFFF)), (got, line)
            got += 1


def test_queue_drops_oldest_whole_lines_never_the_one_being_written() -> None:
    q = OutQueue()
    for i in range(10):
        q.push(b"<%d>" % i)
    assert q.cost() == 30 + 10 * LINE_OVERHEAD_BYTES
    q.consumed(1)  # "<" of line 0 is on the wire
    n, freed = q.drop_oldest(3 * (3 + LINE_OVERHEAD_BYTES))
    assert (n, freed) == (7, 7 * (3 + LINE_OVERHEAD_BYTES))
    assert bytes(q.buf) == b"0><8><9>" and list(q.lens) == [3, 3, 3] and q.head_sent == 1
    q.consumed(len(q.buf))
    assert q.cost() == 0 and not q.lens


def test_arbitration_lowest_id_first_and_bit_rate() -> None:
    bus = BusEmulator(500_000)
    long = Frame(0x700, False, bytes(8))
    bus.submit("a", long, 0.0)  # on the wire at once
    for sender, can_id in (("b", 0x300), ("c", 0x200), ("d", 0x100), ("e", 0x1FFFFFFF)):
        bus.submit(sender, Frame(can_id, can_id > 0x7FF, bytes(8)), 0.0)
    bus.submit("d", Frame(0x050, False, b""), 0.0)  # d's second frame waits behind its first (FIFO per sender)
    done = bus.complete(1.0)
    assert [(s, f.can_id) for s, f, _ in done] == [
        ("a", 0x700),
        ("d", 0x100),
        ("d", 0x050),
        ("c", 0x200),
        ("b", 0x300),
        ("e", 0x1FFFFFFF),
    ]
    ends = [t for _, _, t in done]
    bits = [frame_bits(f) for _, f, _ in done]
    assert ends[-1] == pytest.approx(sum(bits) / 500_000)  # back to back, never faster than the bit rate
    assert bus.next_event() is None


def test_global_budget_drops_oldest_of_the_slowest_healthy_clients_keep_everything() -> None:
    budget = 256 << 10
    with Broker(port=0, memory_budget_bytes=budget, client_sndbuf_bytes=SMALL_SNDBUF) as broker:
        tx, rx = Raw(broker).raw_mode(), Raw(broker).raw_mode()
        sleepers = [Raw(broker, rcvbuf=4096).raw_mode() for _ in range(20)]  # never read
        pump(tx, rx, 30_000)
        line_cost = 40 + LINE_OVERHEAD_BYTES
        assert broker.stats["peak_queued_bytes"] <= budget + line_cost
        by_peer = {c.peer: c for c in broker._clients.values()}
        peer = {x: "{}:{}".format(*x.sock.getsockname()) for x in (tx, rx, *sleepers)}
        assert by_peer[peer[rx]].dropped == by_peer[peer[tx]].dropped == 0
        assert sum(by_peer[peer[x]].dropped for x in sleepers) == broker.stats["dropped"] > 0
        for x in (tx, rx, *sleepers):
            x.close()
        assert wait_for(lambda: broker.client_count == 0)
        assert broker.queued_bytes == 0  # every byte charged was given back


def test_reply_flooder_is_paused_not_served_at_the_others_expense() -> None:
    with Broker(port=0, client_sndbuf_bytes=SMALL_SNDBUF) as broker:
        tx, rx = Raw(broker).raw_mode(), Raw(broker).raw_mode()
        flood = Raw(broker, rcvbuf=4096).raw_mode()
        n = 60_000
        flood.sock.setblocking(False)
        data, sent = b"<>" * n, 0
        end = time.monotonic() + 5
        while time.monotonic() < end and sent < len(data):  # until the broker stops reading it
            try:
                sent += flood.sock.send(data[sent:])
            except BlockingIOError:
                time.sleep(0.01)
        pump(tx, rx, 2000)  # the others go on meanwhile
        (fc,) = [c for c in broker._clients.values() if c.reply_cost]
        assert fc.reply_cost <= REPLY_BACKLOG_BYTES + 64  # it stopped being read when its replies piled up
        assert fc.dropped == 0 and not fc.events & selectors.EVENT_READ and fc.inbuf  # paused, input kept
        flood.sock.setblocking(True)
        flood.sock.sendall(data[sent:] + b"< echo >")
        flood.sock.settimeout(10)
        replies = flood.read_until(b"< echo >", timeout=30)
        assert replies.count(b"< error unknown command >") == n  # paused, never dropped: every one answered
        for x in (tx, rx, flood):
            x.close()


def test_handshake_timeout_closes_stallers_only() -> None:
    with Broker(port=0, handshake_timeout_s=0.3) as broker:
        ok = Raw(broker).raw_mode()
        stall = Raw(broker)
        assert stall.line() == b"< hi >"
        stall.sock.sendall(b"< ope")  # half a command, then nothing
        assert stall.closed()
        assert stall.buf == b"< error handshake timeout >"
        ok.cmd(b"< echo >", b"< echo >")
        assert broker.stats["handshake_timeouts"] == 1


def test_max_connections_refused_cleanly_then_room_again() -> None:
    with Broker(port=0, max_connections=3) as broker:
        clients = [Raw(broker).raw_mode() for _ in range(3)]
        extra = Raw(broker)
        assert extra.closed() and extra.buf == b"< error too many connections >"
        with pytest.raises(BusSpecError, match="too many connections"):
            open_bus(broker.url())
        clients.pop().close()
        assert wait_for(lambda: broker.client_count == 2)
        bus = open_bus(broker.url())
        try:
            clients[0].sock.sendall(b"< send 123 1 1 >")
            got = bus.recv(5)
            assert got is not None and got.arbitration_id == 0x123
        finally:
            bus.shutdown()
        assert broker.stats["refused"] == 2


def test_open_bus_into_the_last_free_slot_every_time() -> None:
    """open_bus probes (connect, ``< hi >``, hang up) then connects: the probe must have given its slot
    back by then, or a broker one short of full refuses the real connection."""
    with Broker(port=0, max_connections=2) as broker:
        keeper = Raw(broker).raw_mode()
        for _ in range(20):
            bus = open_bus(broker.url())
            bus.shutdown()
            assert wait_for(lambda: broker.client_count == 1)
        keeper.cmd(b"< echo >", b"< echo >")
        assert broker.stats["refused"] == 0


def test_reap_frees_peers_that_hung_up_and_keeps_the_rest() -> None:
    sessions = Sessions(
        BrokerCounters(), max_queue_bytes=1 << 16, memory_budget_bytes=1 << 20, bitrate=None, client_sndbuf_bytes=4096
    )
    sessions.out.sel = selectors.DefaultSelector()  # as the broker's loop sets it
    with socket.create_server(("127.0.0.1", 0)) as server:
        peers, ends = [], []
        for _ in range(3):
            peers.append(socket.create_connection(server.getsockname()))
            end, _ = server.accept()
            ends.append(end)
            sessions.add(end, "peer")
        peers[0].close()  # hung up
        peers[1].sendall(b"< echo >")  # unread data: still a live client
        assert wait_for(lambda: select.select([ends[0]], [], [], 0)[0] != [])
        assert wait_for(lambda: select.select([ends[1]], [], [], 0)[0] != [])
        assert sessions.reap_hung_up() == 1
        assert set(sessions.clients) == {ends[1], ends[2]}
        assert sessions.reap_hung_up() == 0
        for sock in peers[1:] + ends:
            sock.close()
    sessions.out.sel.close()


def _cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


@pytest.mark.timeout(60)
def test_out_of_file_descriptors_backs_off_logs_once_and_recovers() -> None:
    limit = 32

    def low_fd_limit() -> None:
        resource.setrlimit(resource.RLIMIT_NOFILE, (limit, limit))

    proc = rover_bus_serve(preexec_fn=low_fd_limit)
    socks: list[socket.socket] = []
    try:
        line = ""
        while "serving" not in line:
            line = proc.stderr.readline()
            assert line, "broker exited"
        addr = ("127.0.0.1", int(re.search(r"127\.0\.0\.1:(\d+)/", line).group(1)))
        for _ in range(limit + 8):  # more than it can have open: the last ones wait in the listen backlog
            s = socket.create_connection(addr, timeout=5)
            socks.append(s)
        cpu0, t0 = _cpu_seconds(proc.pid), time.monotonic()
        time.sleep(1.5)  # out of descriptors with connections pending: it must not spin
        cpu = _cpu_seconds(proc.pid) - cpu0
        assert cpu < 0.5 * (time.monotonic() - t0), f"broker used {cpu:.2f} s CPU while out of descriptors"
        for s in socks[:16]:
            s.close()
        last = socks[-1]
        last.settimeout(10)
        assert last.recv(64) == b"< hi >"  # accepted once descriptors were free again
        for s in socks[16:]:
            s.close()
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=10)
        assert err.count("accept() failed") == 1, err
        assert "accepting connections again" in err
    finally:
        for s in socks:
            s.close()
        if proc.poll() is None:
            proc.kill()


def test_flooder_on_an_emulated_bus_cannot_overtake_lower_ids() -> None:
    bitrate = 500_000
    with Broker(port=0, bitrate=bitrate) as broker:
        rx, ecu, flood = Raw(broker).raw_mode(), Raw(broker).raw_mode(), Raw(broker).raw_mode()
        n = 1000
        flood.sock.sendall(b"< send 7DF 8 2 3E 80 0 0 0 0 0 >" * n)  # TesterPresent as fast as TCP goes
        line = rx.line()
        assert b" 7DF " in line
        ecu.sock.sendall(b"< send 110 8 1 2 3 4 5 6 7 8 >")
        stamps, seen_before = [], 0
        while True:
            line = rx.line()
            if b" 110 " in line:
                break
            seen_before += 1
            stamps.append(float(line.split()[3]))
        # the flooder keeps TX_QUEUE_FRAMES queued in the broker: the ECU's frame waits at most for the one
        # on the wire plus what was delivered before it was submitted, never for the whole flood
        assert seen_before < n - 10 * TX_QUEUE_FRAMES
        rest = 0
        while rest < n - 1 - seen_before:
            line = rx.line()
            stamps.append(float(line.split()[3]))
            rest += 1
        spacing = frame_bits(Frame(0x7DF, False, bytes(8))) / bitrate
        assert stamps[-1] - stamps[0] >= 0.99 * spacing * (len(stamps) - 1)  # never faster than the bus
        assert broker.stats["dropped"] == 0


def test_sender_held_back_by_the_bus_keeps_bounded_input() -> None:
    with Broker(port=0, bitrate=125_000) as broker:
        rx, flood = Raw(broker).raw_mode(), Raw(broker).raw_mode()
        flood.sock.setblocking(False)
        chunk, lines = b"< send 7FF 8 1 2 3 4 5 6 7 8 >" * 2000, 0
        while lines < 300:  # the flooder offers far more than the bus carries meanwhile
            with contextlib.suppress(BlockingIOError):
                flood.sock.send(chunk)
            rx.line()
            lines += 1
        (fc,) = [c for c in broker._clients.values() if c.peer == "{}:{}".format(*flood.sock.getsockname())]
        assert len(fc.inbuf) <= (1 << 16) + MAX_COMMAND_BYTES  # TCP holds the rest: back-pressure, not memory


def test_python_can_pair_unaffected_by_a_crowd_of_hostile_clients() -> None:
    with Broker(
        port=0, memory_budget_bytes=1 << 20, handshake_timeout_s=0.5, client_sndbuf_bytes=SMALL_SNDBUF
    ) as broker:
        a, b = open_bus(broker.url()), open_bus(broker.url())
        crowd = [Raw(broker, rcvbuf=4096).raw_mode() for _ in range(30)]  # never read
        stallers = [Raw(broker) for _ in range(5)]  # never open a bus
        junk = Raw(broker).raw_mode()
        try:
            for i in range(3000):
                junk.sock.sendall(b"<><send 1 9 >< send 7E0 8 2 10 3 0 0 0 0 0 >")
                a.send(can.Message(arbitration_id=0x100, data=i.to_bytes(4, "little"), is_extended_id=False))
                got = b.recv(5)
                while got is not None and got.arbitration_id != 0x100:
                    got = b.recv(5)
                assert got is not None and int.from_bytes(got.data, "little") == i
            assert wait_for(lambda: broker.stats["handshake_timeouts"] == 5)
            assert broker.stats["peak_queued_bytes"] <= (1 << 20) + 64
        finally:
            a.shutdown()
            b.shutdown()
            for x in (*crowd, *stallers, junk):
                x.close()
