"""Building the C firmware: the host shared library (ctypes) and the Cortex-M4 objects and QEMU image.

Sources live in ``firmware/c/``; nothing is ever built into the source
tree. Builds go to a cache directory (``$ROVER_HIL_CACHE``, else
``$XDG_CACHE_HOME/rover-hil``, else ``~/.cache/rover-hil``) under a name keyed
by a hash of the sources, flags and compiler, written atomically (temp file +
rename), so concurrent processes share one build and a stale one is never loaded.

The processor-in-the-loop board image (:func:`build_board_image`) adds the SLCAN engine and the board's
UART / SysTick main loop. Host: the system C compiler (``$CC``, else ``cc``/``gcc``) with
``-std=c99 -O2 -Wall -Wextra -Wconversion -Werror -pedantic``. Target:
``arm-none-eabi-gcc -mcpu=cortex-m4 -mthumb`` with the same warnings, the
startup file and linker script of ``c/mps2_an386/`` for QEMU's ``mps2-an386``: the test-vector image and the
whole-ECU figures image (:mod:`firmware.figures`), and ``ram_objects.c``, which sizes the ECU's state structs.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

from firmware.header import C_DIR
from firmware_model.errors import BadInputError

#: the flight firmware: what a user's MCU project compiles (``rover firmware export``)
FIRMWARE_SOURCES = ("rfw_control.c", "rfw_image.c", "rfw_ecu.c", "rfw_uds.c", "rfw_isotp.c", "rfw_security.c")
FIRMWARE_HEADERS = (
    "rfw.h",
    "rfw_spec.h",
    "rfw_ecu.h",
    "rfw_frames.h",
    "rfw_uds.h",
    "rfw_isotp.h",
    "rfw_security.h",
    "rfw_uds_spec.h",
)
#: preprocessor switches of the flight firmware: the ECU core calls the UDS server (rfw_uds.c)
FIRMWARE_DEFINES: tuple[str, ...] = ("-DRFW_ECU_WITH_UDS",)
#: test vectors (host tests and the emulated-MCU image) and the host batch entry points
VECTOR_SOURCES = ("rfw_vectors.c",)
#: the SLCAN (LAWICEL) engine the board speaks to the host (portable: unit-tested in the host build)
SLCAN_SOURCES = ("rfw_slcan.c",)
HOST_SOURCES = (*FIRMWARE_SOURCES, *VECTOR_SOURCES, *SLCAN_SOURCES, "rfw_host.c", "rfw_host_ecu.c", "rfw_host_uds.c")
TARGET_DIR = C_DIR / "mps2_an386"
TARGET_SOURCES = ("startup.c", "semihost.c", "vectors_main.c")
#: the whole-ECU figures image (firmware/figures.py): the board's startup and semihosting, its own main
FIGURES_SOURCES = ("startup.c", "semihost.c", "figures_main.c")
FIGURES_SCRIPT_HEADER = "rfw_figures_script.h"
#: the state structs as the board places them, compiled alone so their sizes come from the ARM compiler
RAM_OBJECTS_SOURCE = "ram_objects.c"
#: the processor-in-the-loop board: UART + SysTick + SLCAN main loop, and one application of BOARD_APPS
BOARD_SOURCES = ("startup.c", "semihost.c", "board_main.c")
#: board applications: the whole ECU (rfw_ecu + UDS), or the interim control-step server (rfw_pil.h)
BOARD_APPS = {"ecu": ("ecu_app.c",), "control": ("control_app.c",)}
LINKER_SCRIPT = TARGET_DIR / "mps2_an386.ld"

WARNINGS = ("-std=c99", "-Wall", "-Wextra", "-Wconversion", "-Werror")
HOST_CFLAGS = (*WARNINGS, "-O2", "-pedantic", "-fPIC", "-shared")
#: undefined behaviour (signed overflow, shifts, out-of-bounds indices into arrays of known size) aborts
UBSAN_FLAGS = ("-fsanitize=undefined", "-fno-sanitize-recover=all")
ARM_CPU_FLAGS = ("-mcpu=cortex-m4", "-mthumb")
ARM_CFLAGS = (*WARNINGS, *ARM_CPU_FLAGS, "-ffunction-sections", "-fdata-sections")
ARM_LDFLAGS = ("-nostartfiles", "--specs=nano.specs", "-Wl,--gc-sections", "-T", str(LINKER_SCRIPT))
ARM_GCC, ARM_SIZE, ARM_NM = "arm-none-eabi-gcc", "arm-none-eabi-size", "arm-none-eabi-nm"


class CBuildError(BadInputError):
    """A compiler is missing or a compile failed (the message says which and why): the C firmware cannot be
    had on this machine, so a request for it (``--impl c``, ``firmware emulate``) is refused, exit 2."""


def cache_dir() -> Path:
    """Where builds go (created on demand)."""
    if os.environ.get("ROVER_HIL_CACHE"):
        root = Path(os.environ["ROVER_HIL_CACHE"])
    else:
        root = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "rover-hil"
    return root / "c"


def host_compiler() -> str | None:
    """The host C compiler: ``$CC`` or ``cc`` or ``gcc`` on PATH, None when there is none."""
    for name in (os.environ.get("CC"), "cc", "gcc"):
        if name and shutil.which(name):
            return name
    return None


def arm_toolchain_missing() -> str | None:
    """None when the Cortex-M4 toolchain is usable, else why not (for skips and ``firmware info``)."""
    for tool in (ARM_GCC, ARM_SIZE, ARM_NM):
        if shutil.which(tool) is None:
            return f"{tool} not on PATH (Debian: apt-get install gcc-arm-none-eabi libnewlib-arm-none-eabi)"
    return None


def _key(*parts: object, files: list[Path]) -> str:
    h = hashlib.sha256(repr(parts).encode())
    for f in sorted(files):
        h.update(f.name.encode() + b"\0" + f.read_bytes())
    return h.hexdigest()[:16]


def _all_c_files() -> list[Path]:
    return sorted([*C_DIR.glob("*.[ch]"), *TARGET_DIR.glob("*.[ch]"), LINKER_SCRIPT])


def _compiler_id(cc: str) -> str:
    run = subprocess.run([cc, "--version"], capture_output=True, text=True, check=False)
    return run.stdout.splitlines()[0] if run.stdout else cc


def _compile(cmd: list[str], out: Path) -> Path:
    """Run ``cmd`` writing to a temp name beside ``out``, then rename: concurrent builders never clash."""
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=out.name + ".", dir=out.parent)
    except OSError as exc:
        raise CBuildError(f"cannot write the build into {out.parent}: {exc.strerror} (set $ROVER_HIL_CACHE)") from exc
    os.close(fd)
    try:
        run = subprocess.run([*cmd, "-o", tmp], capture_output=True, text=True, check=False)
        if run.returncode != 0:
            lines = [ln for ln in run.stderr.splitlines() if ln.strip()]
            first = next((ln for ln in lines if "error" in ln), lines[0] if lines else f"exit code {run.returncode}")
            raise CBuildError(f"{cmd[0]} failed: {first.strip()}")  # one line: the first error
        os.replace(tmp, out)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return out


def build_host_library(out_dir: Path | None = None, extra_flags: tuple[str, ...] = ()) -> Path:
    """The host shared library of ``HOST_SOURCES`` (built once per source/flag/compiler hash);
    ``extra_flags`` e.g. ``UBSAN_FLAGS`` for a checked build."""
    cc = host_compiler()
    if cc is None:
        raise CBuildError("no C compiler (set $CC or install gcc) for the host build of the C firmware")
    flags = (*HOST_CFLAGS, *FIRMWARE_DEFINES, *extra_flags)
    out = (out_dir or cache_dir()) / f"librfw-{_key(flags, _compiler_id(cc), files=_all_c_files())}.so"
    if out.exists():
        return out
    return _compile([cc, *flags, *(str(C_DIR / s) for s in HOST_SOURCES)], out)


def _require_arm() -> None:
    missing = arm_toolchain_missing()
    if missing:
        raise CBuildError(missing)


def build_arm_objects(opt: str = "-O2", out_dir: Path | None = None) -> list[Path]:
    """The flight firmware's Cortex-M4 object files (``FIRMWARE_SOURCES``) at optimisation ``opt``."""
    _require_arm()
    key = _key(ARM_CFLAGS, FIRMWARE_DEFINES, opt, _compiler_id(ARM_GCC), files=_all_c_files())
    objs = []
    for src in FIRMWARE_SOURCES:
        out = (out_dir or cache_dir()) / f"arm-{key}" / src.replace(".c", ".o")
        if not out.exists():
            _compile([ARM_GCC, *ARM_CFLAGS, *FIRMWARE_DEFINES, opt, "-c", str(C_DIR / src)], out)
        objs.append(out)
    return objs


