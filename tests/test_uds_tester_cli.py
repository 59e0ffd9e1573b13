"""``rover uds``: a tester's everyday requests against a real ECU endpoint (the Python UDS server behind can-isotp)
on python-can's virtual bus in-process, and from a ``rover`` process through the broker (issue 24)."""

from __future__ import annotations

import itertools
import json
import subprocess
import sys
from collections.abc import Iterator

import can
import pytest
from support import GOOD

from bus.isotp_link import UdsEcuEndpoint
from bus.spec import open_bus
from firmware_model import genome
from firmware_model.ecu import Ecu, EcuState, Flash
from firmware_model.uds_dids import DIDS
from firmware_model.uds_server import SERVICES, UdsServer
from ga_host.cli.main import main

_channels = itertools.count()
PATIENT = ["--timeout", "30"]  #: the box is loaded: an answer may take long, and a positive one ends the wait
ROVER = [sys.executable, "-m", "ga_host.cli.main"]


@pytest.fixture
def ecu_bus() -> Iterator[tuple[UdsServer, str]]:
    """The ECU's UDS server on a virtual channel of its own, and the ``--bus`` spec of that channel."""
    channel = f"udstester{next(_channels)}"
    bus = can.Bus(interface="virtual", channel=channel)
    server = UdsServer(Ecu(Flash(active_image=GOOD)))
    try:
        with UdsEcuEndpoint(bus, server):
            yield server, f"virtual:{channel}"
    finally:
        bus.shutdown()


def uds(spec: str, *argv: str) -> int:
    return main(["uds", "--bus", spec, *PATIENT, *argv])


def test_read_did_by_number_and_by_name(ecu_bus, capsys) -> None:
    _, spec = ecu_bus
    assert uds(spec, "read-did", "0xF195", "ecu-state", "61856", "UDS_history") == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines == [
        "ReadDataByIdentifier 0xF195 (software version): rover-hil-fw 0.1.0",
        f"ReadDataByIdentifier 0xF1A1 (ECU state): {int(EcuState.READY)} READY",
        f"ReadDataByIdentifier 0xF1A0 (active genome CRC32): {genome.image_crc(GOOD):08X}",
        "ReadDataByIdentifier 0xF1A4 (UDS history): 0 ECUResets, 0 session changes",
    ]


def test_read_did_json_is_one_document(ecu_bus, capsys) -> None:
    _, spec = ecu_bus
    assert uds(spec, "read-did", "0xF1A2", "0xF186", "--json") == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["bus"] == spec and doc["request"] == "read-did"
    faults, session = doc["answers"]
    assert faults["ok"] and faults["did"] == 0xF1A2 and faults["value"]["watchdog_trips"] == 0
    assert session["value"] == 1 and session["text"] == "0x01 defaultSession"


def test_a_refusal_names_the_nrc_and_exits_1(ecu_bus, capsys) -> None:
    _, spec = ecu_bus
    assert uds(spec, "read-did", "0xF190") == 1
    out, err = capsys.readouterr()
    assert out == "ReadDataByIdentifier 0xF190 (not in the DID table): refused: RequestOutOfRange (0x31)\n"
    assert err.strip().splitlines() == [
        "rover: uds: ReadDataByIdentifier 0xF190 (not in the DID table) refused: RequestOutOfRange (0x31)"
    ]


def test_reset_hard_and_soft(ecu_bus, capsys) -> None:
    server, spec = ecu_bus
    assert uds(spec, "reset") == 0
    assert capsys.readouterr().out == "ECUReset hardReset (0x01): ok\n"
    assert server.counters.resets == 1 and server.ecu.active_crc == genome.image_crc(GOOD)  # flash survives
    assert uds(spec, "reset", "soft", "--json") == 1
    (answer,) = json.loads(capsys.readouterr().out)["answers"]
    assert answer["nrc"] == 0x12 and answer["nrc_name"] == "SubFunctionNotSupported" and server.counters.resets == 1


def test_session_by_number_and_name(ecu_bus, capsys) -> None:
    server, spec = ecu_bus
    assert uds(spec, "session", "extended") == 0
    assert capsys.readouterr().out == (
        "DiagnosticSessionControl extendedDiagnosticSession (0x03): ok; P2 250 ms, P2* 5000 ms\n"
    )
    assert server.counters.session_changes == 1  # (the session itself falls back after S3, 5 s: not asserted)
    assert uds(spec, "session", "0x40") == 1
    assert "refused: SubFunctionNotSupported (0x12)" in capsys.readouterr().out


