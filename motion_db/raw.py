"""The raw clip: a BVH file's content as arrays, and its conversion to and from hybrid poses.

A :class:`RawClip` is what a BVH file says, in the file's own units and angles: the joint
tree, the rest offsets, each joint's channel layout and the channel values of every frame.
It is the offline "raw" type (ozz's ``RawAnimation``): validated once when made, frozen,
and turned into runtime data only by explicit conversions:

- :meth:`RawClip.to_pose` gives the paper's hybrid representation (absolute segment origins
  and absolute orientations, model space, metres after ``scale``) through
  :mod:`synthesis.kinematics`;
- :func:`from_pose` goes back: hybrid -> local joint rotations -> Euler angles in the
  template's channel order, ready for :func:`motion_db.bvh.write`.

Semantics follow Blender's BVH importer: rotation channels compose in the order listed
(``Zrotation Yrotation Xrotation`` is ``R = Rz Ry Rx``, angles in degrees); position channels
on a joint replace its OFFSET (a component with no channel is then 0).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from synthesis import kinematics
from synthesis.pose import Pose
from synthesis.skeleton import Skeleton

from .errors import ClipError

__all__ = ["CHANNEL_NAMES", "RawClip", "from_pose"]

# The six BVH channels, canonical spelling (files are matched case-insensitively).
CHANNEL_NAMES = ("Xposition", "Yposition", "Zposition", "Xrotation", "Yrotation", "Zrotation")
_AXES = "XYZ"


def _readonly(a: NDArray[np.generic]) -> NDArray[np.generic]:
    a = np.array(a, copy=True)
    a.setflags(write=False)
    return a


def _rotation_order(channels: tuple[str, ...]) -> str:
    """Three distinct axes: the listed rotation axes, then the missing ones (angle 0)."""
    listed = "".join(c[0] for c in channels if c.endswith("rotation"))
    return listed + "".join(a for a in _AXES if a not in listed)


@dataclass(frozen=True, eq=False)
class RawClip:
    """A BVH clip as arrays, in file units.

    names: S joint names, unique, depth-first (End Sites included, named ``<parent>_end``).
    parents: (S,) int, ``parents[0] == -1``, ``parents[i] < i``.
    offsets: (S, 3) file units, rest offset of each joint in its parent's frame.
    channels: S tuples of channel names from :data:`CHANNEL_NAMES`, in file order; the
        columns of ``values`` are these tuples concatenated.
    frame_time: seconds per frame (> 0).
    values: (F, C) float64, file units and degrees.
    end_sites: S bools, True for End Site leaves (written back as ``End Site``).
    """

    names: tuple[str, ...]
    parents: NDArray[np.intp]
    offsets: NDArray[np.float64]
    channels: tuple[tuple[str, ...], ...]
    frame_time: float
    values: NDArray[np.float64]
    end_sites: tuple[bool, ...] = field(default=())

    def __post_init__(self) -> None:
        names = tuple(str(n) for n in self.names)
        s = len(names)
        parents = np.asarray(self.parents, dtype=np.intp)
        offsets = np.asarray(self.offsets, dtype=np.float64)
        channels = tuple(tuple(str(c) for c in cs) for cs in self.channels)
        values = np.asarray(self.values, dtype=np.float64)
        end_sites = tuple(bool(e) for e in self.end_sites) if self.end_sites else (False,) * s
        if s == 0:
            raise ClipError("A clip needs at least one joint")
        bad_names = [n for n in names if not n or n != n.strip() or any(c in n for c in "{}\r\n")]
        if bad_names:
            raise ClipError(f"Joint names must be non-empty, without braces, line breaks or "
                            f"outer spaces, got {bad_names}")
        if len(set(names)) != s:
            dup = sorted({n for n in names if names.count(n) > 1})
            raise ClipError(f"Joint names must be unique, repeated: {dup}")
        if parents.shape != (s,) or offsets.shape != (s, 3):
            raise ClipError(f"Expected `parents` ({s},) and `offsets` ({s}, 3), "
                            f"got {parents.shape} and {offsets.shape}")
        if parents[0] != -1 or np.any(parents[1:] < 0) or np.any(parents[1:] >= np.arange(1, s)):
            raise ClipError("`parents` must be depth-first: parents[0] == -1, 0 <= parents[i] < i")
        if len(channels) != s or len(end_sites) != s:
            raise ClipError(f"Expected {s} channel layouts and end-site flags, "
                            f"got {len(channels)} and {len(end_sites)}")
        for name, cs, end in zip(names, channels, end_sites):
            bad = [c for c in cs if c not in CHANNEL_NAMES]
            if bad or len(set(cs)) != len(cs):
                raise ClipError(f"Joint {name!r}: channels must be distinct names from "
                                f"{CHANNEL_NAMES}, got {cs}")
            if end and cs:
                raise ClipError(f"End Site {name!r} cannot have channels")
        for i in np.flatnonzero(end_sites):
            if np.any(parents == i):
                raise ClipError(f"End Site {names[i]!r} cannot have children")
        width = sum(len(cs) for cs in channels)
        if values.ndim != 2 or values.shape[1] != width:
            raise ClipError(f"Expected `values` to have shape (F, {width}), got {values.shape}")
        if not (np.all(np.isfinite(offsets)) and np.all(np.isfinite(values))):
            raise ClipError("Expected `offsets` and `values` to be finite")
        frame_time = float(self.frame_time)
        if not (np.isfinite(frame_time) and frame_time > 0):
            raise ClipError(f"Expected `frame_time` > 0 seconds, got {self.frame_time}")
        object.__setattr__(self, "names", names)
        object.__setattr__(self, "parents", _readonly(parents))
        object.__setattr__(self, "offsets", _readonly(offsets))
        object.__setattr__(self, "channels", channels)
        object.__setattr__(self, "frame_time", frame_time)
        object.__setattr__(self, "values", _readonly(values))
        object.__setattr__(self, "end_sites", end_sites)

    # -- shape -------------------------------------------------------------------------

    @property
    def size(self) -> int:
        """Number of joints S (End Sites included)."""
        return len(self.names)

    @property
    def frame_count(self) -> int:
        """Number of frames F."""
        return int(self.values.shape[0])

    @property
    def duration(self) -> float:
        """Seconds from the first frame to the last: ``(F - 1) * frame_time`` (0 if F <= 1)."""
        return max(self.frame_count - 1, 0) * self.frame_time

    @property
    def columns(self) -> NDArray[np.intp]:
        """(S + 1,) start column of each joint's channels in ``values`` (last = C)."""
        return np.concatenate(([0], np.cumsum([len(cs) for cs in self.channels]))).astype(np.intp)

    def index(self, name: str) -> int:
        """Index of the joint called ``name``."""
        try:
            return self.names.index(name)
        except ValueError:
            raise KeyError(f"No joint named {name!r}; joints: {list(self.names)}") from None

    # -- derived clips -----------------------------------------------------------------

    def frames(self, start: int | None = None, stop: int | None = None,
               step: int | None = None) -> RawClip:
        """The clip restricted to frames ``start:stop:step`` (Python slice semantics).

        A ``step`` keeps ``frame_time``; use :meth:`with_frame_time` to match.
        """
        return self._replace(values=self.values[start:stop:step])

    def with_frame_time(self, frame_time: float) -> RawClip:
        """The same clip with another frame time in seconds (some files state a wrong one)."""
        return self._replace(frame_time=frame_time)

    def _replace(self, **changes: object) -> RawClip:
        fields: dict[str, object] = {
            "names": self.names, "parents": self.parents, "offsets": self.offsets,
            "channels": self.channels, "frame_time": self.frame_time, "values": self.values,
            "end_sites": self.end_sites}
        fields.update(changes)
        return RawClip(**fields)  # type: ignore[arg-type]

    # -- to the hybrid representation --------------------------------------------------

    def skeleton(self, scale: float = 1.0) -> Skeleton:
        """The rest skeleton, offsets in file units times ``scale`` (metres for the right scale)."""
        return Skeleton(self.names, self.parents, self.offsets * scale)

    def local_transforms(self, scale: float = 1.0) -> tuple[NDArray[np.float64],
                                                            NDArray[np.float64]]:
        """Per-frame local joint transforms.

        Returns ``(rotations (F, S, 4) unit quaternions xyzw, joint to parent frame;
        translations (F, S, 3) file units times scale, each joint's origin in its parent's
        frame)``: the OFFSET, or the position channels where the joint has any.
        """
        f, s = self.frame_count, self.size
        cols = self.columns
        translations = np.broadcast_to(self.offsets * scale, (f, s, 3)).copy()
        angles = np.zeros((f, s, 3))
        orders = []
        for j, cs in enumerate(self.channels):
            order = _rotation_order(cs)
            orders.append(order)
            if any(c.endswith("position") for c in cs):
                translations[:, j] = 0.0
            for k, c in enumerate(cs):
                column = self.values[:, cols[j] + k]
                if c.endswith("position"):
                    translations[:, j, _AXES.index(c[0])] = column * scale
                else:
                    angles[:, j, order.index(c[0])] = column
        rotations = np.empty((f, s, 4))
        radians = np.deg2rad(angles)
        # One vectorised Euler conversion per distinct order (CMU: one order for all).
        for order in sorted(set(orders)):
            joints = np.array([o == order for o in orders])
            rotations[:, joints] = kinematics.euler_to_quat(radians[:, joints], order)
        return rotations, translations

    def to_pose(self, scale: float = 1.0) -> tuple[Skeleton, Pose]:
        """The hybrid pose of every frame.

        scale: metres per file unit (CMU: 0.0254 / 0.45 = 0.056444).
        Returns ``(skeleton, pose)``: rest offsets in metres; ``pose.positions (F, S, 3)``
        absolute joint origins, metres, model space; ``pose.orientations (F, S, 4)`` absolute
        joint orientations (xyzw), float64.
        """
        skeleton = self.skeleton(scale)
        rotations, translations = self.local_transforms(scale)
        pose = kinematics.forward(skeleton, rotations, translations[:, 0], translations)
        return skeleton, pose


