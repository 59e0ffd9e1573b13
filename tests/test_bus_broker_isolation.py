"""One client's trouble stays its own: no exception from a client's command, frame, timer or socket ends the broker.

* The named case: ``isotpconf`` with TX == RX (can-isotp's ValueError) is answered
  ``< error isotpconf: ... >`` and the client may try again.
* The class: a mode that raises (a deliberately broken mode in the mode table,
  :class:`FaultyMode`) in its command, its frame path, its deadline or its timer
  ends that client alone: ``< error internal error >``, closed, ``client_faults``
  counted; the sender of the frame and every other client are served as before.
* Churn: clients that reset while a burst is delivered under a 1 MiB budget (the
  shedding's write finds them gone and drops them in the middle of the delivery).

The random command sequences in every mode are ``test_bus_broker_stateful.py``.
"""

from __future__ import annotations

import re
import socket
import struct
from typing import ClassVar

import pytest
from support import Raw, wait_until

from bus import broker_modes
from bus.broker import Broker
from bus.broker_core import Action, Client, Delivery, Mode, Wire
from bus.broker_session import INTERNAL_ERROR

SMALL_SNDBUF = 4096  #: the broker's own queues, not the kernel's buffers, hold a non-reader's backlog
WITNESS_ID = 0x7AB


def raw_client(broker: Broker, rcvbuf: int | None = None) -> Raw:
    """A raw client of can0 whose frames flow from now on (frames before its echo reply are skipped)."""
    raw = Raw(broker, rcvbuf=rcvbuf).opened()
    raw.cmd(b"< rawmode >", b"< ok >")
    raw.sock.sendall(b"< echo >")
    raw.read_until(b"< echo >")
    return raw


def reset(raw: Raw) -> None:
    """Close with an RST (SO_LINGER 0), as a crashed peer does."""
    raw.sock.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
    raw.close()


def served(broker: Broker, tag: int) -> bool:
    """A fresh raw pair on can0 exchanges one frame (the broker is alive and serves newcomers)."""
    try:
        rx, tx = raw_client(broker), raw_client(broker)
    except OSError:
        return False
    try:
        tx.sock.sendall(b"< send %03X 2 %02X %02X >" % (WITNESS_ID, tag >> 8 & 0xFF, tag & 0xFF))
        want = b" %02X%02X >" % (tag >> 8 & 0xFF, tag & 0xFF)
        while True:
            line = rx.read_until(b">", timeout=10)
            if line.startswith(b"< frame %03X " % WITNESS_ID) and line.endswith(want):
                return True
    except OSError:
        return False
    finally:
        rx.close()
        tx.close()


def test_isotpconf_with_tx_equal_to_rx_is_answered_and_the_client_may_try_again(broker: Broker) -> None:
    rx = raw_client(broker)
    c = Raw(broker).opened()
    c.cmd(b"< isotpmode >", b"< ok >")
    c.sock.sendall(b"< isotpconf 7E0 7E0 0 0 0 >")
    assert re.fullmatch(rb"< error isotpconf: [ -=?-~]+ >", c.line()), c.buf  # can-isotp's reason, no < or >
    c.sock.sendall(b"< isotpconf 7E0 7E8 0 0 0 >< sendpdu 0102 >")  # still unconfigured: this one takes
    line = rx.line()
    while b" 7E0 " not in line:
        line = rx.line()
    assert re.fullmatch(rb"< frame 7E0 \d+\.\d{6} 020102 >", line), line  # a single frame of the new channel
    assert broker.stats["bad_commands"] == 1 and broker.stats["client_faults"] == 0
    assert broker.running and served(broker, 3)
    c.close()
    rx.close()


class FaultyMode(Mode):
    """A mode with bugs on demand: ``< boom >`` raises in its command, ``< later >`` in its timer, ``< when >`` in
    its deadline; a frame of id 0x666 raises in its frame path. Everything else is an unknown command."""

    name: ClassVar[str] = "faulty"
    timed: ClassVar[bool] = True

    def __init__(self) -> None:
        self.due: float | None = None
        self.deadline_raises = False

    def command(self, c: Client, cmd: bytes, args: list[bytes], now: float) -> Action | None:
        if cmd == b"boom":
            raise RuntimeError("a bug in a command")
        if cmd == b"later":
            self.due = now
            return Action()
        if cmd == b"when":
            self.deadline_raises = True
            return Action()
        return None

    def on_frame(self, c: Client, d: Delivery, now: float, wire: Wire) -> None:
        if d.frame.can_id == 0x666:
            raise ZeroDivisionError("a bug in the frame path")

    def deadline(self) -> float | None:
        if self.deadline_raises:
            raise KeyError("a bug in a deadline")
        return self.due

    def run(self, c: Client, now: float, wire: Wire) -> None:
        raise IndexError("a bug in a timer")


