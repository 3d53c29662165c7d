"""Page -> Python messages of the live viewer: small JSON objects, validated once here.

The page is a browser tab on 127.0.0.1, but anything that can open a local socket can talk
to the viewer, so its input is untrusted: at most ``MAX_MESSAGE`` bytes, strict JSON
objects (no NaN), known ``type`` tags, no unknown keys, bounded numbers and strings.

=============  ===============================================================  =========
``type``       fields                                                           effect
=============  ===============================================================  =========
``motion``     ``motion`` (name or index), ``params`` (list or null),           set_motion
               ``text`` (str or null)
``params``     ``params`` (list of numbers)                                     set_params
``pick``       ``origin`` [x, y, z], ``direction`` [x, y, z], world space:      target
               a ray from the camera; Python intersects it with the vertical
               plane in front of our avatar
``target``     ``point`` [x, y, z] metres, world space                          target
``text``       ``text`` (str, <= MAX_TEXT UTF-8 bytes) for text-driven motions  set_motion
``pedal``      ``rate`` rad/s: drive the periodic ``angle`` param over time     pedal
=============  ===============================================================  =========
"""

from __future__ import annotations

import json
import math
from typing import Annotated, Literal

from pydantic import AfterValidator, BaseModel, ConfigDict, Field, TypeAdapter, ValidationError

from protocol import MAX_TEXT_BYTES

__all__ = ["MAX_MESSAGE", "MAX_TEXT", "MotionMsg", "PageMessage", "ParamsMsg", "PedalMsg",
           "PickMsg", "TargetMsg", "TextMsg", "ViewerInputError", "parse_message"]

#: Largest page message accepted, bytes of UTF-8 JSON.
MAX_MESSAGE = 4096
#: Longest text accepted from the page, UTF-8 bytes: the wire's limit (a motion's own
#: ``text_max`` from the catalogue, checked by the World, may be lower).
MAX_TEXT = MAX_TEXT_BYTES
# Positions further than this from the origin are nonsense from a page, not a world.
_FAR = 1.0e4

Finite = Annotated[float, Field(allow_inf_nan=False, ge=-_FAR, le=_FAR)]


def _fits(text: str) -> str:
    size = len(text.encode("utf-8"))
    if size > MAX_TEXT:
        raise ValueError(f"expected at most {MAX_TEXT} UTF-8 bytes of text, got {size}")
    return text


Text = Annotated[str, Field(max_length=MAX_TEXT), AfterValidator(_fits)]
Vec3 = tuple[Finite, Finite, Finite]


class ViewerInputError(ValueError):
    """A page message that is not valid: too large, not JSON, or not a known message."""


class _Msg(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, strict=False)


class MotionMsg(_Msg):
    """Start a motion type (name or wire index) with params (None: mid-range) and text."""

    type: Literal["motion"]
    motion: Annotated[str, Field(min_length=1, max_length=64)] | Annotated[
        int, Field(ge=0, le=255)]
    params: Annotated[list[Finite], Field(max_length=16)] | None = None
    text: Text | None = None


class ParamsMsg(_Msg):
    """New params for our current motion (continuous change)."""

    type: Literal["params"]
    params: Annotated[list[Finite], Field(min_length=1, max_length=16)]


class PickMsg(_Msg):
    """A camera ray, world space; ``direction`` need not be unit length but not zero."""

    type: Literal["pick"]
    origin: Vec3
    direction: Vec3


class TargetMsg(_Msg):
    """A target point for hand placement / reach / path start, metres, world space."""

    type: Literal["target"]
    point: Vec3


class TextMsg(_Msg):
    """Text to write (text-driven motions such as the chalkboard)."""

    type: Literal["text"]
    text: Text


class PedalMsg(_Msg):
    """Angle rate for the periodic ``angle`` param of our motion, rad/s (0 stops)."""

    type: Literal["pedal"]
    rate: Annotated[float, Field(allow_inf_nan=False, ge=-50.0, le=50.0)]


PageMessage = MotionMsg | ParamsMsg | PickMsg | TargetMsg | TextMsg | PedalMsg
_ADAPTER: TypeAdapter[PageMessage] = TypeAdapter(
    Annotated[PageMessage, Field(discriminator="type")])


def _no_constants(name: str) -> float:
    raise ViewerInputError(f"Expected finite JSON numbers, got {name}")


def parse_message(data: str | bytes) -> PageMessage:
    """Validate one page message (JSON text) and return it as a typed message.

    Raises ViewerInputError with a short reason for anything else.
    """
    raw = data.encode("utf-8") if isinstance(data, str) else bytes(data)
    if len(raw) > MAX_MESSAGE:
        raise ViewerInputError(f"Expected a message of at most {MAX_MESSAGE} bytes, "
                               f"got {len(raw)}")
    try:
        value = json.loads(raw.decode("utf-8"), parse_constant=_no_constants)
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as exc:
        raise ViewerInputError(f"Expected a JSON object, got invalid JSON ({exc})") from None
    if not isinstance(value, dict):
        raise ViewerInputError(f"Expected a JSON object, got {type(value).__name__}")
    try:
        msg = _ADAPTER.validate_python(value)
    except ValidationError as exc:
        first = exc.errors()[0]
        where = ".".join(str(p) for p in first["loc"])
        raise ViewerInputError(f"Invalid {value.get('type')!r} message: {where}: "
                               f"{first['msg']}") from None
    if isinstance(msg, PickMsg) and math.hypot(*msg.direction) < 1e-9:
        raise ViewerInputError("Expected a non-zero pick `direction`")
    return msg
