"""``rover trace replay`` is not misled (issue 23, point 10): the genome is the last download the ECU *accepted*
(a download refused at activation, ``7F 31 22``, or refused while locked, ``7F 34 33``, never is), and a trace of
a disturbed run -- forged frames with a bad CRC or a repeated alive counter -- is reported as disturbed with the
finding named (exit 1; exit 0 with ``--allow-faults``), while a clean ``rover hil --trace`` run replays OK."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import can
import numpy as np
import pytest
import udsoncan
from support import WORDS, free_port
from udsoncan.exceptions import NegativeResponseException

from bus import dbc
from bus.e2e import E2ESender
from bus.messages import encode_sensor_frames
from bus.trace import read_trace, record
from firmware_model import genome
from firmware_model.ecu import Ecu
from firmware_model.spec import UDS_DOWNLOAD_ADDRESS, UDS_ROUTINE_ACTIVATE, UDS_SECURITY_LEVEL
from firmware_model.uds_server import DEFAULT_SESSION, PROGRAMMING_SESSION
from ga_host.cli.main import main
from hil.ecu_node import EcuNode
from hil.replay import replay
from hil.tester import open_client, upload_image
from hil.trace_genome import TraceGenomeError, trace_genome

ROOT = Path(__file__).resolve().parents[1]
ROVER = [sys.executable, "-m", "ga_host.cli.main"]
ACCEPTED = genome.quantize(genome.random_genes(np.random.default_rng(11)))
REFUSED_RUNNING = genome.quantize(genome.random_genes(np.random.default_rng(12)))
REFUSED_LOCKED = genome.quantize(genome.random_genes(np.random.default_rng(13)))
CYCLES = 20
REPLY_TIMEOUT_S = 20.0  #: bounded wait for one MOTOR_CMD on a loaded box


def _crc(genes_q14: np.ndarray) -> int:
    return genome.image_crc(genome.pack(genes_q14))


class _Plant:
    """Sensor sets from one E2E sender, each waited for until the ECU's MOTOR_CMD for it is on the bus."""

    def __init__(self, bus: can.BusABC, now: list[float]) -> None:
        self.bus, self.now, self.tx, self.cycle = bus, now, E2ESender(), 0
        self.motor_id = dbc.frame_id(dbc.MOTOR_FRAME)

    def step(self) -> None:
        self.now[0] += 0.1  # one cycle period on the ECU's clock: its watchdog never trips
        for msg in encode_sensor_frames(self.cycle, WORDS, self.tx):
            self.bus.send(msg)
        while True:
            msg = self.bus.recv(REPLY_TIMEOUT_S)
            assert msg is not None, f"no MOTOR_CMD for cycle {self.cycle}"
            if msg.arbitration_id == self.motor_id and dbc.codec(dbc.MOTOR_FRAME).unpack(bytes(msg.data))[2] == (
                self.cycle
            ):
                break
        self.cycle += 1


def _download(client: udsoncan.client.Client, image: bytes) -> None:
    where = udsoncan.MemoryLocation(UDS_DOWNLOAD_ADDRESS, len(image), address_format=32, memorysize_format=32)
    resp = client.request_download(where, dfi=udsoncan.DataFormatIdentifier(compression=0, encryption=0))
    block = resp.service_data.max_length - 2
    for i, offset in enumerate(range(0, len(image), block)):
        client.transfer_data((i + 1) & 0xFF, image[offset : offset + block])
    client.request_transfer_exit()


def _nrc(fn: object, *args: object) -> int:
    with pytest.raises(NegativeResponseException) as exc:
        fn(*args)  # type: ignore[operator]
    return int(exc.value.response.code)


