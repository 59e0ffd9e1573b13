"""Random command sequences from one hostile client never end the broker nor cost another client its service.

A hypothesis state machine drives one attacker connection against a live broker
(in this process, on a loopback port, one per example): well-formed and malformed
commands of every mode (NO_BUS, raw, BCM, control, ISO-TP), mode switches,
garbage bytes, oversized tokens, partial commands, half-closed and reset sockets,
reconnections. After every step the broker's thread is alive and a frame sent by
one bystander (a BCM client) reaches another (a raw client) -- its data chosen to
look like ISO-TP frames, so an attacker's ISO-TP channel listening on that id is
fed them too. Bounded: a few dozen examples of a few dozen steps.
"""

from __future__ import annotations

import contextlib
import socket
import struct

from hypothesis import HealthCheck, settings
from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, initialize, invariant, precondition, rule
from support import Raw

from bus.broker import Broker
from bus.broker_protocol import MAX_COMMAND_BYTES

WITNESS_ID = 0x7AB
#: first data bytes of the witness frames: ISO-TP single, first, consecutive, flow-control PCIs and junk
WITNESS_PCI = (0x02, 0x10, 0x21, 0x30, 0x00, 0xF0, 0x31, 0x07)
MODES = (b"rawmode", b"bcmmode", b"controlmode", b"isotpmode")

# --- tokens ----------------------------------------------------------------------------------
GOOD_IDS = (b"7E0", b"7E8", b"7AB", b"123", b"000", b"7FF", b"1FFFFFFF", b"12345678")
IDS = st.sampled_from((*GOOD_IDS, b"800", b"20000000", b"0x12", b"-1", b"7e0", b"G00"))
HEX_BYTE = st.integers(0, 255).map(lambda b: b"%02X" % b)
NUMBER = st.sampled_from((b"0", b"1", b"5", b"8", b"9", b"15", b"16", b"999", b"4294967296", b"+1", b"-1", b"1e3"))
USEC = st.sampled_from((b"0", b"5000", b"20000", b"100000", b"999999"))
ODD = st.sampled_from((b"", b"<", b"\x00", b"\xff\xfe", b"\xe2\x82\xac", b"nan", b"x" * 300))
WORDS = st.sampled_from(
    (
        b"send",
        b"senderror",
        b"add",
        b"update",
        b"delete",
        b"subscribe",
        b"unsubscribe",
        b"filter",
        b"muxfilter",
        b"statistics",
        b"isotpconf",
        b"sendpdu",
        b"echo",
        b"open",
        b"can0",
        *MODES,
        b"frame",
        b"error",
    )
)
TOKEN = st.one_of(IDS, HEX_BYTE, NUMBER, ODD, WORDS, st.binary(min_size=1, max_size=12).filter(lambda t: b">" not in t))


@st.composite
def frame_args(draw: st.DrawFn) -> list[bytes]:
    """``ID DLC b0 ..``: well-formed, or with the DLC and the byte count disagreeing."""
    data = draw(st.lists(HEX_BYTE, max_size=8))
    dlc = draw(st.sampled_from((len(data), len(data), len(data) + 1, 9, 12)))
    return [draw(st.sampled_from(GOOD_IDS)), b"%d" % dlc, *data]


@st.composite
def mode_command(draw: st.DrawFn) -> bytes:
    """One command of some mode, mostly well-formed (the interesting ones reach the modes' depths)."""
    kind = draw(st.sampled_from(("send", "senderror", "add", "update", "rx", "delete", "statistics", "isotp", "pdu")))
    if kind == "send":
        args = [b"send", *draw(frame_args())]
    elif kind == "senderror":
        args = [b"senderror", draw(st.sampled_from((b"1", b"4", b"1FFFFFFF", b"FFFFFFFF")))]
    elif kind == "add":
        args = [b"add", draw(st.sampled_from((b"0", b"1"))), draw(USEC), *draw(frame_args())]
    elif kind == "update":
        args = [b"update", *draw(frame_args())]
    elif kind == "rx":
        word = draw(st.sampled_from((b"subscribe", b"filter")))
        tail = [draw(IDS)] if word == b"subscribe" else draw(frame_args())
        args = [word, b"0", draw(USEC), *tail]
    elif kind == "delete":
        args = [draw(st.sampled_from((b"delete", b"unsubscribe"))), draw(IDS)]
    elif kind == "statistics":
        args = [b"statistics", draw(st.sampled_from((b"0", b"10", b"100", b"1000")))]
    elif kind == "isotp":
        ids = st.sampled_from((b"7E0", b"7E8", b"7AB", b"12345678"))
        flags = st.sampled_from((b"0", b"4", b"2", b"200", b"80", b"1", b"8", b"FFF", b"204"))
        stmin = st.sampled_from((b"0", b"7F", b"F1", b"FF", b"80"))
        extra = draw(st.lists(HEX_BYTE, max_size=6))
        args = [b"isotpconf", draw(ids), draw(ids), draw(flags), draw(NUMBER), draw(stmin), *extra]
    else:
        data = draw(st.binary(max_size=draw(st.sampled_from((7, 40, 200)))))
        args = [b"sendpdu", data.hex().upper().encode() + draw(st.sampled_from((b"", b"", b"0", b"ZZ")))]
    return b"< " + b" ".join(args) + b" >"


