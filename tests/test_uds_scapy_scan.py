"""An outside tool scans the ECU: scapy's ``UDS_Scanner`` against ``rover firmware run`` (the Python ECU, and
the whole C ECU on QEMU mps2-an386: the same surface) through the broker, unmodified, over python-can's
socketcand interface (``PythonCANSocket``) and scapy's own ISO-TP. It must find exactly the documented surface
and leave the ECU as it was (active genome CRC, state) (issue 16, "Done when").

Bounded (about 5 s of scanning here): ServiceEnumerator (every SID without the 0x40 bit, scapy's default
range), DSCEnumerator (sessions 1..4), TPEnumerator, RDBIEnumerator over 0xF180..0xF1AF, each in every
session the scanner reaches; DSC's state-change delay is 0 (the emulator needs no bootloader time).
"""

from __future__ import annotations

import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from support import GOOD

from bus import dbc
from bus.broker import Broker
from bus.spec import open_bus
from firmware_model import genome
from firmware_model.spec import DID_ACTIVE_CRC, DID_ECU_STATE
from hil.tester import open_client, upload_image

scapy_config = pytest.importorskip("scapy.config", reason="scapy (a test dependency) is not installed")

ROOT = Path(__file__).resolve().parents[1]
ROVER = [sys.executable, "-m", "ga_host.cli.main"]
DEADLINE_S = 60.0
#: the README's services (0x22 ... 0x3E) and DIDs in the scanned range
DOCUMENTED_SIDS = {0x10, 0x11, 0x22, 0x27, 0x31, 0x34, 0x36, 0x37, 0x3E}
DOCUMENTED_DIDS = {0xF186, 0xF195, 0xF1A0, 0xF1A1, 0xF1A2, 0xF1A3, 0xF1A4}
NRC_SERVICE_NOT_SUPPORTED = 0x11


def _board_missing() -> str | None:
    from firmware.board import board_missing

    return board_missing()


@pytest.fixture(
    params=["python", pytest.param("qemu", marks=pytest.mark.skipif(_board_missing() is not None, reason="no board"))]
)
def ecu_process(request: pytest.FixtureRequest, broker: Broker, tmp_path: Path) -> Iterator[str]:
    """``rover firmware run`` with the Python ECU, or the whole C ECU on QEMU (``--impl qemu``), up and holding
    a genome."""
    url = broker.url("scapy")
    proc = subprocess.Popen(
        [*ROVER, "firmware", "run", "--impl", request.param, "--bus", url, "--flash", str(tmp_path / "flash.json")],
        cwd=ROOT,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        with open_bus(url) as bus:
            deadline = time.monotonic() + DEADLINE_S
            while (m := bus.recv(0.1)) is None or m.arbitration_id != dbc.frame_id("ECU_STATUS"):
                assert proc.poll() is None and time.monotonic() < deadline, "rover firmware run did not come up"
            assert upload_image(bus, GOOD).ok
        yield url
    finally:
        proc.terminate()
        proc.wait(DEADLINE_S)


def ecu_identity(url: str) -> tuple[int, int]:
    with open_bus(url) as bus, open_client(bus) as client:
        values = client.read_data_by_identifier([DID_ACTIVE_CRC, DID_ECU_STATE]).service_data.values

    def scalar(v: object) -> int:
        return int(v[0] if isinstance(v, tuple) else v)  # type: ignore[index, call-overload]

    return scalar(values[DID_ACTIVE_CRC]), scalar(values[DID_ECU_STATE])


def test_scapy_uds_scanner_finds_the_documented_surface_and_changes_nothing(ecu_process: str, broker: Broker) -> None:
    conf = scapy_config.conf
    conf.contribs["CAN"] = {"swap-bytes": False, "remove-padding": True}
    conf.contribs["ISOTP"] = {"use-can-isotp-kernel-module": False}
    from scapy.contrib.automotive.uds import UDS
    from scapy.contrib.automotive.uds_scan import (
        UDS_DSCEnumerator,
        UDS_RDBIEnumerator,
        UDS_Scanner,
        UDS_ServiceEnumerator,
        UDS_TPEnumerator,
    )
    from scapy.contrib.cansocket_python_can import PythonCANSocket
    from scapy.contrib.isotp import ISOTPSocket

    before = ecu_identity(ecu_process)
    assert before[0] == genome.image_crc(GOOD)
    host, port = broker.address
    req_id, resp_id = dbc.diag_ids()
    can_sock = PythonCANSocket(interface="socketcand", host=host, port=port, channel="scapy")
    sock = ISOTPSocket(can_sock, tx_id=req_id, rx_id=resp_id, padding=True, basecls=UDS)
    try:
        scanner = UDS_Scanner(
            sock,
            test_cases=[UDS_ServiceEnumerator, UDS_DSCEnumerator, UDS_TPEnumerator, UDS_RDBIEnumerator],
            UDS_ServiceEnumerator_kwargs={"timeout": 0.5},
            UDS_DSCEnumerator_kwargs={
                "timeout": 0.5,
                "overwrite_timeout": False,
                "delay_state_change": 0,
                "scan_range": [1, 2, 3, 4],
            },
            UDS_TPEnumerator_kwargs={"timeout": 0.5},
            UDS_RDBIEnumerator_kwargs={"timeout": 0.5, "scan_range": range(0xF180, 0xF1B0)},
        )
        scanner.scan(timeout=DEADLINE_S)
        cases = {type(tc).__name__: tc for tc in scanner.configuration.test_cases}
        assert all(tc.completed for tc in cases.values()), {n: tc.completed for n, tc in cases.items()}
        services = cases["UDS_ServiceEnumerator"]
        found = {
            bytes(r.req)[0]
            for r in services.results_with_response
            if not (r.resp.service == 0x7F and r.resp.negativeResponseCode == NRC_SERVICE_NOT_SUPPORTED)
        }
        assert found == DOCUMENTED_SIDS
        dids = {r.req.identifiers[0] for r in cases["UDS_RDBIEnumerator"].results_with_positive_response}
        assert dids == DOCUMENTED_DIDS
        sessions = {bytes(r.req)[1] for r in cases["UDS_DSCEnumerator"].results_with_positive_response}
        assert sessions == {1, 2, 3}
        n_requests = sum(len(tc.results) for tc in cases.values())
        print(
            f"scapy UDS_Scanner: {n_requests} requests; SIDs {sorted(map(hex, found))}; DIDs {sorted(map(hex, dids))}"
        )
        assert n_requests > 300  # the scan really ran (every SID in every reached session)
    finally:
        sock.close()
        can_sock.close()
    assert ecu_identity(ecu_process) == before  # same active genome, same state
