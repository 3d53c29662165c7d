"""Tests for synthesis.solve: iterative correction of synthesis parameters."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.typing import NDArray

from synthesis import quaternion as quat
from synthesis.blend import synthesize_pose
from synthesis.constraints import enforce_limb_lengths
from synthesis.frame import FrameSampler
from synthesis.grid import Axis, Grid
from synthesis.kinematics import forward
from synthesis.motion import MotionType
from synthesis.pose import Pose
from synthesis.skeleton import Skeleton
from synthesis.solve import solve_params

# ----------------------------------------------------------------- a hand-placement grid
# A 3-segment arm (shoulder at the origin, elbow, hand). The examples are exact poses whose
# hand sits at the grid node (x, y, z); synthesis blends the 8 surrounding examples
# trilinearly and then enforces limb lengths, which moves the hand off the target: the
# approximation error the paper's iterative optimisation removes.

UPPER, LOWER = 0.30, 0.28
ARM = Skeleton(["shoulder", "elbow", "hand"], [-1, 0, 1],
               [[0.0, 0.0, 0.0], [0.0, -UPPER, 0.0], [0.0, -LOWER, 0.0]])
LO = np.array([0.10, -0.15, 0.10])
HI = np.array([0.35, 0.15, 0.30])
COUNT = 3
SPACING = (HI - LO) / (COUNT - 1)


def _aim(v: NDArray[np.float64]) -> NDArray[np.float64]:
    """Quaternions turning the rest direction -Y onto the directions ``v (..., 3)``."""
    a = np.array([0.0, -1.0, 0.0])
    v = v / np.linalg.norm(v, axis=-1, keepdims=True)
    axis = np.cross(a, v)
    n = np.linalg.norm(axis, axis=-1, keepdims=True)
    angle = np.arccos(np.clip(v @ a, -1.0, 1.0))
    return np.asarray(quat.from_axis_angle(axis / np.maximum(n, 1e-12), angle), np.float64)


def arm_pose(hand: NDArray[np.float64]) -> Pose:
    """Analytic IK: the exact arm pose (..., 3, ...) with its hand at ``hand (..., 3)``."""
    d = np.linalg.norm(hand, axis=-1, keepdims=True)
    u = hand / d
    a = (UPPER**2 - LOWER**2 + d**2) / (2 * d)
    r = np.sqrt(UPPER**2 - a**2)
    down = np.array([0.0, -1.0, 0.0]) - np.sum(u * [0.0, -1.0, 0.0], -1, keepdims=True) * u
    elbow = a * u + r * down / np.linalg.norm(down, axis=-1, keepdims=True)
    pos = np.stack((np.zeros_like(hand), elbow, hand), axis=-2)
    q_upper, q_lower = _aim(elbow), _aim(hand - elbow)
    return Pose(pos, np.stack((q_upper, q_lower, q_lower), axis=-2))


NODES = np.stack(np.meshgrid(*(LO[k] + SPACING[k] * np.arange(COUNT) for k in range(3)),
                             indexing="ij"), axis=-1)            # (3, 3, 3, 3)
EXAMPLES = arm_pose(NODES)                                       # (3, 3, 3, S, ...)


def synthesize(params: NDArray[np.float64]) -> Pose:
    """Trilinear blend (plain numpy lerp) of the 8 examples around ``params (N, 3)``."""
    s = np.clip((params - LO) / SPACING, 0.0, COUNT - 1)
    i = np.minimum(np.floor(s).astype(int), COUNT - 2)
    u = s - i
    pos = np.zeros(params.shape[:-1] + (ARM.size, 3))
    ori = np.zeros(params.shape[:-1] + (ARM.size, 4))
    for corner in np.ndindex(2, 2, 2):
        c = np.array(corner)
        w = np.prod(np.where(c == 1, u, 1.0 - u), axis=-1)[:, None, None]
        ix, iy, iz = (i + c).T
        pos += w * EXAMPLES.positions[ix, iy, iz]
        ori += w * quat.align_hemisphere(EXAMPLES.orientations[ix, iy, iz],
                                         EXAMPLES.orientations[1, 1, 1])
    return enforce_limb_lengths(ARM, Pose(pos, quat.normalize(ori)))


def hand_model(params: NDArray[np.float64]) -> NDArray[np.float64]:
    return np.asarray(synthesize(params).positions[:, 2], np.float64)


def targets(n: int, seed: int) -> NDArray[np.float64]:
    rng = np.random.default_rng(seed)
    margin = 0.02
    return rng.uniform(LO + margin, HI - margin, size=(n, 3))


def test_examples_are_exact_at_the_nodes() -> None:
    np.testing.assert_allclose(hand_model(NODES.reshape(-1, 3)), NODES.reshape(-1, 3),
                               atol=1e-12)


def test_gauss_newton_hits_the_hand_target_below_1mm_in_5_iterations() -> None:
    tgt = targets(200, 0)
    direct = np.linalg.norm(hand_model(tgt) - tgt, axis=-1)
    assert np.median(direct) > 2e-3  # the direct computation really is approximate
    res = solve_params(hand_model, tgt, lower=LO, upper=HI, max_iter=5, tol=1e-4)
    assert np.all(res.residual < 1e-3)
    assert np.all(res.converged) and np.all(res.iterations <= 5)
    np.testing.assert_allclose(np.linalg.norm(hand_model(res.params) - tgt, axis=-1),
                               res.residual, atol=1e-12)
    assert np.all(res.params >= LO) and np.all(res.params <= HI)


# ----------------------------------------------------------------- the grid's own synthesis
# The same arm, but the grid parameters are joint angles (shoulder yaw about +Y, shoulder
# pitch about +X, elbow flexion about +X), radians: the hand is a nonlinear function of
# them (forward kinematics). The examples are the exact poses at the nodes of a coarse
# 3 x 3 x 3 grid; the model is the grid's own synthesis (``synthesize_pose`` / the
# ``FrameSampler``, slerp tree and lerps) followed by limb-length enforcement.

ANGLE_GRID = Grid((Axis("yaw", -0.6, 0.6, 3), Axis("pitch", 0.3, 1.5, 3),
                   Axis("elbow", 0.2, 1.4, 3)))
ANGLE_LO = np.array([a.lo for a in ANGLE_GRID.axes])
ANGLE_HI = np.array([a.hi for a in ANGLE_GRID.axes])


def arm_fk(angles: NDArray[np.float64]) -> Pose:
    """Forward kinematics of ``angles (..., 3)`` radians -> the exact arm Pose (..., 3, ...)."""
    y, x = np.array([0.0, 1.0, 0.0]), np.array([1.0, 0.0, 0.0])
    shoulder = quat.multiply(quat.from_axis_angle(y, angles[..., 0]),
                             quat.from_axis_angle(x, angles[..., 1]))
    elbow = quat.from_axis_angle(x, angles[..., 2])
    local = np.stack((shoulder, elbow, quat.identity(angles.shape[:-1], np.float64)), axis=-2)
    return forward(ARM, local, np.zeros(angles.shape[:-1] + (3,)))


def angle_family() -> MotionType:
    nodes = ANGLE_GRID.nodes()                                        # (3, 3, 3, 3)
    ex = arm_fk(nodes)
    g = ANGLE_GRID.shape
    return MotionType(name="arm-angles", kind="pose", grid=ANGLE_GRID,
                      positions=ex.positions.reshape(g + (1, ARM.size, 3)),
                      orientations=ex.orientations.reshape(g + (1, ARM.size, 4)),
                      durations=np.zeros(g + (0,), np.float32), boundaries=(0,),
                      displacement=np.zeros(g + (3,), np.float32), effectors=(2,))


@pytest.mark.parametrize("via", ["synthesize_pose-exact", "synthesize_pose-fast",
                                 "FrameSampler-exact"])
def test_solver_corrects_the_grids_own_synthesis_below_1mm(via: str) -> None:
    family = angle_family()
    sampler = FrameSampler([family])

    def model(x: NDArray[np.float64]) -> NDArray[np.float64]:
        if via.startswith("FrameSampler"):
            pose = sampler(np.zeros(len(x), int), x, np.zeros(len(x)), "exact")
        else:
            pose = synthesize_pose(family, x, via.split("-")[1])  # type: ignore[arg-type]
        return np.asarray(enforce_limb_lengths(ARM, pose).positions[:, 2], np.float64)

    rng = np.random.default_rng(7)
    truth = rng.uniform(ANGLE_LO + 0.05, ANGLE_HI - 0.05, size=(100, 3))
    tgt = np.asarray(arm_fk(truth).positions[:, 2], np.float64)
    # The examples come back exactly at the nodes, so the model is the grid's synthesis.
    nodes = ANGLE_GRID.nodes().reshape(-1, 3)
    np.testing.assert_allclose(model(nodes), arm_fk(nodes).positions[:, 2], atol=1e-6)
    # The direct computation (synthesize at the angles that would reach the target) misses.
    direct = np.linalg.norm(model(truth) - tgt, axis=-1)
    assert np.median(direct) > 2e-3, np.median(direct)
    res = solve_params(model, tgt, truth, ANGLE_LO, ANGLE_HI, max_iter=5, tol=1e-4)
    assert np.all(res.iterations <= 5)
    assert np.all(res.residual < 1e-3), res.residual.max()
    np.testing.assert_allclose(np.linalg.norm(model(res.params) - tgt, axis=-1),
                               res.residual, atol=1e-9)
    assert np.all(res.params >= ANGLE_LO) and np.all(res.params <= ANGLE_HI)


def test_broyden_hits_the_hand_target_below_1mm() -> None:
    tgt = targets(100, 1)
    res = solve_params(hand_model, tgt, tgt.copy(), LO, HI, max_iter=10, method="broyden")
    assert np.all(res.residual < 1e-3)
    direct = np.linalg.norm(hand_model(tgt) - tgt, axis=-1)
    assert np.all(res.residual <= direct)


def test_model_is_called_once_per_iteration_plus_p_for_the_jacobian() -> None:
    calls: list[int] = []

    def counted(x: NDArray[np.float64]) -> NDArray[np.float64]:
        calls.append(x.shape[0])
        return hand_model(x)

    tgt = targets(20, 2)
    res = solve_params(counted, tgt, max_iter=3, tol=1e-12)
    assert all(c == 20 for c in calls)  # always the whole batch
    assert len(calls) == 1 + 3 * (1 + 3)
    calls.clear()
    solve_params(counted, tgt, max_iter=3, tol=1e-12, method="broyden")
    assert len(calls) == 1 + 3 + 3
    assert np.all(res.iterations == 3)


def test_already_converged_problems_take_no_iterations() -> None:
    nodes = NODES.reshape(-1, 3)
    res = solve_params(hand_model, nodes)
    assert np.all(res.iterations == 0) and np.all(res.converged)
    np.testing.assert_array_equal(res.params, nodes)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 10_000), n=st.integers(1, 8))
def test_nonlinear_model_residual_never_increases(seed: int, n: int) -> None:
    rng = np.random.default_rng(seed)
    mix = np.array([[1.0, 0.3], [-0.2, 0.8], [0.1, 0.1]])

    def model(x: NDArray[np.float64]) -> NDArray[np.float64]:
        out: NDArray[np.float64] = np.tanh(x) @ mix.T + 0.05 * np.sin(3 * x[:, :1])
        return out

    truth = rng.uniform(-1, 1, size=(n, 2))
    tgt = model(truth)
    start = np.zeros((n, 2))
    res = solve_params(model, tgt, start, max_iter=20, tol=1e-8)
    initial = np.linalg.norm(model(start) - tgt, axis=-1)
    assert np.all(res.residual <= initial)
    assert np.all(res.converged)
    np.testing.assert_allclose(res.params, truth, atol=1e-5)


def test_bounds_clamp_the_parameters() -> None:
    tgt = np.array([[2.0, 0.5], [0.2, -3.0]])
    res = solve_params(lambda x: x, tgt, lower=[-1.0, -1.0], upper=[1.0, 1.0])
    np.testing.assert_allclose(res.params, [[1.0, 0.5], [0.2, -1.0]], atol=1e-9)
    assert not res.converged.any()
    np.testing.assert_allclose(res.residual, [1.0, 2.0], atol=1e-9)


def test_bad_input_errors() -> None:
    tgt = np.zeros((2, 3))
    with pytest.raises(ValueError, match=r"`target` to have shape \(N, m\)"):
        solve_params(hand_model, np.zeros(3))
    with pytest.raises(ValueError, match=r"`initial` to have shape \(2, p\)"):
        solve_params(hand_model, tgt, np.zeros((3, 3)))
    with pytest.raises(ValueError, match="finite"):
        solve_params(hand_model, np.full((2, 3), np.nan))
    with pytest.raises(ValueError, match=r"`lower` to have shape \(3,\)"):
        solve_params(hand_model, tgt, lower=[0.0, 0.0])
    with pytest.raises(ValueError, match="lower"):
        solve_params(hand_model, tgt, lower=[1.0, 1, 1], upper=[0.0, 0, 0])
    with pytest.raises(ValueError, match="method"):
        solve_params(hand_model, tgt, method="newton")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="tol"):
        solve_params(hand_model, tgt, tol=0.0)
    with pytest.raises(ValueError, match=r"model to return shape \(2, 3\)"):
        solve_params(lambda x: x[:, :2], tgt)
