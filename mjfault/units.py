"""The units of signals that are made of several channels.

A unit is a plain string (``"m"``, ``"rad/s"``, ``"1"``). A fault acting on channels of
different units, and a residual that is a norm over them, have no single unit; rather than
invent one, their unit names the channels' units, so an axis label still says what the number
is made of. One place spells these, so the runner, the observers and the recordings agree.
"""

from __future__ import annotations

from collections.abc import Iterable

__all__ = ["joint", "norm"]


def _combined(units: Iterable[str], how: str) -> str:
    distinct = list(dict.fromkeys(units))
    if len(distinct) <= 1:
        return distinct[0] if distinct else ""
    return f"{how}: " + ", ".join(u or "?" for u in distinct)


def joint(units: Iterable[str]) -> str:
    """The unit of one signal that enters several channels: theirs if they agree, else
    ``"mixed: a, b"`` ("" for no channel)."""
    return _combined(units, "mixed")


def norm(units: Iterable[str]) -> str:
    """The unit of a Euclidean norm over channels: theirs if they agree, else
    ``"norm: a, b"`` (the norm adds numbers of different units as they come)."""
    return _combined(units, "norm")
