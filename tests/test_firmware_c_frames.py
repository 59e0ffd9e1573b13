"""The generated C frames header ``firmware/c/rfw_frames.h``: current, and what ``bus/rover.dbc`` says.

``rover firmware export-frames`` writes it from the DBC; the committed copy must equal a fresh rendering
(a DBC change without regenerating fails here). Its ids, lengths, Data IDs and bit positions are checked
against cantools' own reading of the DBC, not against the generator's source (:mod:`bus.dbc`).
"""

from __future__ import annotations

import subprocess
import sys

from bus import dbc
from firmware import dbc_header


def _rover(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "ga_host.cli.main", *args], capture_output=True, text=True, timeout=120, check=False
    )


def test_generated_frames_header_is_current():
    assert dbc_header.FRAMES_HEADER_PATH.read_text() == dbc_header.render_frames_header(), (
        "firmware/c/rfw_frames.h is stale: run `rover firmware export-frames`"
    )


def test_frames_header_carries_every_dbc_message_as_cantools_reads_it():
    text = dbc_header.render_frames_header()
    db = dbc.load_db()
    for name in dbc_header.MESSAGES:
        msg = db.get_message_by_name(name)
        cn = name.upper()
        assert f"#define RFW_ID_{cn} 0x{msg.frame_id:03X}u\n" in text
        assert f"#define RFW_DLC_{cn} {msg.length}u\n" in text
        attrs = msg.dbc.attributes
        if "E2EDataID" in attrs and attrs["E2EProfile"].value == "P01":
            assert f"#define RFW_E2E_ID_{cn} {attrs['E2EDataID'].value}u\n" in text
        for i, sig in enumerate(msg.signals):
            assert f"#define RFW_SIG_{cn}_{sig.name.upper()} {i}u  /* bits {sig.start}|{sig.length} */" in text
            assert f"x |= (uint64_t)(v[{i}] & 0x{(1 << sig.length) - 1:X}u) << {sig.start};" in text


def test_export_frames_writes_and_checks_the_header(tmp_path):
    assert _rover("firmware", "export-frames", "--check").returncode == 0
    r = _rover("firmware", "export-frames", "--out", str(tmp_path))
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "rfw_frames.h").read_text() == dbc_header.render_frames_header()
    (tmp_path / "rfw_frames.h").write_text("/* old */\n")
    r = _rover("firmware", "export-frames", "--check", "--out", str(tmp_path / "rfw_frames.h"))
    assert r.returncode == 1 and r.stderr.strip() == (
        f"rover: {tmp_path / 'rfw_frames.h'} is stale: run `rover firmware export-frames`"
    )
