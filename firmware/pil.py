"""Processor in the loop: the C control step on the emulated Cortex-M4 as the ECU's control step, and the bridge.

:class:`QemuControlStep` is a :class:`firmware_model.control.ControlStep` whose every step runs on
the emulated board (:class:`firmware.board.QemuBoard`): the ECU (state machine, E2E, UDS) sends
the cycle's sensor words over python-can's ``slcan`` to the board and waits for its motor words
(:mod:`firmware.pil_protocol`; the board's ``control`` application, for the PIL benchmark and the
tests). The board is started
with the step and stopped at :meth:`QemuControlStep.close` or at the interpreter's exit (and dies
with its parent in any case). A board that stops answering or whose QEMU exited raises
:class:`firmware.board.BoardLostError` (exit 3); the ECU node treats it as the loop lost.

:class:`SlcanBridge` copies frames both ways between the board's slcan bus and any other python-can
bus (a bus spec's: the broker, virtual, SocketCAN), so tools on that bus talk to the board directly;
:func:`serve_bus` is the whole ECU (``c/mps2_an386/ecu_app.c``: rfw_ecu + the UDS server) on a bus that
way -- ``rover firmware run --impl qemu`` and the bench's firmware process with ``--firmware-impl qemu``.
"""

from __future__ import annotations

import atexit
import contextlib
import threading
import time
from collections.abc import Callable

import can

from firmware import pil_protocol
from firmware.board import BoardFlash, BoardLostError, QemuBoard
from firmware.slcan_bus import send_frames
from firmware_model.perceptron import SensorWords

#: how long a step or an activation waits for the board's answer (generous: a loaded 2-core box)
ANSWER_TIMEOUT_S = 5.0
BRIDGE_POLL_S = 0.1
BRIDGE_BATCH = 16  #: frames the bridge copies in one write at most


class QemuControlStep:
    """The control step on the emulated board (see the module docstring)."""

    name = "qemu"

    def __init__(self, board: QemuBoard | None = None, answer_timeout_s: float = ANSWER_TIMEOUT_S) -> None:
        self.board = board if board is not None else QemuBoard(app="control")  # CBuildError (exit 2)
        if self.board.bus is None:
            self.board.open()
        self.answer_timeout_s = answer_timeout_s
        self._sequence = 0
        self._active = False
        atexit.register(self.close)

    @property
    def bus(self) -> can.BusABC:
        if self.board.bus is None:
            raise BoardLostError("the emulated board is closed")
        return self.board.bus

    def _exchange(self, frames: list[can.Message], want: str) -> can.Message:
        """Send ``frames``, return the first answer that ``pil_protocol.is_<want>`` accepts."""
        accept = pil_protocol.is_motor if want == "motor" else pil_protocol.is_genome_ack
        try:
            send_frames(self.bus, frames)
            while True:
                reply = self.bus.recv(self.answer_timeout_s)
                if reply is None:
                    raise BoardLostError(self.board.why_lost() + f" (no {want} answer in {self.answer_timeout_s} s)")
                if accept(reply):
                    return reply
        except (can.CanError, OSError) as exc:
            raise BoardLostError(f"{self.board.why_lost()} ({exc})") from exc

    def activate(self, genome_q14: tuple[int, ...]) -> None:
        genes, _thr = pil_protocol.unpack_genome_ack(
            self._exchange(pil_protocol.genome_frames(genome_q14), "genome_ack")
        )
        if genes != len(genome_q14):
            raise BoardLostError(f"the emulated board took {genes} of {len(genome_q14)} genes")
        self._active = True

    def step(self, words: SensorWords) -> tuple[int, int]:
        if not self._active:
            raise RuntimeError("no genome activated")
        speed, steer, seq = pil_protocol.unpack_motor(self._exchange(pil_protocol.words_frames(words), "motor"))
        if seq != self._sequence:
            raise BoardLostError(f"the emulated board answered step {seq}, expected {self._sequence}")
        self._sequence = (self._sequence + 1) & 0xFF
        return speed, steer

    def check_alive(self) -> None:
        """BoardLostError when QEMU has exited (the ECU node polls it while it waits)."""
        if not self.board.alive:
            raise BoardLostError(self.board.why_lost())

    def close(self) -> None:
        self.board.close()


