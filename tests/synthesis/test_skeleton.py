"""synthesis.skeleton: validation, lookups, limbs, chains, freezing, equality."""

from __future__ import annotations

import numpy as np
import pytest

from synthesis.skeleton import Skeleton


def arm() -> Skeleton:
    """root -> spine -> (neck -> head), (shoulder -> elbow -> wrist), hip at the root's origin."""
    names = ["root", "hip", "spine", "neck", "head", "shoulder", "elbow", "wrist"]
    parents = [-1, 0, 0, 2, 3, 2, 5, 6]
    offsets = [[0.0, 1.0, 0.0],      # rest position of the root in model space
               [0.0, 0.0, 0.0],      # zero-length joint: no limb
               [0.0, 0.3, 0.0],
               [0.0, 0.25, 0.0],
               [0.0, 0.1, 0.0],
               [0.2, 0.2, 0.0],
               [0.3, 0.0, 0.0],
               [0.0, -0.25, 0.0]]
    return Skeleton(names, parents, offsets)


def test_basic_properties() -> None:
    s = arm()
    assert s.size == 8
    assert s.names[0] == "root"
    assert s.parents.dtype == np.intp and s.offsets.dtype == np.float64
    assert s.index("elbow") == 6
    np.testing.assert_allclose(s.lengths, [0, 0, 0.3, 0.25, 0.1, np.hypot(0.2, 0.2), 0.3, 0.25])
    # The root's offset is a position, not a limb; the zero-length hip implies none either.
    np.testing.assert_array_equal(s.limbs, [2, 3, 4, 5, 6, 7])


def test_children_and_chain() -> None:
    s = arm()
    assert s.children(0) == (1, 2)
    assert s.children(2) == (3, 5)
    assert s.children(7) == ()
    assert s.chain(0) == (0,)
    assert s.chain(7) == (0, 2, 5, 6, 7)
    assert s.chain(4) == (0, 2, 3, 4)


def test_unknown_name_lists_the_segments() -> None:
    with pytest.raises(KeyError, match="knee"):
        arm().index("knee")


def test_frozen_and_readonly() -> None:
    s = arm()
    with pytest.raises(ValueError, match="read-only"):
        s.offsets[0, 0] = 5.0
    with pytest.raises(ValueError, match="read-only"):
        s.parents[1] = 0
    with pytest.raises(AttributeError):
        s.names = ("x",)  # type: ignore[misc]
    # lengths is a fresh array each time, writable by its caller without harm.
    lengths = s.lengths
    lengths[:] = 0
    assert s.lengths[2] == pytest.approx(0.3)


def test_inputs_are_copied() -> None:
    offsets = np.array([[0.0, 0, 0], [0, 1, 0]])
    parents = np.array([-1, 0])
    s = Skeleton(["a", "b"], parents, offsets)
    offsets[1, 1] = 9.0
    parents[1] = 5
    assert s.offsets[1, 1] == 1.0 and s.parents[1] == 0


def test_equality_and_hash() -> None:
    a, b = arm(), arm()
    assert a == b and hash(a) == hash(b)
    assert len({a, b}) == 1
    other = Skeleton(a.names, a.parents, a.offsets * 2)
    assert a != other
    renamed = Skeleton(("r",) + a.names[1:], a.parents, a.offsets)
    assert a != renamed
    assert a != "not a skeleton"


def test_hash_agrees_with_eq_for_signed_zero() -> None:
    a = Skeleton(["r", "c"], [-1, 0], [[0.0, 0, 0], [0, 1, 0]])
    b = Skeleton(["r", "c"], [-1, 0], [[-0.0, 0, 0], [0, 1, 0]])
    assert a == b
    assert hash(a) == hash(b)


@pytest.mark.parametrize(
    ("names", "parents", "offsets", "message"),
    [
        ([], [], np.zeros((0, 3)), "at least one segment"),
        (["a", "a"], [-1, 0], np.zeros((2, 3)), "unique"),
        (["a", "b"], [-1], np.zeros((2, 3)), r"Expected `parents` to have shape \(2,\)"),
        (["a", "b"], [-1, 0], np.zeros((2, 2)), r"Expected `offsets` to have shape \(2, 3\)"),
        (["a", "b"], [0, 0], np.zeros((2, 3)), "depth-first"),
        (["a", "b"], [-1, 1], np.zeros((2, 3)), "depth-first"),
        (["a", "b", "c"], [-1, 2, 0], np.zeros((3, 3)), "depth-first"),
        (["a", "b"], [-1, -1], np.zeros((2, 3)), "depth-first"),
        (["a", "b"], [-1, 0], [[0, 0, 0], [np.nan, 0, 0]], "finite"),
    ],
)
def test_validation(names: list[str], parents: list[int], offsets: object,
                    message: str) -> None:
    with pytest.raises(ValueError, match=message):
        Skeleton(names, parents, offsets)  # type: ignore[arg-type]


def test_single_segment_skeleton() -> None:
    s = Skeleton(["root"], [-1], [[0.0, 0.9, 0.0]])
    assert s.size == 1
    np.testing.assert_array_equal(s.lengths, [0.0])
    assert s.limbs.shape == (0,)
    assert s.chain(0) == (0,) and s.children(0) == ()
