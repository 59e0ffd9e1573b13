"""Every ``rover`` subcommand over a table of bad inputs: the documented exit code, one line naming the
problem on stderr, never a traceback.

The table runs in this process (``ga_host.cli.main.main``: an exception escaping it fails the test with
its traceback); a few rows run again as real processes to check what a user's terminal shows. Hostile
*file contents* (random bytes as a genome, garbage .blf, truncated traces) are
``tests/test_cli_hostile_inputs.py``'s table; this one covers numbers, paths, outputs, bus specs and servers.
"""

from __future__ import annotations

import socket
import subprocess
import sys
import threading
from collections.abc import Iterator
from pathlib import Path

import pytest

from ga_host.cli.main import main

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def files(tmp_path_factory: pytest.TempPathFactory) -> dict[str, str]:
    d = tmp_path_factory.mktemp("bad")
    genome = d / "g.json"
    assert main(["genome", "random", "--seed", "1", "--out", str(genome)]) == 0
    (d / "plain.txt").write_text("not a directory\n")
    (d / "empty_dir").mkdir()
    (d / "trace.log").write_text("(1.000000) can0 110#0000000000000000\n")
    return {
        "genome": str(genome),
        "dir": str(d / "empty_dir"),
        "missing": str(d / "missing.json"),
        "under_file": str(d / "plain.txt" / "out.png"),
        "trace": str(d / "trace.log"),
        "tmp": str(d),
    }


@pytest.fixture(scope="module")
def http_port() -> Iterator[int]:
    """A loopback server that is not socketcand: it answers like HTTP, and only once asked."""
    srv = socket.create_server(("127.0.0.1", 0))
    stop = threading.Event()

    def serve() -> None:
        srv.settimeout(0.1)
        while not stop.is_set():
            try:
                conn, _ = srv.accept()
            except TimeoutError:
                continue
            except OSError:
                return
            with conn:
                conn.settimeout(5)
                try:
                    if conn.recv(1024):
                        conn.sendall(b"HTTP/1.0 400 Bad Request\r\n\r\n")
                except OSError:
                    pass

    t = threading.Thread(target=serve, daemon=True)
    t.start()
    yield srv.getsockname()[1]
    stop.set()
    srv.close()
    t.join(5)