def build_qemu_image(seed: int, count: int, opt: str = "-O2", out_dir: Path | None = None) -> Path:
    """The mps2-an386 test image that prints the digest of ``count`` vectors of ``seed`` (c/mps2_an386/)."""
    _require_arm()
    defines = (f"-DRFW_VEC_SEED={seed & 0xFFFFFFFF}u", f"-DRFW_VEC_COUNT={count}u")
    key = _key(ARM_CFLAGS, ARM_LDFLAGS, opt, defines, _compiler_id(ARM_GCC), files=_all_c_files())
    out = (out_dir or cache_dir()) / f"mps2-an386-vectors-{key}.elf"
    if out.exists():
        return out
    srcs = [str(C_DIR / s) for s in (*FIRMWARE_SOURCES, *VECTOR_SOURCES)]
    srcs += [str(TARGET_DIR / s) for s in TARGET_SOURCES]
    return _compile([ARM_GCC, *ARM_CFLAGS, *FIRMWARE_DEFINES, opt, *defines, *ARM_LDFLAGS, *srcs], out)


def build_figures_image(script_header: str, opt: str = "-O2", out_dir: Path | None = None) -> Path:
    """The mps2-an386 whole-ECU figures image (``c/mps2_an386/figures_main.c``) running the script
    ``script_header`` (the text of ``rfw_figures_script.h``, :func:`firmware.figures_script.render_script_header`)."""
    _require_arm()
    key = _key(ARM_CFLAGS, ARM_LDFLAGS, opt, script_header, _compiler_id(ARM_GCC), files=_all_c_files())
    out = (out_dir or cache_dir()) / f"mps2-an386-figures-{key}.elf"
    if out.exists():
        return out
    include = out.parent / f"figures-{key}"
    include.mkdir(parents=True, exist_ok=True)
    header = include / FIGURES_SCRIPT_HEADER
    if not header.exists():  # a temp name, then rename: a concurrent builder never reads half a header
        fd, tmp = tempfile.mkstemp(prefix=header.name + ".", dir=include)
        with os.fdopen(fd, "w") as fh:
            fh.write(script_header)
        os.replace(tmp, header)
    srcs = [str(C_DIR / s) for s in FIRMWARE_SOURCES] + [str(TARGET_DIR / s) for s in FIGURES_SOURCES]
    return _compile([ARM_GCC, *ARM_CFLAGS, *FIRMWARE_DEFINES, opt, "-I", str(include), *ARM_LDFLAGS, *srcs], out)


