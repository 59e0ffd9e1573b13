"""``--bus`` and python-can's own ``-i/-c/--bus-kwargs`` on every command that opens a bus (issue 24): one spec
string either way, through ``ga_host.cli.common.bus_arg``; real buses (virtual in-process, our broker from a
``rover`` process)."""

from __future__ import annotations

import json
import subprocess
import sys

import can
import pytest
from support import GOOD, NEW

from bus.isotp_link import UdsEcuEndpoint
from bus.spec import open_bus
from firmware_model import genome
from firmware_model.ecu import Ecu, Flash
from firmware_model.uds_server import UdsServer
from ga_host.cli.main import build_parser, main

#: every command with a bus, and the arguments it needs besides
BUS_COMMANDS = (["upload", "g.img"], ["hil", "g.json"], ["plant", "run"], ["firmware", "run"], ["evolve", "--out", "d"])


@pytest.mark.parametrize("command", BUS_COMMANDS, ids=lambda c: " ".join(c[:2]))
def test_every_bus_command_takes_both_forms(command: list[str]) -> None:
    parser = build_parser()
    argv = ["-i", "socketcand", "-c", "can3", "--bus-kwargs", "host=127.0.0.1", "port=1234"]
    assert parser.parse_args([*command, *argv]).bus == "socketcand://127.0.0.1:1234/can3"
    assert parser.parse_args([*command, "--bus", "socketcand:can3?host=127.0.0.1&port=1234"]).bus == (
        "socketcand://127.0.0.1:1234/can3"
    )
    assert parser.parse_args([*command, "--bus", "virtual:x"]).bus == "virtual:x"
    assert parser.parse_args(command).bus is None


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--bus", "virtual", "-i", "virtual"], "not both"),
        (["-c", "x", "--bus", "virtual"], "not both"),
        (["-i", "nosuch"], "unknown bus interface 'nosuch'"),
        (["--bus-kwargs", "bitrate"], "malformed bus keyword argument 'bitrate'"),
    ],
)
def test_bad_bus_flags_are_one_line_exit_2(argv: list[str], message: str, capsys) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["upload", "g.img", *argv])
    err = capsys.readouterr().err
    assert exc.value.code == 2 and message in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err


def test_upload_over_interface_and_channel_flags(tmp_path, capsys) -> None:
    bus = can.Bus(interface="virtual", channel="flags-virtual")
    ecu = Ecu(Flash(active_image=GOOD))
    img = tmp_path / "new.img"
    img.write_bytes(NEW)
    try:
        with UdsEcuEndpoint(bus, UdsServer(ecu)):
            assert main(["upload", str(img), "-i", "virtual", "-c", "flags-virtual", "--json"]) == 0
    finally:
        bus.shutdown()
    assert json.loads(capsys.readouterr().out)["ok"] and ecu.active_crc == genome.image_crc(NEW)


@pytest.mark.parametrize("form", ["flags", "query"])
def test_rover_process_reaches_the_broker_by_python_can_form(broker, tmp_path, form: str) -> None:
    host, port = broker.address
    img = tmp_path / "new.img"
    img.write_bytes(NEW)
    if form == "flags":
        bus_args = ["-i", "socketcand", "-c", "pcflags", "--bus-kwargs", f"host={host}", f"port={port}"]
    else:
        bus_args = ["--bus", f"socketcand:pcflags?host={host}&port={port}&tcp_tune=True"]
    ecu = Ecu(Flash(active_image=GOOD))
    with open_bus(broker.url("pcflags")) as bus, UdsEcuEndpoint(bus, UdsServer(ecu)):
        proc = subprocess.run(
            [sys.executable, "-m", "ga_host.cli.main", "upload", str(img), *bus_args, "--json"],
            capture_output=True,
            text=True,
            timeout=60,
        )
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["ok"] and ecu.active_crc == genome.image_crc(NEW)


def test_a_bench_knows_a_virtual_bus_by_its_interface_not_its_spelling() -> None:
    from hil.bench import HilBench

    bench = HilBench("virtual?receive_own_messages=False")  # not started: only what it decided
    assert bench.virtual and not bench.firmware_process
