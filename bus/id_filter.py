"""candump-style id filters (``ID:MASK``) as python-can ``can_filters``, and matching frames against them.

``123:7FF`` keeps the standard (11-bit) frames whose id ANDed with the mask equals the id ANDed with the
mask; an id of 8 hex digits (``1F334455:1FFFFFFF``) is an extended (29-bit) one. Several filters keep a frame
that matches any of them; none keeps every frame. This is python-can's own rule (``can.BusABC.set_filters``:
``can_id``, ``can_mask``, ``extended``), so a filter means the same on a bus being recorded (handed to
``set_filters``: the kernel or python-can's software filter applies it) and on a trace file being read
(:func:`matches`). candump's inverse form ``ID~MASK`` is refused: python-can's filters have no inverse.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Iterator, Sequence

import can
from can.typechecking import CanFilter

from firmware_model.errors import BadInputError

STANDARD_ID_MAX = 0x7FF
EXTENDED_ID_MAX = 0x1FFFFFFF
EXTENDED_ID_DIGITS = 8  #: candump: an id of 8 hex digits is an extended one
_FILTER = re.compile(r"^(?P<id>[0-9A-Fa-f]{1,8}):(?P<mask>[0-9A-Fa-f]{1,8})$")
FILTER_HELP = (
    "candump-style filter ID:MASK, hex (123:7FF standard ids; 8-digit ids are extended: 1F334455:1FFFFFFF); "
    "a frame is kept when its id & MASK == ID & MASK; repeatable (a frame matching any is kept)"
)


class FilterError(BadInputError, ValueError):
    """A filter that is not ``ID:MASK``; the message is one line."""


def parse_filter(text: str) -> CanFilter:
    """``ID:MASK`` as python-can's ``{"can_id", "can_mask", "extended"}``."""
    s = text.strip()
    if "~" in s:
        raise FilterError(
            f"--filter {text}: inverse filters (ID~MASK) are not supported: python-can's filters have no inverse"
        )
    m = _FILTER.match(s.removeprefix("0x").removeprefix("0X"))
    if m is None:
        raise FilterError(f"--filter {text}: not ID:MASK in hex (e.g. 123:7FF, or 1F334455:1FFFFFFF extended)")
    ident, mask = m["id"], int(m["mask"], 16)
    if len(ident) == EXTENDED_ID_DIGITS:
        extended, top = True, EXTENDED_ID_MAX
    elif len(ident) <= 3:
        extended, top = False, STANDARD_ID_MAX
    else:
        raise FilterError(f"--filter {text}: give a standard id in 1-3 hex digits or an extended one in 8")
    can_id = int(ident, 16)
    if can_id > top or mask > top:
        kind = "extended" if extended else "standard"
        raise FilterError(f"--filter {text}: beyond the {kind} id range (0x{top:X})")
    return {"can_id": can_id, "can_mask": mask, "extended": extended}


def parse_filters(texts: Iterable[str] | None) -> list[CanFilter]:
    """Every ``--filter`` given (an empty list: no filtering)."""
    return [parse_filter(t) for t in texts or ()]


def matches(filters: Sequence[CanFilter], msg: can.Message) -> bool:
    """Whether ``msg`` passes ``filters`` (python-can's rule, ``BusABC._matches_filters``; none passes all)."""
    if not filters:
        return True
    for f in filters:
        if "extended" in f and f["extended"] != msg.is_extended_id:
            continue
        if (f["can_id"] ^ msg.arbitration_id) & f["can_mask"] == 0:
            return True
    return False


def filter_messages(messages: Iterable[can.Message], filters: Sequence[CanFilter]) -> Iterator[can.Message]:
    """The frames of ``messages`` that pass ``filters``, in order."""
    if not filters:
        yield from messages
        return
    for msg in messages:
        if matches(filters, msg):
            yield msg


__all__ = [
    "FILTER_HELP",
    "FilterError",
    "filter_messages",
    "matches",
    "parse_filter",
    "parse_filters",
]