@pytest.fixture(scope="module")
def refused_after_accepted(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A live ECU node (its clock in steps of one cycle period) on a virtual channel, recorded: ACCEPTED uploaded
    and activated; REFUSED_RUNNING downloaded but its activation refused (7F 31 22: a sensor set came first and
    the rover runs); REFUSED_LOCKED requested while locked (7F 34 33, 7F 36 33, 7F 37 33); CYCLES sets answered."""
    trace = tmp_path_factory.mktemp("refused") / "refused.log"
    now = [1000.0]
    channel = "virtual:replay-refused"
    from bus.spec import open_bus

    ecu_bus, host, plant_bus, rec_bus = (open_bus(channel) for _ in range(4))
    rec = record(rec_bus, trace)
    node = EcuNode(ecu_bus, Ecu(), clock=lambda: now[0]).start()
    try:
        assert upload_image(host, genome.pack(ACCEPTED)).ok
        plant = _Plant(plant_bus, now)  # a bus of its own: the tester's notifier reads `host`
        with open_client(host) as client:
            client.change_session(PROGRAMMING_SESSION)
            client.unlock_security_access(UDS_SECURITY_LEVEL)
            _download(client, genome.pack(REFUSED_RUNNING))
            plant.step()  # the ECU is RUNNING now
            assert _nrc(client.start_routine, UDS_ROUTINE_ACTIVATE) == 0x22
            client.change_session(DEFAULT_SESSION)  # relocks SecurityAccess
            client.change_session(PROGRAMMING_SESSION)
            image = genome.pack(REFUSED_LOCKED)
            where = udsoncan.MemoryLocation(UDS_DOWNLOAD_ADDRESS, len(image), address_format=32, memorysize_format=32)
            dfi = udsoncan.DataFormatIdentifier(compression=0, encryption=0)
            assert _nrc(client.request_download, where, dfi) == 0x33
            assert _nrc(client.transfer_data, 1, image[:32]) == 0x33
            assert _nrc(client.transfer_data, 2, image[32:64]) == 0x33
            assert _nrc(client.transfer_data, 3, image[64:96]) == 0x33
            assert _nrc(client.transfer_data, 4, image[96:]) == 0x33
            assert _nrc(client.request_transfer_exit) == 0x33
            client.change_session(DEFAULT_SESSION)
        for _ in range(CYCLES - 1):
            plant.step()
    finally:
        node.stop()
        rec.stop()
        for bus in (ecu_bus, host, plant_bus, rec_bus):
            bus.shutdown()
    return trace


def test_the_trace_genome_is_the_accepted_download(refused_after_accepted: Path) -> None:
    frames = list(read_trace(refused_after_accepted))
    found = trace_genome(frames)
    assert np.array_equal(found.genes_q14, ACCEPTED)
    assert found.consistent and found.announced_crc == _crc(ACCEPTED)
    assert found.refused[0] == "RoutineControl 0xFF01 refused: 7F 31 22 (ConditionsNotCorrect)"
    assert found.refused[-1] == "RequestTransferExit refused: 7F 37 33 (SecurityAccessDenied)"
    rep = replay(frames, found.genes_q14)
    assert rep.commands_checked == rep.matched == CYCLES and rep.mismatches == [] and rep.clean


def test_replay_without_genome_replays_the_accepted_download(refused_after_accepted: Path, capsys) -> None:
    assert main(["trace", "replay", str(refused_after_accepted)]) == 0
    captured = capsys.readouterr()
    assert f"genome: the trace's download (CRC32 {_crc(ACCEPTED):08X})" in captured.out
    assert "replay OK" in captured.out
    assert "a later download was refused (RequestTransferExit refused: 7F 37 33" in captured.err


def test_a_trace_of_refused_downloads_only_has_no_genome(refused_after_accepted: Path, capsys) -> None:
    frames = list(read_trace(refused_after_accepted))
    resp_id = dbc.diag_ids()[1]
    activated = next(
        i for i, m in enumerate(frames) if m.arbitration_id == resp_id and bytes(m.data[:4]) == b"\x04\x71\x01\xff"
    )
    with pytest.raises(TraceGenomeError, match=r"no accepted genome download .*7F 37 33"):
        trace_genome(frames[activated + 1 :])


# --- a clean `rover hil --trace` run, and the same trace with forged frames in it -------------------------------


@pytest.fixture(scope="module")
def hil_trace(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """``rover hil --trace`` over its own broker (three processes), 1 trial x 80 cycles."""
    d = tmp_path_factory.mktemp("hiltrace")
    gfile, trace = d / "g.json", d / "run.log"
    genome.save_file(gfile, genome.dequantize(ACCEPTED))
    url = f"socketcand://127.0.0.1:{free_port()}"
    argv = [*ROVER, "hil", str(gfile), "--bus", url, "--terrain", "original", "--trials", "1", "--cycles", "80"]
    r = subprocess.run(
        [*argv, "--seed", "4", "--trace", str(trace), "-q"], capture_output=True, text=True, cwd=ROOT, timeout=300
    )
    assert r.returncode == 0, r.stderr
    return trace


def _replay_cli(trace: Path, *extra: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [*ROVER, "trace", "replay", str(trace), *extra], capture_output=True, text=True, cwd=ROOT, timeout=120
    )


def test_a_clean_rover_hil_trace_replays_ok(hil_trace: Path) -> None:
    r = _replay_cli(hil_trace)
    assert r.returncode == 0, r.stderr
    assert "replay OK" in r.stdout and "disturbances" not in r.stdout
    assert r.stderr == ""


def _forge(src: Path, dst: Path, forge: dict[str, str]) -> None:
    """Copy the trace, inserting after the 10th frame of each message named in ``forge`` a forged copy:
    ``"repeat"`` (the same bytes: an E2E-valid frame whose alive counter repeats) or ``"crc"`` (CRC byte flipped)."""
    ids = {dbc.frame_id(name): (name, how) for name, how in forge.items()}
    seen: dict[int, int] = {}
    out: list[can.Message] = []
    for m in read_trace(src):
        out.append(m)
        if m.arbitration_id not in ids:
            continue
        seen[m.arbitration_id] = seen.get(m.arbitration_id, 0) + 1
        if seen[m.arbitration_id] == 10:
            data = bytearray(m.data)
            if ids[m.arbitration_id][1] == "crc":
                data[0] ^= 0xFF
            out.append(
                can.Message(
                    timestamp=m.timestamp, arbitration_id=m.arbitration_id, is_extended_id=False, data=bytes(data)
                )
            )
    with can.Logger(str(dst)) as log:
        for m in out:
            log.on_message_received(m)


def test_forged_frames_make_the_replay_disturbed(hil_trace: Path, tmp_path: Path) -> None:
    forged = tmp_path / "forged.log"
    _forge(hil_trace, forged, {"SENS_GROUND_A": "crc", "SENS_BODY": "repeat", "ECU_STATUS": "repeat"})
    r = _replay_cli(forged)
    assert r.returncode == 1, r.stderr
    line = r.stderr.strip().splitlines()[-1]
    assert "the recorded run was disturbed" in line and len(r.stderr.strip().splitlines()) == 1
    for finding in ("SENS_GROUND_A E2E wrong_crc 1", "SENS_BODY E2E repeated 1", "ECU_STATUS E2E repeated 1"):
        assert finding in line
    assert "replay DISTURBED" in r.stdout
    allowed = _replay_cli(forged, "--allow-faults")
    assert allowed.returncode == 0, allowed.stderr
    assert "replay DISTURBED" in allowed.stdout and "SENS_BODY E2E repeated 1" in allowed.stdout


def test_a_repeated_motor_command_is_a_mismatch_that_says_why(hil_trace: Path, tmp_path: Path) -> None:
    forged = tmp_path / "motor.log"
    _forge(hil_trace, forged, {"MOTOR_CMD": "repeat"})
    for extra in ((), ("--allow-faults",)):
        r = _replay_cli(forged, *extra)
        assert r.returncode == 1, r.stderr
        line = r.stderr.strip().splitlines()[-1]
        assert "first mismatch at cycle" in line and "MOTOR_CMD E2E repeated (alive counter" in line
