"""Shared pytest fixtures (plain helpers live in ``support.py``): brokers, loopback ports, child processes."""

from __future__ import annotations

import socket
from collections.abc import Iterator

import pytest
from support import child_pids

from bus.broker import Broker


@pytest.fixture(autouse=True)
def hermetic_state(tmp_path_factory: pytest.TempPathFactory, monkeypatch: pytest.MonkeyPatch) -> None:
    """Per-user state (``rover firmware run``'s default flash file) in a fresh directory for every test."""
    monkeypatch.setenv("XDG_STATE_HOME", str(tmp_path_factory.mktemp("state")))


@pytest.fixture
def broker() -> Iterator[Broker]:
    """A socketcand broker on a free loopback port, stopped after the test."""
    with Broker("127.0.0.1", 0) as b:
        yield b


@pytest.fixture
def refused_port() -> Iterator[int]:
    """A loopback port where nothing listens, held bound for the test (no race with other processes):
    a connection to it is refused at once."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        yield int(s.getsockname()[1])


@pytest.fixture
def children() -> set[int]:
    """The child processes alive before the test (compare after: other tests may leave a forkserver)."""
    return child_pids()