def from_pose(skeleton: Skeleton, pose: Pose, template: RawClip,
              frame_time: float | None = None, scale: float = 1.0) -> RawClip:
    """A raw clip that plays ``pose`` on ``template``'s joint tree and channel layout.

    skeleton: the skeleton of ``pose`` (same joint names as ``template``).
    pose: positions (F, S, 3) metres, model space; orientations (F, S, 4) xyzw, absolute.
    template: gives the hierarchy, OFFSETs and the channels (order) of every joint.
    frame_time: seconds per frame; ``None`` keeps the template's.
    scale: metres per file unit, as given to :meth:`RawClip.to_pose`.

    Each joint's rotation relative to its parent becomes Euler angles (degrees) in its
    channel order, unwrapped along time so no angle jumps by 360. Joints with position
    channels get their origin in the parent frame (divided by ``scale``); the others keep
    the template OFFSET, so a pose whose limb lengths differ from the template's is not
    reproduced exactly there (enforce limb lengths first).
    """
    if tuple(skeleton.names) != template.names or not np.array_equal(skeleton.parents,
                                                                     template.parents):
        raise ClipError("`skeleton` and `template` must have the same joints and parents")
    positions = np.asarray(pose.positions, dtype=np.float64)
    orientations = np.asarray(pose.orientations, dtype=np.float64)
    if positions.ndim != 3 or positions.shape[1] != template.size:
        raise ClipError(f"Expected `pose` of shape (F, {template.size}, 3), "
                        f"got {positions.shape}")
    if not (np.isfinite(scale) and scale > 0):
        raise ValueError(f"Expected `scale` > 0, got {scale}")
    # The written OFFSETs are the template's: a skeleton of other proportions (or a forgotten
    # `scale`) would silently move every joint without position channels.
    if not np.allclose(skeleton.offsets, template.offsets * scale, rtol=0.0, atol=1e-6):
        raise ClipError("`skeleton.offsets` differ from `template.offsets * scale`: pass the "
                        "skeleton from template.to_pose(scale) and the same `scale`")
    hybrid = Pose(positions, orientations)
    rotations, _ = kinematics.inverse(skeleton, hybrid)
    local = kinematics.local_offsets(skeleton, hybrid) / scale
    f = positions.shape[0]
    cols = template.columns
    values = np.zeros((f, int(cols[-1])))
    orders = [_rotation_order(cs) for cs in template.channels]
    angles = np.zeros((f, template.size, 3))
    for order in sorted(set(orders)):
        joints = np.array([o == order for o in orders])
        angles[:, joints] = kinematics.quat_to_euler(rotations[:, joints], order)
    # Adding 360 degrees to any one Euler angle leaves the rotation unchanged, so a per-channel
    # unwrap along time is exact and keeps curves in animation tools smooth.
    angles = np.rad2deg(np.unwrap(angles, axis=0)) if f else angles
    for j, cs in enumerate(template.channels):
        for k, c in enumerate(cs):
            if c.endswith("position"):
                values[:, cols[j] + k] = local[:, j, _AXES.index(c[0])]
            else:
                values[:, cols[j] + k] = angles[:, j, orders[j].index(c[0])]
    return RawClip(template.names, template.parents, template.offsets, template.channels,
                   template.frame_time if frame_time is None else frame_time, values,
                   template.end_sites)
