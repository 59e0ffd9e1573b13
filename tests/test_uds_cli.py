"""``rover upload``: the whole tool against an ECU endpoint, in-process (virtual bus) and as a process (broker)."""

from __future__ import annotations

import itertools
import json
import subprocess
import sys
from collections.abc import Iterator

import can
import pytest
from support import GOOD, NEW, WORDS, bad_images

from bus.broker import Broker
from bus.isotp_link import UdsEcuEndpoint
from bus.spec import open_bus
from firmware_model import genome
from firmware_model.ecu import Ecu, Flash
from firmware_model.uds_server import UdsServer
from ga_host.cli.main import main

_channels = itertools.count()


@pytest.fixture
def ecu_on_bus() -> Iterator[tuple[Ecu, UdsEcuEndpoint, str]]:
    channel = f"udscli{next(_channels)}"
    bus = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
    ecu = Ecu(Flash(active_image=GOOD))
    endpoint = UdsEcuEndpoint(bus, UdsServer(ecu)).start()
    try:
        yield ecu, endpoint, f"virtual:{channel}"
    finally:
        endpoint.stop()
        bus.shutdown()


def test_upload_image_json(ecu_on_bus, tmp_path, capsys):
    ecu, _, spec = ecu_on_bus
    img = tmp_path / "new.img"
    img.write_bytes(NEW)
    assert main(["upload", str(img), "--bus", spec, "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["ok"] is True and out["image_crc"] == out["crc_after"] == f"{genome.image_crc(NEW):08X}"
    assert out["crc_before"] == f"{genome.image_crc(GOOD):08X}" and out["nrc"] is None
    assert [s["name"] for s in out["steps"]][:4] == [
        "ReadDataByIdentifier",
        "DiagnosticSessionControl programming",
        "SecurityAccess",
        "RequestDownload",
    ]
    assert ecu.active_crc == genome.image_crc(NEW)


def test_upload_genome_file_is_packed(ecu_on_bus, tmp_path, capsys):
    ecu, _, spec = ecu_on_bus
    gfile = tmp_path / "g.json"
    assert main(["genome", "random", "--seed", "5", "--out", str(gfile)]) == 0
    expected = genome.pack(genome.quantize(genome.load_file(gfile)))
    assert main(["upload", str(gfile), "--bus", spec]) == 0
    out = capsys.readouterr().out
    assert f"active genome CRC32 {genome.image_crc(expected):08X}" in out and "ok   RoutineControl 0xFF01" in out
    assert ecu.flash.active_image == expected


def test_upload_refused_names_the_nrc(ecu_on_bus, tmp_path, capsys):
    ecu, endpoint, spec = ecu_on_bus
    bad = tmp_path / "bad.img"
    bad.write_bytes(bad_images()["bad_crc"][0])
    assert main(["upload", str(bad), "--bus", spec, "--json"]) == 1
    captured = capsys.readouterr()
    out = json.loads(captured.out)
    assert out["ok"] is False and out["nrc"] == 0x72 and out["nrc_name"] == "GeneralProgrammingFailure"
    assert "GeneralProgrammingFailure (0x72)" in captured.err and "image verification failed: crc" in captured.err
    assert len(captured.err.strip().splitlines()) == 1
    with endpoint.lock:
        ecu.step(1, WORDS)
    good = tmp_path / "good.img"
    good.write_bytes(NEW)
    assert main(["upload", str(good), "--bus", spec]) == 1
    assert "RequestDownload: ConditionsNotCorrect (0x22)" in capsys.readouterr().err
    assert ecu.active_crc == genome.image_crc(GOOD)


@pytest.mark.parametrize(
    "content,args,message",
    [
        (b"\x00\x01 not a genome", [], "not a genome file or image"),
        (None, [], "no such file"),
        (NEW, ["--bus", "nosuchiface:0"], "unknown bus interface"),
        (NEW, ["--bus", "socketcand://127.0.0.1:1/can0"], "unreachable"),
        (NEW, ["--bus", "virtual:x", "--timeout", "0"], "--timeout must be positive"),
    ],
)
def test_bad_user_input_exit_2(tmp_path, capsys, content, args, message):
    path = tmp_path / "in.img"
    if content is not None:
        path.write_bytes(content)
    assert main(["upload", str(path), *args]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err and len(err.strip().splitlines()) == 1


def test_no_ecu_on_the_bus(tmp_path, capsys):
    img = tmp_path / "new.img"
    img.write_bytes(NEW)
    assert main(["upload", str(img), "--bus", "virtual:udscli-empty", "--timeout", "0.2"]) == 1
    err = capsys.readouterr().err
    assert "no response from the ECU (timeout)" in err and "ReadDataByIdentifier" in err


def test_rover_upload_process_over_broker(tmp_path):
    img = tmp_path / "new.img"
    img.write_bytes(NEW)
    with Broker(port=0) as broker:
        url = broker.url("udscli")
        bus = open_bus(url)
        ecu = Ecu(Flash(active_image=GOOD))
        try:
            with UdsEcuEndpoint(bus, UdsServer(ecu)):
                proc = subprocess.run(
                    [sys.executable, "-m", "ga_host.cli.main", "upload", str(img), "--bus", url, "--json"],
                    capture_output=True,
                    text=True,
                    timeout=60,
                )
        finally:
            bus.shutdown()
    assert proc.returncode == 0, proc.stderr
    report = json.loads(proc.stdout)
    assert report["ok"] and report["crc_after"] == f"{genome.image_crc(NEW):08X}"
    assert ecu.active_crc == genome.image_crc(NEW)