def _cases(f: dict[str, str], refused: int, http: int) -> list[tuple[list[str], int, str]]:
    g, dir_, missing, under_file, trace = f["genome"], f["dir"], f["missing"], f["under_file"], f["trace"]
    small = ["--trials", "1", "--cycles", "5"]
    return [
        # numbers: negative, huge, non-numeric
        (["eval", g, "--trials", "-1"], 2, "--trials must be in 1.."),
        (["eval", g, "--trials", "99999999999"], 2, "--trials must be in 1.."),
        (["eval", g, "--cycles", "abc"], 2, "invalid int value: 'abc'"),
        (["eval", g, "--seed", "-1"], 2, "--seed must be in 0.."),
        (["eval", g, "--terrain", "moon"], 2, "unknown terrain 'moon'"),
        (["eval", g, "--max-batch", "0"], 2, "--max-batch must be >= 1"),
        (["genome", "random", "--seed", "-1"], 2, "--seed must be in 0.."),
        (["genome", "random", "--seed", "1e3"], 2, "invalid int value"),
        (["analyze", "robustness", g, "--seed", "-1"], 2, "--seed must be in 0.."),
        (["analyze", "robustness", g, "--trials", "0"], 2, "--trials must be in 1.."),
        (["analyze", "robustness", g, "--terrains", "mars"], 2, "unknown terrain 'mars'"),
        (["analyze", "threshold-swap", dir_, "--gen", "x", "--threshold-of", "1"], 2, "invalid int value: 'x'"),
        (["evolve", "--out", f["tmp"] + "/new_run", "--population", "-5"], 2, "population must be >= 1"),
        (["evolve", "--out", f["tmp"] + "/new_run", "--population", "10", "--offspring", "3"], 2, "multiple"),
        (["evolve", "--out", f["tmp"] + "/new_run", "--cycles", "99999999999"], 2, "--cycles must be in 1.."),
        (["render", g, "--trial", "-2", "--out", f["tmp"] + "/r.png"], 2, "--trial must be >= 0"),
        (["render", g, "--cycles", "0", "--out", f["tmp"] + "/r.png"], 2, "--cycles must be in 1.."),
        (["bus", "serve", "--port", "70000"], 2, "must be 0..65535"),
        # arena seeds: negative, beyond 32 bits, not an integer, on every command that takes one
        (["eval", g, "--arena-seed", "-1"], 2, "--arena-seed must be in 0..4294967295, got -1"),
        (["eval", g, "--arena-seed", "4294967296"], 2, "--arena-seed must be in 0..4294967295"),
        (["eval", g, "--arena-seed", "1.5"], 2, "invalid int value: '1.5'"),
        (["hil", g, *small, "--bus", "virtual:x", "--arena-seed", "-3"], 2, "--arena-seed must be in 0.."),
        (["plant", "run", *small, "--bus", "virtual:x", "--arena-seed", "x"], 2, "invalid int value: 'x'"),
        (["render", g, "--arena-seed", "99999999999", "--out", f["tmp"] + "/r.png"], 2, "--arena-seed must be in"),
        (["animate", g, "--arena-seed", "-1", "--out", f["tmp"] + "/a.gif"], 2, "--arena-seed must be in 0.."),
        (["analyze", "robustness", g, "--arena-seed", "-1"], 2, "--arena-seed must be in 0.."),
        (["analyze", "robustness", g, "--arena-seeds", "2011,x"], 2, "'x' is not an integer"),
        (["analyze", "robustness", g, "--arena-seeds", "2011,-4"], 2, "--arena-seeds must be in 0.."),
        (["analyze", "robustness", g, "--arena-seeds", "7,7"], 2, "a seed is repeated"),
        (["analyze", "robustness", g, "--arena-seeds", ""], 2, "'' is not an integer"),
        (["analyze", "robustness", g, "--arena-seed", "7", "--arena-seeds", "7,8"], 2, "exclude each other"),
        (["analyze", "threshold-swap", dir_, "--gen", "1", "--threshold-of", "0", "--arena-seed", "-2"], 2, "0.."),
        (["evolve", "--out", f["tmp"] + "/new_run", "--arena-seed", "4294967296"], 2, "--arena-seed must be in"),
        (["plant", "run", *small, "--drop-rate", "2", "--bus", "virtual:x"], 2, "--drop-rate must be in [0, 1]"),
        (["upload", g, "--timeout", "-1", "--bus", "virtual:x"], 2, "--timeout must be positive"),
        # missing files, directories where a file is wanted, a directory that is not a run directory
        (["eval", missing], 2, "no such file (a genome file"),
        (["eval", dir_], 2, "not a usable run directory"),
        (["render", dir_, "--out", f["tmp"] + "/r.png"], 2, "not a usable run directory"),
        (["hil", missing, *small, "--bus", "virtual:x"], 2, "no such file"),
        (["genome", "pack", missing, "--out", f["tmp"] + "/x.img"], 2, "no such file"),
        (["upload", missing, "--bus", "virtual:x"], 2, "no such file"),
        (["analyze", "robustness", missing], 2, missing),
        (["analyze", "threshold-swap", dir_, "--gen", "1", "--threshold-of", "1"], 2, "not a run directory"),
        (["plot", dir_, "--out", f["tmp"] + "/p.png"], 2, "not a run directory"),
        (["plot", missing, "--out", f["tmp"] + "/p.png"], 2, missing),
        (["trace", "decode", missing.replace(".json", ".log")], 2, "no such trace file"),
        (["trace", "stats", dir_ + ".log"], 2, "no such trace file"),
        (["trace", "decode", g], 2, "unsupported trace extension"),
        (["trace", "replay", missing.replace(".json", ".log")], 2, "no such trace file"),
        (["trace", "decode", trace, "--name", "BOGUS"], 2, "unknown message 'BOGUS'"),
        # unwritable outputs: a directory, a path under a plain file, a device that refuses writes
        (["render", g, "--cycles", "5", "--out", dir_], 2, "is a directory"),
        (["render", g, "--cycles", "5", "--out", under_file], 2, "no such directory"),
        (["genome", "random", "--seed", "1", "--out", under_file], 2, "no such directory"),
        (["genome", "random", "--seed", "1", "--out", "/dev/full"], 2, "cannot write /dev/full"),
        (["genome", "pack", g, "--out", dir_], 2, "is a directory"),
        (["plot", dir_, "--out", under_file], 2, "no such directory"),
        (["hil", g, *small, "--bus", "virtual:x", "--trace", f["tmp"] + "/nowhere/t.log"], 2, "no such directory"),
        (["hil", g, *small, "--bus", "virtual:x", "--trace", f["tmp"] + "/t.txt"], 2, "use one of"),
        (["evolve", "--out", under_file, "--generations", "1"], 2, ""),
        # bad bus specs
        (["hil", g, *small, "--bus", "bogus:x"], 2, "unknown bus interface 'bogus'"),
        (["plant", "run", *small, "--bus", "socketcand://"], 2, "malformed socketcand spec"),
        (["firmware", "run", "--bus", "socketcand://127.0.0.1:notaport/can0"], 2, "malformed port"),
        (["upload", g, "--bus", "socketcan:"], 2, "empty channel"),
        # wrong servers: refused, unresolvable (same exit code), not socketcand at all
        (["upload", g, "--bus", f"socketcand://127.0.0.1:{refused}/can0"], 2, "Connection refused"),
        (["upload", g, "--bus", "socketcand://nohost.invalid:29536/can0"], 2, "cannot resolve host"),
        (["plant", "run", *small, "--bus", f"socketcand://127.0.0.1:{http}/can0"], 2, "is not a socketcand server"),
        (["firmware", "run", "--bus", f"socketcand://127.0.0.1:{http}/can0"], 2, "is not a socketcand server"),
        (["hil", g, *small, "--bus", "socketcand://nohost.invalid:29536/can0"], 2, "nohost.invalid"),
        # the picture commands
        (["animate", g, "--every", "0", "--out", f["tmp"] + "/a.gif"], 2, "--every must be in 1.."),
        (["animate", g, "--cycles", "5", "--out", f["tmp"] + "/a.avi"], 2, "use .gif"),
        (["animate", missing, "--out", f["tmp"] + "/a.gif"], 2, "no such file"),
        (["animate", g, "--out", under_file], 2, "no such directory"),
        (["report", dir_, "--out", f["tmp"] + "/r.html"], 2, "not a run directory"),
        (["report", missing, "--out", f["tmp"] + "/r.html"], 2, "not a run directory"),
        (["report", dir_, "--cycles", "-3"], 2, "--cycles must be in 1.."),
        (["report", dir_, "--out", dir_], 2, "is a directory"),
        # commands and groups that do not exist
        (["bogus"], 2, "invalid choice: 'bogus'"),
        (["trace", "bogus"], 2, "invalid choice: 'bogus'"),
    ]