def build_ram_objects(out_dir: Path | None = None) -> Path:
    """``c/mps2_an386/ram_objects.c`` for the Cortex-M4: one object holding an rfw_ecu_t and an rfw_uds_t."""
    _require_arm()
    key = _key(ARM_CFLAGS, FIRMWARE_DEFINES, _compiler_id(ARM_GCC), files=_all_c_files())
    out = (out_dir or cache_dir()) / f"arm-{key}" / RAM_OBJECTS_SOURCE.replace(".c", ".o")
    if out.exists():
        return out
    return _compile([ARM_GCC, *ARM_CFLAGS, *FIRMWARE_DEFINES, "-Os", "-c", str(TARGET_DIR / RAM_OBJECTS_SOURCE)], out)


def arm_object_sizes(obj: Path) -> dict[str, int]:
    """Data objects of an object file and their sizes in bytes (``arm-none-eabi-nm -S``)."""
    _require_arm()
    run = subprocess.run([ARM_NM, "-S", "--defined-only", str(obj)], capture_output=True, text=True, check=False)
    if run.returncode != 0:
        raise CBuildError(f"{ARM_NM} failed: {(run.stderr.strip().splitlines() or ['no output'])[0]}")
    out = {}
    for line in run.stdout.splitlines():
        parts = line.split()
        if len(parts) == 4 and parts[2] in "bBdDrR":
            out[parts[3]] = int(parts[1], 16)
    return out


