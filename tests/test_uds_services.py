"""The one service table: every record of ``uds_server.SERVICES`` means what it says on the server -- its
sessions (0x7F elsewhere), its sub-function byte (0x13 without it) and functional addressing (issue 20, point 4)."""

from __future__ import annotations

import pytest
from support import GOOD

from firmware_model.ecu import Ecu, Flash
from firmware_model.uds_security import XorShift32
from firmware_model.uds_server import (
    ALL_SESSIONS,
    DEFAULT_SESSION,
    EXTENDED_SESSION,
    NON_DEFAULT_SESSIONS,
    PROGRAMMING_ONLY,
    PROGRAMMING_SESSION,
    SERVICES,
    SESSIONS,
    UdsServer,
    UdsService,
)


def _server_in(session: int) -> UdsServer:
    server = UdsServer(Ecu(Flash(active_image=GOOD)), seed_source=XorShift32(1))
    if session != DEFAULT_SESSION:
        assert server.handle(bytes((0x10, session)), 0.0) is not None
    assert server.session == session
    return server


def test_the_table() -> None:
    assert ALL_SESSIONS == frozenset(SESSIONS) == {DEFAULT_SESSION, PROGRAMMING_SESSION, EXTENDED_SESSION}
    assert sorted(NON_DEFAULT_SESSIONS) == [0x02, 0x03] and sorted(PROGRAMMING_ONLY) == [0x02]
    assert [s.sid for s in SERVICES] == [0x10, 0x11, 0x22, 0x27, 0x31, 0x34, 0x36, 0x37, 0x3E]
    assert len({s.sid for s in SERVICES}) == len(SERVICES)
    assert {s.sid for s in SERVICES if s.subfunction} == {0x10, 0x11, 0x27, 0x31, 0x3E}
    assert {s.sid for s in SERVICES if s.functional} == {0x10, 0x3E}


@pytest.mark.parametrize("service", SERVICES, ids=lambda s: s.name)
@pytest.mark.parametrize("session", SESSIONS)
def test_sessions_and_sub_function_byte(service: UdsService, session: int) -> None:
    response = _server_in(session).handle(bytes((service.sid,)), 1.0)
    if session not in service.sessions:
        assert response == bytes((0x7F, service.sid, 0x7F))
    elif service.subfunction:
        assert response == bytes((0x7F, service.sid, 0x13))
    else:
        assert response is None or response[:3] != bytes((0x7F, service.sid, 0x7F))  # the service's own checks


@pytest.mark.parametrize("service", SERVICES, ids=lambda s: s.name)
def test_functional_addressing(service: UdsService) -> None:
    server = _server_in(EXTENDED_SESSION)
    request = bytes((service.sid, 0x00)) if service.sid != 0x10 else bytes((0x10, 0x03))
    physical = _server_in(EXTENDED_SESSION).handle(request, 1.0)
    requests = server.counters.requests
    answer = server.handle_functional(request, 1.0)
    if service.functional:
        assert answer == physical and answer is not None and answer[0] == service.sid + 0x40
    else:
        assert answer is None and server.counters.requests == requests  # not even seen
