"""The public facade validates once at the edge and names the argument."""

from __future__ import annotations

import numpy as np
import pytest

import synthesis


def test_slerp_validates_shapes_and_values() -> None:
    with pytest.raises(ValueError, match=r"Expected `q0` to have shape \(\.\.\., 4\), got \(3,\)"):
        synthesis.slerp([0, 0, 1], [0, 0, 0, 1], 0.5)
    with pytest.raises(ValueError, match="`q1` to be finite"):
        synthesis.slerp([0, 0, 0, 1], [np.nan, 0, 0, 1], 0.5)
    with pytest.raises(ValueError, match="`u` to be finite"):
        synthesis.slerp([0, 0, 0, 1], [0, 0, 0, 1], np.inf)


def test_slerp_normalises_and_broadcasts() -> None:
    q0 = np.array([0.0, 0.0, 0.0, 2.0])  # not unit: normalised at the edge
    q1 = np.array([[0.0, np.sin(0.5), 0.0, np.cos(0.5)]] * 3)
    out = synthesis.slerp(q0, q1, np.array([0.0, 0.5, 1.0]))
    assert out.shape == (3, 4)
    np.testing.assert_allclose(np.linalg.norm(out, axis=-1), 1.0)
    np.testing.assert_allclose(out[1], [0, np.sin(0.25), 0, np.cos(0.25)], atol=1e-12)
    np.testing.assert_allclose(out[0], [0, 0, 0, 1])


def test_lerp_checks_component_counts() -> None:
    with pytest.raises(ValueError, match="same C"):
        synthesis.lerp(np.zeros(3), np.zeros(4), 0.5)
    np.testing.assert_allclose(synthesis.lerp([0, 0, 0], [2, 4, 6], 0.25), [0.5, 1, 1.5])


def _pose_family(positions: np.ndarray, orientations: np.ndarray) -> synthesis.MotionType:
    grid = synthesis.Grid((synthesis.Axis("x", 0.0, 1.0, 2),))
    return synthesis.MotionType("m", "pose", grid, positions, orientations,
                                np.zeros((2, 0)), (0,), np.zeros((2, 3)))


def test_motion_type_copies_its_inputs_and_checks_orientations() -> None:
    pos = np.zeros((2, 1, 3, 3), dtype=np.float32)
    ori = np.zeros((2, 1, 3, 4), dtype=np.float32)
    ori[..., 3] = 1.0
    m = _pose_family(pos, ori)
    pos[0, 0, 0, 0] = 5.0  # the caller's arrays stay theirs, writable
    assert m.positions[0, 0, 0, 0] == 0.0 and not m.positions.flags.writeable
    bad = ori.copy()
    bad[1, 0, 2] = (0.0, 0.0, 0.0, 2.0)
    with pytest.raises(ValueError, match="unit quaternions"):
        _pose_family(pos, bad)
    bad[1, 0, 2] = (np.nan, 0.0, 0.0, 1.0)
    with pytest.raises(ValueError, match="`orientations` to be finite"):
        _pose_family(pos, bad)