def test_scan_finds_the_documented_surface_and_changes_nothing(ecu_bus, capsys) -> None:
    server, spec = ecu_bus
    assert uds(spec, "scan", "--json") == 0
    answers = json.loads(capsys.readouterr().out)["answers"]
    dids = {a["did"]: a for a in answers if a["did"] is not None}
    assert set(dids) == {d.did for d in DIDS} and all(a["ok"] for a in dids.values())
    probes = {a["sid"]: a["verdict"] for a in answers if a["verdict"] is not None}
    assert set(probes) == set(range(0x10, 0x3F)) | {s.sid for s in SERVICES}
    assert {sid for sid, v in probes.items() if v.startswith("supported")} == {s.sid for s in SERVICES}
    here = {sid for sid, v in probes.items() if v == "supported"}
    assert here == {s.sid for s in SERVICES if 0x01 in s.sessions}  # the default session's services
    assert server.counters.resets == server.counters.session_changes == server.counters.activations == 0
    assert server.ecu.active_crc == genome.image_crc(GOOD) and server.ecu.state is EcuState.READY


def test_scan_text_one_line_per_answer(ecu_bus, capsys) -> None:
    _, spec = ecu_bus
    assert uds(spec, "scan", "--sids", "0x3E-0x40") == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == len(DIDS) + len(SERVICES) + 1  # every DID, every service, one line for the rest
    assert "0x27 SecurityAccess: supported in another session (ServiceNotSupportedInActiveSession (0x7F) " in (
        "\n".join(lines)
    )
    assert lines[-1] == "not supported (ServiceNotSupported (0x11)): 2 service ids: 0x3F, 0x40"


@pytest.mark.parametrize("request_argv", [["read-did", "0xF195"], ["reset"], ["session", "2"], ["scan"]])
def test_no_ecu_is_one_timeout_line_naming_the_bus_exit_3(capsys, request_argv: list[str]) -> None:
    spec = f"virtual:udsnobody{next(_channels)}"
    assert main(["uds", "--bus", spec, "--timeout", "0.1", *request_argv]) == 3
    out, err = capsys.readouterr()
    assert out == "" and len(err.strip().splitlines()) == 1
    assert err.startswith(f"rover: error: no answer from an ECU on {spec} within 0.1 s") and "Traceback" not in err


@pytest.mark.parametrize(
    "argv, message",
    [
        (["read-did", "nosuch"], "not a number and not a DID of the table"),
        (["read-did", "0x10000"], "out of range 0..0xFFFF"),
        (["read-did", "0xZZ"], "not a number"),
        (["session", "turbo"], "one of default, programming, extended"),
        (["session", "0"], "session 0 is not a session"),
        (["session", "0x80"], "out of range 0..0x7F"),
        (["scan", "--sids", "16"], "expected LO-HI"),
        (["scan", "--sids", "0x40-0x10"], "LO is above HI"),
        (["--timeout", "0", "scan"], "--timeout must be positive"),
        ([], "name a request"),
    ],
)
def test_bad_input_is_one_line_exit_2(argv: list[str], message: str, capsys) -> None:
    assert main(["uds", "--bus", "virtual:udsbad", *argv]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err


def test_usage_errors_are_argparse_one_line_exit_2(capsys) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["uds", "--bus", "virtual:udsbad", "reset", "medium"])
    err = capsys.readouterr().err
    assert exc.value.code == 2 and "invalid choice: 'medium'" in err and len(err.strip().splitlines()) == 1


@pytest.mark.parametrize("form", ["url", "python-can flags"])
def test_rover_uds_process_over_the_broker(broker, form: str) -> None:
    host, port = broker.address
    url = broker.url("udsproc")
    bus_args = ["--bus", url] if form == "url" else ["-i", "socketcand", "-c", "udsproc", "--bus-kwargs"]
    bus_args += [] if form == "url" else [f"host={host}", f"port={port}"]
    server = UdsServer(Ecu(Flash(active_image=GOOD)))
    with open_bus(url) as bus, UdsEcuEndpoint(bus, server):
        proc = subprocess.run(
            [*ROVER, "uds", *bus_args, *PATIENT, "read-did", "active-genome-crc32", "--json"],
            capture_output=True,
            text=True,
            timeout=600,  # a loaded box: a fresh process can take minutes to import
        )
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(proc.stdout)
    assert doc["bus"] == url and doc["answers"][0]["value"] == f"{genome.image_crc(GOOD):08X}"
