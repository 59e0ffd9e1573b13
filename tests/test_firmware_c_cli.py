"""``rover firmware export-c|export|emulate|info``: the C firmware's CLI, and an exported project that builds."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from firmware import header
from firmware.build import arm_toolchain_missing, host_compiler
from firmware.qemu import qemu_missing
from firmware_model import genome, perceptron, spec


@pytest.fixture(autouse=True)
def _cache_in_tmp(tmp_path_factory, monkeypatch):
    monkeypatch.setenv("ROVER_HIL_CACHE", str(tmp_path_factory.getbasetemp() / "rover-hil-cache"))


def _rover(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "ga_host.cli.main", *args], capture_output=True, text=True)


def test_export_c_writes_and_checks_the_header(tmp_path):
    assert _rover("firmware", "export-c", "--check").returncode == 0
    r = _rover("firmware", "export-c", "--out", str(tmp_path))
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "rfw_spec.h").read_text() == header.render_header()
    (tmp_path / "rfw_spec.h").write_text("/* old */\n")
    r = _rover("firmware", "export-c", "--check", "--out", str(tmp_path / "rfw_spec.h"))
    assert r.returncode == 1 and "stale" in r.stderr


_DRIVER = """#include <stdio.h>
#include "rfw.h"
#include "rfw_genome_image.h"
static const rfw_sensor_words_t cases[] = {%s};
int main(void) {
    static rfw_slots_t s;
    size_t k;
    rfw_slots_init(&s);
    if (rfw_slots_stage(&s, rfw_genome_image, RFW_IMAGE_SIZE, 0u) != 0 || rfw_slots_activate(&s) != 0) return 1;
    for (k = 0; k < sizeof cases / sizeof cases[0]; k++) {
        uint16_t m[2];
        rfw_control_step(&s.genome, &cases[k], m);
        printf("%%u %%u\\n", (unsigned)m[0], (unsigned)m[1]);
    }
    return 0;
}
"""


@pytest.mark.skipif(host_compiler() is None, reason="no host C compiler (cc/gcc or $CC) on PATH")
def test_exported_project_builds_and_runs_the_genome_bit_exact(tmp_path):
    q = genome.quantize(genome.random_genes(np.random.default_rng(21)))
    src, out = tmp_path / "g.img", tmp_path / "proj"
    src.write_bytes(genome.pack(q))
    r = _rover("firmware", "export", str(src), "--out", str(out))
    assert r.returncode == 0, r.stderr
    assert "const uint8_t rfw_genome_image[RFW_IMAGE_SIZE]" in (out / "rfw_genome_image.c").read_text()
    assert "arm-none-eabi-gcc" in (out / "README.md").read_text()
    rng = np.random.default_rng(22)
    cases = [
        perceptron.SensorWords(
            tuple(int(x) for x in rng.integers(0, 4096, 12)),
            tuple(int(x) for x in rng.integers(0, 2, 6)),
            int(rng.integers(0, 4096)),
            int(rng.integers(0, 4096)),
        )
        for _ in range(50)
    ]
    init = ",".join(
        f"{{{{{','.join(map(str, w.ground))}}},{{{','.join(map(str, w.lateral))}}},{w.speed}u,{w.wheel}u}}"
        for w in cases
    )
    (tmp_path / "driver.c").write_text(_DRIVER % init)
    cc = host_compiler()
    flags = ["-std=c99", "-O2", "-Wall", "-Wextra", "-Wconversion", "-Werror", f"-I{out}"]
    firmware = [str(out / n) for n in ("rfw_control.c", "rfw_image.c", "rfw_genome_image.c")]
    subprocess.run([cc, *flags, *firmware, str(tmp_path / "driver.c"), "-o", str(tmp_path / "drv")], check=True)
    got = subprocess.run([str(tmp_path / "drv")], capture_output=True, text=True, check=True).stdout.split("\n")
    assert [tuple(map(int, ln.split())) for ln in got if ln] == [perceptron.controller_step(w, q) for w in cases]
    subprocess.run([cc, "-std=c99", "-O2", *(str(p) for p in out.glob("*.c")), "-o", str(tmp_path / "ex")], check=True)
    example = subprocess.run([str(tmp_path / "ex")], capture_output=True, text=True, check=True).stdout
    words = perceptron.SensorWords((0,) * 12, (0,) * 6, 2048, 2048)
    speed, steer = perceptron.controller_step(words, q)
    assert example.strip() == f"speed {speed} steering {steer}"


def test_export_bad_input_is_one_line_exit_2(tmp_path):
    for args in (
        ["firmware", "export", str(tmp_path / "missing.json"), "--out", str(tmp_path / "o")],
        ["firmware", "emulate", "--count", "0"],
    ):
        r = _rover(*args)
        assert r.returncode == 2 and "Traceback" not in r.stderr and r.stderr.startswith("rover: error:"), r.stderr
        assert len(r.stderr.strip().splitlines()) == 1
    (tmp_path / "file").write_text("x")
    g = tmp_path / "g.json"
    genome.save_file(g, genome.random_genes(np.random.default_rng(1)))
    r = _rover("firmware", "export", str(g), "--out", str(tmp_path / "file"))
    assert r.returncode == 2 and "not a directory" in r.stderr


def test_info_shows_compiled_sizes_beside_the_counted_footprint():
    r = _rover("firmware", "info", "--json")
    assert r.returncode == 0, r.stderr
    c = json.loads(r.stdout)["c_firmware"]
    assert c["counted"] == {"flash": 714, "ram": 291}
    assert c["slots_struct_bytes"] == 2 * genome.IMAGE_SIZE + 2 + 2 * spec.N_GENES + 2
    if arm_toolchain_missing():
        assert c["compiled"] is None and "not on PATH" in c["missing"]
    else:
        o2 = c["compiled"]["-O2"]
        assert o2["text"] > 514 and o2["data"] == 0 and o2["bss"] == 0 and c["differences"]
        board = c["board_image"]
        assert set(board) == {"-O2", "-Os"} and board["-Os"]["text"] < board["-O2"]["text"]
        assert board["-Os"]["text"] > c["compiled"]["-Os"]["text"] and board["-Os"]["bss"] > 1468  # + rfw_ecu_t
        assert c["compiler"].startswith("arm-none-eabi-gcc") and c["target"]["cpu"] == "cortex-m4"
    text = _rover("firmware", "info").stdout
    assert "C firmware for Cortex-M4" in text and ("text" in text or "not built" in text)


@pytest.mark.skipif(qemu_missing() is not None, reason=str(qemu_missing()))
def test_emulate_cli_equal_digest():
    r = _rover("firmware", "emulate", "--count", "2000", "--seed", "9", "--json")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["equal"] and out["mcu_crc"] == out["model_crc"] and out["image_verify"] == 0
    assert out["instructions"]["rfw_control_step"]["calls"] == 200
