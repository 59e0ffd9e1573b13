"""python-can's ``.mf4`` support, imported only by a process that opens a ``.mf4`` trace.

With asammdf installed (python-can's ``[mf4]`` extra, a dependency here), ``import can`` imports asammdf
and pandas: measured 0.17 s -> 0.9 s for ``import can`` on this box, in every ``rover`` command, every bench
child and every test subprocess, for a format most of them never touch. :func:`defer`, run first by the
processes this project starts (the ``rover`` command, ``ga_host/cli/main.py``; the bench's children,
``hil/child.py``), hides asammdf from that import; a program that imports the packages as a library is left
alone (python-can as installed, ``.mf4`` included);
:func:`load` (run by :func:`bus.trace_formats.trace_format` when a ``.mf4`` trace is named) imports it and
re-runs python-can's ``can.io.mf4`` so that ``can.Logger`` and ``can.LogReader`` get its working classes.
A process that imported python-can before :func:`defer` keeps it as it is (nothing to undo).
"""

from __future__ import annotations

import importlib
import importlib.util
import sys

MF4_SUFFIX = ".mf4"
_deferred = False  #: this process's asammdf is hidden by defer() and not yet loaded


def defer() -> None:
    """Hide asammdf from python-can's import in this process, unless python-can or asammdf is already in."""
    global _deferred
    if "can" in sys.modules or "asammdf" in sys.modules:
        return
    sys.modules["asammdf"] = None  # type: ignore[assignment]  # python-can's `import asammdf`: ImportError
    _deferred = True


def available() -> bool:
    """Whether asammdf is installed (python-can's ``.mf4`` reader and writer can run), without importing it."""
    hidden = sys.modules.get("asammdf", False) is None
    if hidden:
        del sys.modules["asammdf"]
    try:
        return importlib.util.find_spec("asammdf") is not None
    except ValueError:  # in sys.modules without a spec
        return True
    finally:
        if hidden:
            sys.modules["asammdf"] = None  # type: ignore[assignment]


def load() -> None:
    """Give python-can its ``.mf4`` reader and writer in this process (imports asammdf now)."""
    global _deferred
    if not _deferred:
        return
    _deferred = False
    if sys.modules.get("asammdf", False) is None:
        del sys.modules["asammdf"]
    if "can" not in sys.modules:
        return  # python-can's own import will find asammdf
    import can.io.logger
    import can.io.mf4
    import can.io.player

    mf4 = importlib.reload(can.io.mf4)
    can.io.logger.MESSAGE_WRITERS[MF4_SUFFIX] = mf4.MF4Writer
    can.io.player.MESSAGE_READERS[MF4_SUFFIX] = mf4.MF4Reader
    for module in (can, can.io):
        for name in ("MF4Writer", "MF4Reader"):
            if hasattr(module, name):
                setattr(module, name, getattr(mf4, name))


__all__ = ["available", "defer", "load"]
