"""Timed action scripts for ``avatar-client --script FILE``: parse text, no file I/O.

Format: one JSON object per line (blank lines and lines starting with ``#`` are skipped),
or one JSON array of such objects.  ``at`` is seconds since the client went live; the
other keys say what to do, the first that is present wins:

    {"at": 0.0, "motion": "walk", "params": [5]}          set_motion (params optional)
    {"at": 2.0, "params": [7.5]}                          set_params (same motion)
    {"at": 3.0, "placement": [1.0, -2.0, 1.57]}           set_placement x, z, heading
    {"at": 4.0, "motion": "reach", "params": [0, 1.1], "placement": [0, 0, 0]}

``motion`` may be a name or an index; ``text`` may accompany ``motion``.  Actions run in
order of ``at`` (stable for equal times).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import Any

__all__ = ["Action", "parse_script"]

_KEYS = frozenset({"at", "motion", "params", "placement", "text"})


@dataclass(frozen=True, slots=True)
class Action:
    """One scripted action at ``at`` seconds (see the module docstring for the fields)."""

    at: float
    motion: str | int | None = None
    params: tuple[float, ...] | None = None
    placement: tuple[float, float, float] | None = None
    text: str | None = None


def _action(obj: Any, where: str) -> Action:
    if not isinstance(obj, dict):
        raise ValueError(f"{where}: expected a JSON object, got {type(obj).__name__}")  # noqa: TRY004
    unknown = set(obj) - _KEYS
    if unknown:
        raise ValueError(f"{where}: unknown keys {sorted(unknown)}; allowed {sorted(_KEYS)}")
    at = obj.get("at")
    if isinstance(at, bool) or not isinstance(at, int | float) or not math.isfinite(at) or (
            at < 0):
        raise ValueError(f"{where}: `at` must be a number of seconds >= 0, got {at!r}")
    motion = obj.get("motion")
    if motion is not None and (isinstance(motion, bool) or not isinstance(motion, str | int)):
        raise ValueError(f"{where}: `motion` must be a name or an index, got {motion!r}")
    params = obj.get("params")
    if params is not None:
        if not isinstance(params, list) or not all(
                isinstance(v, int | float) and not isinstance(v, bool) for v in params):
            raise ValueError(f"{where}: `params` must be a list of numbers, got {params!r}")
        params = tuple(float(v) for v in params)
    placement = obj.get("placement")
    if placement is not None:
        if not (isinstance(placement, list) and len(placement) == 3 and all(
                isinstance(v, int | float) and not isinstance(v, bool) for v in placement)):
            raise ValueError(f"{where}: `placement` must be [x, z, heading], got {placement!r}")
        placement = (float(placement[0]), float(placement[1]), float(placement[2]))
    text = obj.get("text")
    if text is not None and not isinstance(text, str):
        raise ValueError(f"{where}: `text` must be a string, got {text!r}")
    if motion is None and params is None and placement is None:
        raise ValueError(f"{where}: nothing to do (give `motion`, `params` or `placement`)")
    return Action(float(at), motion, params, placement, text)


def parse_script(text: str) -> list[Action]:
    """Actions of a script (JSON lines or one JSON array), sorted by ``at``.

    Raises ValueError naming the line of the first bad entry.
    """
    stripped = text.strip()
    actions: list[Action] = []
    if stripped.startswith("["):
        try:
            items = json.loads(stripped)
        except json.JSONDecodeError as exc:
            raise ValueError(f"script: not valid JSON: {exc}") from None
        actions = [_action(obj, f"item {i}") for i, obj in enumerate(items)]
    else:
        for n, line in enumerate(text.splitlines(), 1):
            line = line.strip()
            if not line or line.startswith("#"):
                continue
            try:
                obj = json.loads(line)
            except json.JSONDecodeError as exc:
                raise ValueError(f"line {n}: not valid JSON: {exc}") from None
            actions.append(_action(obj, f"line {n}"))
    return sorted(actions, key=lambda a: a.at)