def compiler_version(cc: str = ARM_GCC) -> str:
    """The first line of ``cc --version``."""
    return _compiler_id(cc)


def build_board_image(app: str = "ecu", opt: str = "-O2", out_dir: Path | None = None, sleep: bool = True) -> Path:
    """The mps2-an386 processor-in-the-loop image: SLCAN on UART0 (c/mps2_an386/board_main.c) running ``app``
    (:data:`BOARD_APPS`: ``ecu`` the whole ECU with its UDS server, ``control`` the control-step server);
    ``sleep=False`` polls instead of WFI (for comparison)."""
    _require_arm()
    app_sources = BOARD_APPS[app]
    firmware = (*FIRMWARE_SOURCES, *SLCAN_SOURCES)  # the whole ECU with its UDS server (FIRMWARE_DEFINES)
    defines = (f"-DRFW_BOARD_SLEEP={int(sleep)}",)
    key = _key(ARM_CFLAGS, ARM_LDFLAGS, opt, app, defines, _compiler_id(ARM_GCC), files=_all_c_files())
    out = (out_dir or cache_dir()) / f"mps2-an386-{app}-{key}.elf"
    if out.exists():
        return out
    srcs = [str(C_DIR / s) for s in firmware]
    srcs += [str(TARGET_DIR / s) for s in (*BOARD_SOURCES, *app_sources)]
    return _compile([ARM_GCC, *ARM_CFLAGS, *FIRMWARE_DEFINES, opt, *defines, *ARM_LDFLAGS, *srcs], out)


def arm_size(paths: list[Path]) -> dict[str, int]:
    """Summed ``arm-none-eabi-size`` (Berkeley) text / data / bss of object files or an ELF."""
    _require_arm()
    run = subprocess.run([ARM_SIZE, "-B", *map(str, paths)], capture_output=True, text=True, check=False)
    if run.returncode != 0:
        raise CBuildError(f"{ARM_SIZE} failed: {(run.stderr.strip().splitlines() or ['no output'])[0]}")
    total = {"text": 0, "data": 0, "bss": 0}
    for line in run.stdout.splitlines()[1:]:
        text, data, bss = (int(x) for x in line.split()[:3])
        total["text"] += text
        total["data"] += data
        total["bss"] += bss
    return total


def arm_symbols(elf: Path) -> dict[str, tuple[int, int]]:
    """Function symbols of an ELF: name -> (address without the Thumb bit, size in bytes)."""
    _require_arm()
    run = subprocess.run([ARM_NM, "-S", "--defined-only", str(elf)], capture_output=True, text=True, check=True)
    out = {}
    for line in run.stdout.splitlines():
        parts = line.split()
        if len(parts) == 4 and parts[2] in "tT":
            out[parts[3]] = (int(parts[0], 16) & ~1, int(parts[1], 16))
    return out
