"""Shared strategies and helpers for the protocol tests (no sockets anywhere)."""

from __future__ import annotations

import math

from hypothesis import strategies as st

from protocol.limits import (
    MAX_FLOAT16,
    MAX_POSITION_M,
    MAX_VELOCITY_MS,
    MIN_POSITION_M,
    MIN_VELOCITY_MS,
    TIME_WRAP_S,
)
from protocol.messages import Placement, Spec, SpecUpdate

params_st = st.lists(
    st.floats(-MAX_FLOAT16, MAX_FLOAT16, allow_nan=False, allow_infinity=False), max_size=8
).map(tuple)
# Stay a millisecond below the wrap so the round trip is unambiguous.
t0_st = st.floats(0.0, TIME_WRAP_S - 0.002, allow_nan=False)
placement_st = st.builds(
    Placement,
    x=st.floats(MIN_POSITION_M, MAX_POSITION_M),
    z=st.floats(MIN_POSITION_M, MAX_POSITION_M),
    heading=st.floats(-1e4, 1e4),
    vx=st.floats(MIN_VELOCITY_MS, MAX_VELOCITY_MS),
    vz=st.floats(MIN_VELOCITY_MS, MAX_VELOCITY_MS),
)
text_st = st.text(max_size=20).filter(lambda s: len(s.encode("utf-8")) <= 64)
update_st = st.builds(
    SpecUpdate,
    motion=st.integers(0, 255),
    params=params_st,
    t0=t0_st,
    placement=st.none() | placement_st,
    text=st.none() | text_st,
    avatar=st.none() | st.integers(0, 0xFFFF),
)
spec_st = st.builds(
    Spec,
    avatar=st.integers(0, 0xFFFF),
    motion=st.integers(0, 255),
    params=params_st,
    t0=t0_st,
    placement=st.none() | placement_st,
    text=st.none() | text_st,
)


def angle_diff(a: float, b: float) -> float:
    """Smallest absolute difference between two angles, radians."""
    d = (a - b) % (2 * math.pi)
    return min(d, 2 * math.pi - d)


def assert_spec_close(got: SpecUpdate | Spec, want: SpecUpdate | Spec) -> None:
    """``got`` is ``want`` after the documented wire quantisation."""
    assert got.motion == want.motion
    assert len(got.params) == len(want.params)
    for g, w in zip(got.params, want.params, strict=True):
        # float16: 11 significant bits, so half an ulp is 2^-11 relative (+ subnormals).
        assert abs(g - w) <= abs(w) * 2.0**-11 + 2.0**-25
    assert abs(got.t0 - want.t0) <= 0.0005 + 1e-9
    assert got.text == want.text
    if want.placement is None:
        assert got.placement is None
    else:
        g, w = got.placement, want.placement
        assert g is not None
        assert abs(g.x - w.x) <= 0.0005 + 1e-9 and abs(g.z - w.z) <= 0.0005 + 1e-9
        assert angle_diff(g.heading, w.heading) <= math.pi / 65536 + 1e-9
        assert 0.0 <= g.heading < 2 * math.pi
        assert abs(g.vx - w.vx) <= 0.005 + 1e-9 and abs(g.vz - w.vz) <= 0.005 + 1e-9
