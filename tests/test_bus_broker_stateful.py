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
from hypothesis.stateful import RuleBasedStateMachine, initialize, invariant, rule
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


def command(*tokens: bytes) -> bytes:
    return b"< " + b" ".join(tokens) + b" >"


@st.composite
def raw_command(draw: st.DrawFn) -> bytes:
    """RAW (and BCM) mode: ``send``, ``senderror``."""
    if draw(st.booleans()):
        return command(b"send", *draw(frame_args()))
    return command(b"senderror", draw(st.sampled_from((b"1", b"4", b"1FFFFFFF", b"FFFFFFFF"))))


@st.composite
def bcm_command(draw: st.DrawFn) -> bytes:
    """BCM mode: cyclic jobs, updates, subscriptions, content filters, deletions."""
    kind = draw(st.sampled_from((b"add", b"update", b"subscribe", b"filter", b"delete", b"unsubscribe")))
    if kind == b"add":
        return command(kind, draw(st.sampled_from((b"0", b"1"))), draw(USEC), *draw(frame_args()))
    if kind == b"update":
        return command(kind, *draw(frame_args()))
    if kind == b"subscribe":
        return command(kind, b"0", draw(USEC), draw(IDS))
    if kind == b"filter":
        return command(kind, b"0", draw(USEC), *draw(frame_args()))
    return command(kind, draw(IDS))


#: isotpconf flags and how many parameters each needs (upstream's rule), and a few that do not fit
ISOTP_FLAGS = ((b"0", 5), (b"1", 5), (b"80", 5), (b"4", 7), (b"8", 8), (b"2", 9), (b"200", 10), (b"FFF", 10))


@st.composite
def isotp_conf(draw: st.DrawFn) -> bytes:
    """ISO-TP mode's ``isotpconf``: mostly a parameter set upstream takes (TX == RX among them), some that are not."""
    ids = st.sampled_from((b"7E0", b"7AB"))  #: TX == RX half the time
    flags, need = draw(st.sampled_from(ISOTP_FLAGS))
    count = need - 5 + draw(st.sampled_from((0, 0, 0, -1, 1)))
    bs = draw(st.sampled_from((b"0", b"1", b"8", b"15", b"16", b"1000")))
    stmin = draw(st.sampled_from((b"0", b"7F", b"F1", b"FF", b"80")))
    return command(
        b"isotpconf",
        draw(ids),
        draw(ids),
        flags,
        bs,
        stmin,
        *draw(st.lists(HEX_BYTE, min_size=max(0, count), max_size=max(0, count))),
    )


@st.composite
def isotp_pdu(draw: st.DrawFn) -> bytes:
    """ISO-TP mode's ``sendpdu``: single and multi-frame PDUs, and broken hex."""
    data = draw(st.binary(max_size=draw(st.sampled_from((7, 40, 200)))))
    return command(b"sendpdu", data.hex().upper().encode() + draw(st.sampled_from((b"", b"", b"0", b"ZZ"))))


class BrokerUnderAttack(RuleBasedStateMachine):
    """One attacker connection; two bystanders that must keep talking."""

    def __init__(self) -> None:
        super().__init__()
        self.broker = Broker("127.0.0.1", 0).start()
        self.rx = Raw(self.broker).raw_mode()  # gets every frame of can0 (the attacker's too), skips them
        self.tx = Raw(self.broker).opened()  # BCM: it sends, and receives nothing it did not subscribe to
        self.witnesses = 0
        self.attacker: socket.socket | None = None
        self.mode: bytes | None = None  #: the mode its last connection was opened in

    # --- the attacker's socket -------------------------------------------------------------
    def _send(self, data: bytes) -> None:
        if self.attacker is None:  # the broker closed it, or the attacker did: it comes back, as it was opened
            self.reconnect(self.mode)
        assert self.attacker is not None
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
        self.mode = mode
        self.attacker = socket.create_connection(self.broker.address, timeout=5)
        self.attacker.setblocking(False)
        if mode is not None:
            self._send(b"< open can0 >< " + mode + b" >")

    # --- what it sends ---------------------------------------------------------------------
    @rule(line=raw_command())
    def raw(self, line: bytes) -> None:
        self._send(line)

    @rule(line=bcm_command())
    def bcm(self, line: bytes) -> None:
        self._send(line)

    @rule(interval=st.sampled_from((b"0", b"10", b"100", b"1000", b"x")))
    def control(self, interval: bytes) -> None:
        self._send(command(b"statistics", interval))

    @rule(line=isotp_conf())
    def isotp_configure(self, line: bytes) -> None:
        self._send(line)

    @rule(line=isotp_pdu())
    def isotp_send(self, line: bytes) -> None:
        self._send(line)

    @rule(conf=isotp_conf(), pdus=st.lists(isotp_pdu(), max_size=3))
    def isotp_session(self, conf: bytes, pdus: list[bytes]) -> None:
        """A fresh ISO-TP client: configured at once, then PDUs (the other rules reach ISO-TP mode less often)."""
        self.reconnect(b"isotpmode")
        for line in (conf, *pdus):
            self._send(line)

    @rule(lines=st.lists(bcm_command(), min_size=1, max_size=4))
    def bcm_session(self, lines: list[bytes]) -> None:
        """A fresh BCM client with a few jobs."""
        self.reconnect(b"bcmmode")
        for line in lines:
            self._send(line)

    @rule(word=WORDS, args=st.lists(TOKEN, max_size=12))
    def any_tokens(self, word: bytes, args: list[bytes]) -> None:
        self._send(command(word, *args))

    @rule(mode=st.sampled_from(MODES))
    def switch_mode(self, mode: bytes) -> None:
        self._send(b"< " + mode + b" >")

    @rule(name=st.sampled_from((b"can0", b"can1", b"x" * 17, b"", b"can0 B 500000", b"can0 C")))
    def open_bus(self, name: bytes) -> None:
        self._send(b"< open " + name + b" >" if not name.startswith(b"can0 ") else b"< " + name + b" >")

    @rule(data=st.binary(max_size=300))
    def garbage(self, data: bytes) -> None:
        self._send(data)

    @rule(size=st.sampled_from((MAX_COMMAND_BYTES - 20, MAX_COMMAND_BYTES + 50)), word=WORDS)
    def oversized_token(self, size: int, word: bytes) -> None:
        self._send(b"< " + word + b" " + b"1" * size + b" >")

    @rule(prefix=st.sampled_from((b"< send 123", b"< isotpconf 7E0", b"<", b"< sendpdu 0102")))
    def partial(self, prefix: bytes) -> None:
        self._send(prefix)

    @rule(how=st.sampled_from((socket.SHUT_WR, socket.SHUT_RD, socket.SHUT_RDWR)))
    def half_close(self, how: int) -> None:
        if self.attacker is None:
            return
        with contextlib.suppress(OSError):
            self.attacker.shutdown(how)
        if how != socket.SHUT_RD:
            self._forget()

    @rule()
    def reset(self) -> None:
        if self.attacker is None:
            return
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
    max_examples=40,
    stateful_step_count=30,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much],
)
test_one_hostile_client_never_ends_the_broker_nor_touches_another = BrokerUnderAttack.TestCase