def test_every_bad_input_is_one_line_with_its_exit_code(
    files: dict[str, str], refused_port: int, http_port: int, capsys: pytest.CaptureFixture[str]
) -> None:
    failures = []
    for argv, code, needle in _cases(files, refused_port, http_port):
        try:
            rc = main(argv)
        except SystemExit as exc:  # argparse's own errors
            rc = int(exc.code or 0)
        err = capsys.readouterr().err
        lines = [ln for ln in err.splitlines() if ln.strip()]
        ok = rc == code and len(lines) == 1 and ": error: " in lines[0] and needle in lines[0]
        if not ok:
            failures.append(f"rover {' '.join(argv)}: rc {rc} (want {code}), stderr {err!r}")
    assert not failures, "\n".join(failures)


@pytest.mark.parametrize(
    "argv",
    [
        ["genome", "random", "--seed", "-1"],
        ["analyze", "robustness", "--help"],
        ["analyze"],
        ["eval", "--trials", "abc", "g.json"],
    ],
)
def test_a_real_process_shows_no_traceback(argv: list[str]) -> None:
    r = subprocess.run(
        [sys.executable, "-m", "ga_host.cli.main", *argv], cwd=ROOT, capture_output=True, text=True, timeout=60
    )
    assert "Traceback" not in r.stderr
    if "--help" in argv:
        assert r.returncode == 0 and "exploration" in r.stdout
    else:
        assert r.returncode == 2, r.stderr
        assert len([ln for ln in r.stderr.splitlines() if ln.strip() and not ln.startswith(" ")]) >= 1


def test_version_names_the_package_and_its_dependencies(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    assert out.startswith("rover-hil ")
    for dist in ("numpy", "pymunk", "python-can", "cantools", "udsoncan"):
        assert dist in out