class SlcanBridge:
    """Frames both ways between the board's slcan bus and ``other`` (each direction one thread);
    ``lost`` is set (and ``error`` says why) when either side fails, e.g. QEMU exited."""

    def __init__(self, board: QemuBoard, other: can.BusABC) -> None:
        if board.bus is None:
            raise BoardLostError("the emulated board is closed")
        self.board, self.slcan, self.other = board, board.bus, other
        self.stats = {"to_board": 0, "from_board": 0}
        self.lost = threading.Event()
        self.error: str | None = None
        self._stop = threading.Event()
        self._threads = [
            threading.Thread(target=self._copy, args=(self.other, self.slcan, "to_board"), daemon=True),
            threading.Thread(target=self._copy, args=(self.slcan, self.other, "from_board"), daemon=True),
        ]

    def start(self) -> SlcanBridge:
        for t in self._threads:
            t.start()
        return self

    def _copy(self, src: can.BusABC, dst: can.BusABC, counter: str) -> None:
        try:
            while not self._stop.is_set():
                msg = src.recv(BRIDGE_POLL_S)
                if msg is None:
                    if not self.board.alive:
                        raise BoardLostError(self.board.why_lost())
                    continue
                batch = [msg]
                while len(batch) < BRIDGE_BATCH and (more := src.recv(0)) is not None:
                    batch.append(more)  # what already arrived (a cycle's sensor frames) goes out in one write
                out = [m for m in batch if self._forward(m, counter)]
                if out:
                    send_frames(dst, out)
                    self.stats[counter] += len(out)
        except (can.CanError, OSError, BoardLostError) as exc:
            if not self._stop.is_set():
                why = self.board.why_lost()
                self.error = why if not self.board.alive else f"bridge: {exc} ({why})"
                self.lost.set()

    def _forward(self, msg: can.Message, counter: str) -> bool:
        """Whether ``msg`` crosses the bridge; a board's FLASH_SAVED is acted on here instead."""
        if counter == "from_board" and pil_protocol.is_flash_saved(msg):
            self.board.sync_flash()  # the board wrote its flash: into the flash file
            return False
        # board-service frames stay on the link (a node on the bus cannot reach them)
        return not (msg.is_error_frame or (counter == "to_board" and self._is_board_service(msg)))

    @staticmethod
    def _is_board_service(msg: can.Message) -> bool:
        return not msg.is_extended_id and msg.arbitration_id in pil_protocol.board_service_ids()

    def stop(self) -> None:
        self._stop.set()
        for t in self._threads:
            t.join(timeout=2.0)

    def wait_lost(self, poll_s: float = 0.5) -> None:
        """Block while the bridge runs; BoardLostError when a side failed (Ctrl-C: KeyboardInterrupt)."""
        while not self.lost.wait(poll_s):
            pass
        raise BoardLostError(self.error or "the bridge stopped")

    def __enter__(self) -> SlcanBridge:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        with contextlib.suppress(Exception):
            self.stop()


def board_report(board: QemuBoard, timeout_s: float = ANSWER_TIMEOUT_S) -> dict[str, object]:
    """The whole-ECU board's state, fault counters and node counters (the STATS frames of ``rfw_pil.h``), asked
    on the link while no bridge runs: {"state", "faults", "stats"} as the Python firmware job reports them;
    BoardLostError when the board does not answer."""
    from firmware_model.ecu import EcuState

    bus = board.bus
    if bus is None or not board.alive:
        raise BoardLostError(board.why_lost())
    got: dict[int, bytes] = {}
    try:
        bus.send(pil_protocol.stats_request())
        deadline = time.monotonic() + timeout_s
        while len(got) < pil_protocol.header_constants()["STATS_FRAMES"]:
            msg = bus.recv(max(0.0, deadline - time.monotonic()))
            if msg is None:
                raise BoardLostError(f"{board.why_lost()} (no STATS answer in {timeout_s} s)")
            k = pil_protocol.stats_frame_index(msg)
            if k is not None:
                got[k] = bytes(msg.data)
    except (can.CanError, OSError) as exc:
        raise BoardLostError(f"{board.why_lost()} ({exc})") from exc
    state, faults, stats = pil_protocol.unpack_stats(got)
    return {"state": EcuState(state).name, "faults": faults, "stats": stats}


def serve_bus(
    bus: can.BusABC, on_up: Callable[[QemuBoard], None] | None = None, flash: BoardFlash | None = None
) -> dict[str, object]:
    """The whole ECU on the emulated board, bridged to ``bus`` until QEMU or the bus fails (BoardLostError,
    exit 3) or Ctrl-C / SIGTERM (KeyboardInterrupt: then the board's report is returned, :func:`board_report`,
    with the bridge's counters under "bridge"); QEMU is stopped on every way out. ``on_up`` is told the board
    once the bridge runs; ``flash`` keeps the board's flash (None: an erased flash, forgotten at the end)."""
    with QemuBoard(app="ecu", flash=flash) as board:
        bridge = SlcanBridge(board, bus).start()
        if on_up is not None:
            on_up(board)
        try:
            bridge.wait_lost()  # BoardLostError
        except KeyboardInterrupt:
            pass
        finally:
            bridge.stop()
        report = board_report(board)
        report["bridge"] = dict(bridge.stats)
        return report


__all__ = ["ANSWER_TIMEOUT_S", "QemuControlStep", "SlcanBridge", "board_report", "serve_bus"]
