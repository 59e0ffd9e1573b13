"""Bench isolation: ``rover hil`` refuses a channel where another ECU talks, takes a channel of its own by
default, and a bench that uses the broker another bench started outlives that bench (issue 16, point 3)."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from support import free_port

from bus import dbc
from bus.spec import open_bus
from firmware_model import genome
from firmware_model.errors import EXIT_BAD_INPUT
from hil.processes import listening

ROOT = Path(__file__).resolve().parents[1]
ROVER = [sys.executable, "-m", "ga_host.cli.main"]
DEADLINE_S = 90.0


def hil(tmp_path: Path, url: str, cycles: int) -> subprocess.Popen:
    g = tmp_path / "g.json"
    if not g.exists():
        genome.save_file(g, genome.random_genes(np.random.default_rng(0)))
    argv = [
        *ROVER,
        "hil",
        str(g),
        "--bus",
        url,
        "--trials",
        "1",
        "--cycles",
        str(cycles),
        "--paced",  # long enough to overlap the other bench, and undisturbed however late the ECU answers
        "--quiet",
        "--json",
    ]
    return subprocess.Popen(argv, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def done(proc: subprocess.Popen) -> tuple[int, str, str]:
    out, err = proc.communicate(timeout=DEADLINE_S)
    assert "Traceback" not in err, err
    return proc.returncode, out, err


def test_second_bench_on_a_busy_channel_is_refused(tmp_path: Path) -> None:
    url = f"socketcand://127.0.0.1:{free_port()}/shared"
    first = hil(tmp_path, url, 40)
    try:
        with open_bus(_wait_listening(url, first)) as bus:  # the first bench's ECU is up: its heartbeat is there
            deadline = time.monotonic() + DEADLINE_S
            while (m := bus.recv(0.1)) is None or m.arbitration_id != dbc.frame_id("ECU_STATUS"):
                assert time.monotonic() < deadline, "no heartbeat of the first bench"
        rc, out, err = done(hil(tmp_path, url, 10))
        assert rc == EXIT_BAD_INPUT, err
        assert err.strip().count("\n") == 0 and "another ECU is sending on" in err, err
        rc, out, err = done(first)  # the first bench was not disturbed
        assert rc == 0, err
        assert json.loads(out)["clean"] is True
    finally:
        if first.poll() is None:
            first.kill()
            first.wait()


def _wait_listening(url: str, proc: subprocess.Popen) -> str:
    host, port = "127.0.0.1", int(url.split(":")[2].split("/")[0])
    deadline = time.monotonic() + DEADLINE_S
    while not listening(host, port, 0.2):
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, "the first bench started no broker"
        time.sleep(0.05)
    return url


def test_bench_outlives_the_bench_whose_broker_it_uses(tmp_path: Path) -> None:
    """Both without a channel (each picks its own), on one port: the first starts the broker and ends first;
    the second keeps running on that broker and ends clean."""
    url = f"socketcand://127.0.0.1:{free_port()}"
    first = hil(tmp_path, url, 20)
    second = None
    try:
        _wait_listening(url, first)
        second = hil(tmp_path, url, 60)
        rc1, out1, err1 = done(first)
        assert rc1 == 0, err1
        rc2, out2, err2 = done(second)
        assert rc2 == 0, err2
        assert json.loads(out1)["clean"] and json.loads(out2)["clean"]
    finally:
        for p in (first, second):
            if p is not None and p.poll() is None:
                p.kill()
                p.wait()


def test_a_retrys_fresh_channel_keeps_every_spec_form_and_its_options() -> None:
    """Retry channels are built through the one spec parser: python-can's query form keeps its options."""
    from bus.spec import parse_spec
    from hil.isolation import fresh_channel

    assert fresh_channel("virtual:evo", 0) == "virtual:evo"
    assert fresh_channel("virtual:evo", 1) == "virtual:evo-r1"
    assert fresh_channel("virtual", 2) == "virtual:virtual-r2"
    query = fresh_channel("virtual:evo?receive_own_messages=False", 1)
    assert query is not None
    assert parse_spec(query) == parse_spec("virtual:evo-r1?receive_own_messages=False")
    url = fresh_channel("socketcand://127.0.0.1:29536/evo", 2)
    assert url is not None and parse_spec(url).channel == "evo-r2"
    long_name = fresh_channel("socketcand:abcdefghijklmnop?host=127.0.0.1&port=1", 1)
    assert long_name is not None
    config = parse_spec(long_name)
    assert config.channel is not None and config.channel.endswith("-r1") and len(config.channel) <= 16
    assert config.get("port") == "1"
    assert fresh_channel("socketcan:can0", 1) == "socketcan:can0"


def test_own_channel_in_every_socketcand_form() -> None:
    """A bench's own channel is added through the one spec parser, whichever form the socketcand spec has."""
    import os

    from bus.spec import parse_spec
    from hil.isolation import own_channel

    mine = f"hil{os.getpid()}"
    url = own_channel("socketcand://127.0.0.1:29536")
    assert url is not None and parse_spec(url).channel == mine
    query = own_channel("socketcand?host=127.0.0.1&port=1")
    assert query is not None and parse_spec(query).channel == mine and parse_spec(query).get("port") == "1"
    assert own_channel("socketcand://127.0.0.1:29536/x") == "socketcand://127.0.0.1:29536/x"
    assert own_channel("virtual:x") == "virtual:x"