class BrokerUnderAttack(RuleBasedStateMachine):
    """One attacker connection; two bystanders that must keep talking."""

    def __init__(self) -> None:
        super().__init__()
        self.broker = Broker("127.0.0.1", 0).start()
        self.rx = Raw(self.broker).raw_mode()  # gets every frame of can0 (the attacker's too), skips them
        self.tx = Raw(self.broker).opened()  # BCM: it sends, and receives nothing it did not subscribe to
        self.witnesses = 0
        self.attacker: socket.socket | None = None

    # --- the attacker's socket -------------------------------------------------------------
    def _send(self, data: bytes) -> None:
        if self.attacker is None:
            return
        try:
            self.attacker.sendall(data)
        except OSError:  # the broker closed it (a refusal, a too-long command): legitimate
            self._forget()
            return
        self._drain()

    def _drain(self) -> None:
        """Read what the broker sent the attacker (else its replies pile up and it is paused, testing less)."""
        assert self.attacker is not None
        try:
            while self.attacker.recv(1 << 16):
                pass
            self._forget()  # EOF: the broker closed it
        except (BlockingIOError, InterruptedError):
            pass
        except OSError:
            self._forget()

    def _forget(self) -> None:
        if self.attacker is not None:
            self.attacker.close()
            self.attacker = None

    @initialize(mode=st.sampled_from((None, *MODES)))
    def connect(self, mode: bytes | None) -> None:
        self.reconnect(mode)

    @rule(mode=st.sampled_from((None, *MODES)))
    def reconnect(self, mode: bytes | None) -> None:
        """A new attacker connection (the old one closed), opened on can0 in ``mode`` (None: just connected)."""
        self._forget()
        self.attacker = socket.create_connection(self.broker.address, timeout=5)
        self.attacker.setblocking(False)
        if mode is not None:
            self._send(b"< open can0 >< " + mode + b" >")

    # --- what it sends ---------------------------------------------------------------------
    @precondition(lambda self: self.attacker is not None)
    @rule(command=mode_command())
    def well_formed(self, command: bytes) -> None:
        self._send(command)

    @precondition(lambda self: self.attacker is not None)
    @rule(word=WORDS, args=st.lists(TOKEN, max_size=12))
    def any_tokens(self, word: bytes, args: list[bytes]) -> None:
        self._send(b"< " + b" ".join([word, *args]) + b" >")

    @precondition(lambda self: self.attacker is not None)
    @rule(mode=st.sampled_from(MODES))
    def switch_mode(self, mode: bytes) -> None:
        self._send(b"< " + mode + b" >")

    @precondition(lambda self: self.attacker is not None)
    @rule(name=st.sampled_from((b"can0", b"can1", b"x" * 17, b"", b"can0 B 500000", b"can0 C")))
    def open_bus(self, name: bytes) -> None:
        self._send(b"< open " + name + b" >" if not name.startswith(b"can0 ") else b"< " + name + b" >")

    @precondition(lambda self: self.attacker is not None)
    @rule(data=st.binary(max_size=300))
    def garbage(self, data: bytes) -> None:
        self._send(data)

    @precondition(lambda self: self.attacker is not None)
    @rule(size=st.sampled_from((MAX_COMMAND_BYTES - 20, MAX_COMMAND_BYTES + 50)), word=WORDS)
    def oversized_token(self, size: int, word: bytes) -> None:
        self._send(b"< " + word + b" " + b"1" * size + b" >")

    @precondition(lambda self: self.attacker is not None)
    @rule(prefix=st.sampled_from((b"< send 123", b"< isotpconf 7E0", b"<", b"< sendpdu 0102")))
    def partial(self, prefix: bytes) -> None:
        self._send(prefix)

    @precondition(lambda self: self.attacker is not None)
    @rule(how=st.sampled_from((socket.SHUT_WR, socket.SHUT_RD, socket.SHUT_RDWR)))
    def half_close(self, how: int) -> None:
        assert self.attacker is not None
        with contextlib.suppress(OSError):
            self.attacker.shutdown(how)
        if how != socket.SHUT_RD:
            self._forget()

    @precondition(lambda self: self.attacker is not None)
    @rule()
    def reset(self) -> None:
        assert self.attacker is not None
        self.attacker.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
        self._forget()

    # --- what must hold after every step ------------------------------------------------------
    @invariant()
    def others_are_served(self) -> None:
        assert self.broker.running, "the broker's loop ended"
        k = self.witnesses = self.witnesses + 1
        data = bytes((WITNESS_PCI[k % len(WITNESS_PCI)], k >> 8 & 0xFF, k & 0xFF, 0xAA, 0x55, 0, 1, 2))
        self.tx.sock.sendall(b"< send %03X 8 " % WITNESS_ID + b" ".join(b"%X" % b for b in data) + b" >")
        want = b" %s >" % data.hex().upper().encode()
        line = self.rx.line(timeout=20)
        while not (line.startswith(b"< frame %03X " % WITNESS_ID) and line.endswith(want)):
            line = self.rx.line(timeout=20)

    def teardown(self) -> None:
        self._forget()
        running = self.broker.running
        self.rx.close()
        self.tx.close()
        self.broker.stop()
        assert running, "the broker's loop ended"


BrokerUnderAttack.TestCase.settings = settings(
    max_examples=30,
    stateful_step_count=25,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much],
)
test_one_hostile_client_never_ends_the_broker_nor_touches_another = BrokerUnderAttack.TestCase
