"""The one DID table: what the ECU serves for each DID is what the table says and what the tester's codec
decodes (issue 20, point 4)."""

from __future__ import annotations

from support import GOOD
from udsoncan import Response
from udsoncan.services import ReadDataByIdentifier

from firmware_model import genome
from firmware_model.ecu import Ecu, EcuState, Flash
from firmware_model.spec import DID_ACTIVE_CRC, DID_ECU_STATE, DID_SOFTWARE_VERSION, SOFTWARE_VERSION
from firmware_model.uds_dids import DIDS, DIDS_BY_ID
from firmware_model.uds_server import UdsServer
from hil.tester import DID_CODECS


def test_ids_are_unique_and_the_tester_knows_exactly_them() -> None:
    assert len(DIDS_BY_ID) == len(DIDS)
    assert set(DID_CODECS) == set(DIDS_BY_ID) == {0xF186, 0xF195, 0xF1A0, 0xF1A1, 0xF1A2, 0xF1A3, 0xF1A4}


def test_every_did_is_served_with_its_length_and_decodes() -> None:
    ecu = Ecu(Flash(active_image=GOOD))
    server = UdsServer(ecu)
    values = {}
    for did in DIDS:
        request = ReadDataByIdentifier.make_request(did.did, DID_CODECS)
        response = server.handle(request.get_payload(), 0.0)
        assert response is not None and response[:3] == bytes((0x62,)) + did.did.to_bytes(2, "big")
        assert did.length is None or len(response) == 3 + did.length, did.name
        answer = ReadDataByIdentifier.interpret_response(Response.from_payload(response), did.did, DID_CODECS)
        values[did.did] = answer.service_data.values[did.did]
    assert values[DID_SOFTWARE_VERSION] == SOFTWARE_VERSION
    assert values[DID_ACTIVE_CRC] == (genome.image_crc(GOOD),)
    assert values[DID_ECU_STATE] == (int(EcuState.READY),) == (int(ecu.state),)