@pytest.fixture
def faulty_mode(monkeypatch: pytest.MonkeyPatch) -> None:
    """``< faultymode >`` switches a client to :class:`FaultyMode`."""
    monkeypatch.setitem(broker_modes.MODE_COMMANDS, b"faultymode", FaultyMode)


def faulty_client(broker: Broker) -> Raw:
    c = Raw(broker).opened()
    c.cmd(b"< faultymode >", b"< ok >")
    return c


@pytest.mark.usefixtures("faulty_mode")
@pytest.mark.parametrize("trigger", [b"< boom >", b"< later >", b"< when >"])
def test_a_mode_that_raises_ends_that_client_alone(broker: Broker, trigger: bytes) -> None:
    rx, tx = raw_client(broker), raw_client(broker)
    bystander = faulty_client(broker)  # the same mode, untouched by the other's bug
    c = faulty_client(broker)
    c.sock.sendall(trigger + b"< echo >")
    assert c.closed()
    # told, then closed; its echo is answered only if it came before the bug (a timer's, a deadline's)
    told = (INTERNAL_ERROR,) if trigger == b"< boom >" else (INTERNAL_ERROR, b"< echo >" + INTERNAL_ERROR)
    assert c.buf in told, c.buf
    assert broker.stats["client_faults"] == 1 and broker.running
    bystander.cmd(b"< echo >", b"< echo >")
    tx.sock.sendall(b"< send 7AB 1 42 >")
    assert rx.line().endswith(b" 42 >")
    wait_until(lambda: broker.client_count == 3, 10, "the faulty client to be gone")
    for x in (rx, tx, bystander):
        x.close()


@pytest.mark.usefixtures("faulty_mode")
def test_a_recipient_that_raises_on_a_frame_ends_alone_the_sender_and_the_others_are_served(broker: Broker) -> None:
    receivers = [raw_client(broker) for _ in range(3)]
    faulty = [faulty_client(broker) for _ in range(3)]  # in the channel's set among the others
    tx = raw_client(broker)
    tx.sock.sendall(b"< send 666 1 01 >< send 123 1 02 >")
    for raw in receivers:  # the frame that raised reached everyone else, and the next one too
        first, second = raw.line(), raw.line()
        assert first.startswith(b"< frame 666 ") and first.endswith(b" 01 >"), first
        assert second.startswith(b"< frame 123 ") and second.endswith(b" 02 >"), second
    for raw in faulty:
        assert raw.closed() and raw.buf == INTERNAL_ERROR
    tx.cmd(b"< echo >", b"< echo >")  # the sender is untouched
    assert broker.stats["client_faults"] == 3 and broker.running
    for x in (*receivers, tx):
        x.close()


def test_churning_clients_under_a_1_mib_budget_do_not_crash_the_delivery() -> None:
    """Fresh clients that reset while a burst is delivered: the burst overflows the budget, the shedding
    writes to every client with new output, the reset ones fail that write and are dropped mid-delivery."""
    with Broker(port=0, memory_budget_bytes=1 << 20, client_sndbuf_bytes=SMALL_SNDBUF) as broker:
        flooder = Raw(broker).raw_mode()
        burst = b"".join(b"< send 123 8 %x 1 2 3 4 5 6 7 >" % (i & 0xFF) for i in range(1900))  # one recv()
        for _ in range(5):
            fresh = [Raw(broker, rcvbuf=4096).raw_mode() for _ in range(16)]  # 16 x 1900 lines > 1 MiB
            flooder.sock.sendall(burst)
            for raw in fresh[::2]:
                reset(raw)  # while the broker delivers the burst
            if not broker.running:
                break
            assert served(broker, 1)
            for raw in fresh[1::2]:
                raw.close()
        assert broker.running, "the broker's loop ended"
        assert served(broker, 2)
        flooder.close()
