"""A pure copy of the world state: every avatar's current motion spec, no I/O, no clock.

The mirror is fed the events of a :class:`protocol.ClientSession` (snapshots, tick batches,
leaves) and resolves what the wire leaves implicit: a spec whose placement or text is
``None`` keeps the avatar's previous one, and ``t0`` (sent modulo 2^32 ms) is unwrapped
against a reference server time.

For cross-fades it keeps, per avatar, a short *fade chain*: the current spec with the server
time it took effect (``since``, the ``t0`` of the spec that started it), and up to
:data:`FADE_LEVELS` earlier specs, each with its own ``since``.  The animator shows level k
faded in over what levels k+1.. showed, so a switch in the middle of a fade fades on from
the blended pose, exactly as it was on screen.  When a push finds the chain full, the level
that weighs least in the pose shown at that instant is dropped (for clicks faster than the
fade, the previous click's barely begun fade), so the bound costs the least it can.  A new spec *continues* the current level
(replaces its spec, keeps ``since`` and the chain) when it is continuous with it by
construction: same motion and text, and either the same ``t0`` (params or placement only)
or a motion kind that ``client.continuity.continue_params`` keeps continuous (``pose``:
timeless, ``cyclic``: phase kept).  Anything else -- another motion, new text, a restart
of a segmented or path motion -- pushes a level and fades.  The chain is a pure function of
the specs applied, so every client (and an offline replay) fades the same way.

Besides the objects, the mirror maintains the specs as columns (one row per avatar, updated
in place per changed spec), so the animator reads every avatar's numbers with no Python
loop over avatars: :meth:`Mirror.columns` returns an immutable, id-sorted copy, cached until
the next change.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from protocol import (
    MAX_PARAMS,
    AvatarLeft,
    ClientEvent,
    Placement,
    Snapshot,
    SnapshotReceived,
    Spec,
    TickBatch,
    TickReceived,
    unwrap_time,
)

__all__ = ["BLEND_TIME", "CONTINUOUS_KINDS", "FADE_LEVELS", "AvatarState", "Columns", "Mirror",
           "resolve_spec"]

#: Earlier specs kept per avatar for cross-fades (the chain's depth below the current).
FADE_LEVELS = 3
#: Default cross-fade time between motions, seconds.
BLEND_TIME = 0.3
#: Motion kinds in which a same-motion spec with another ``t0`` is still continuous
#: (``continue_params`` keeps the pose: timeless pose families, phase-kept cycles).
CONTINUOUS_KINDS = frozenset({"pose", "cyclic"})

_ORIGIN = Placement(x=0.0, z=0.0, heading=0.0)
# Row layout of the placement columns: x, z, heading, vx, vz.
_PLACE = 5
# The column arrays of a Mirror: attribute, row shape, dtype.
_COLUMNS: tuple[tuple[str, tuple[int, ...], Any], ...] = (
    ("_motion", (), np.int64),
    ("_params", (MAX_PARAMS,), np.float64),
    ("_t0", (), np.float64),
    ("_place", (_PLACE,), np.float64),
    ("_since", (), np.float64),
    ("_has_prev", (), np.bool_),
    ("_prev_motion", (), np.int64),
    ("_prev_params", (MAX_PARAMS,), np.float64),
    ("_prev_t0", (), np.float64),
    ("_prev_place", (_PLACE,), np.float64),
    ("_chain_has", (FADE_LEVELS,), np.bool_),
    ("_chain_motion", (FADE_LEVELS,), np.int64),
    ("_chain_params", (FADE_LEVELS, MAX_PARAMS), np.float64),
    ("_chain_t0", (FADE_LEVELS,), np.float64),
    ("_chain_since", (FADE_LEVELS,), np.float64),
    ("_chain_place", (FADE_LEVELS, _PLACE), np.float64),
    ("_chain_texts", (FADE_LEVELS,), np.object_),
)


@dataclass(frozen=True, slots=True)
class AvatarState:
    """One avatar in the mirror.

    spec: current spec, placement and text always resolved (never None), t0 unwrapped.
    since: server time, seconds, at which the current level took effect (its fade start).
    chain: earlier levels, newest first, at most FADE_LEVELS: (resolved spec, since).
    """

    spec: Spec
    since: float
    chain: tuple[tuple[Spec, float], ...] = ()

    @property
    def previous(self) -> Spec | None:
        """The spec shown before the current level (the fade's source), or None."""
        return self.chain[0][0] if self.chain else None


@dataclass(frozen=True, eq=False)
class Columns:
    """Every avatar's spec as arrays, sorted by avatar id (N avatars, P = MAX_PARAMS).

    ids (N,) int64; motion (N,) int64; params (N, P) float64 (unused columns 0); t0 (N,)
    seconds, server time; place (N, 5) float64: x, z metres, heading radians about +Y,
    vx, vz m/s on the ground; since (N,) seconds, server time the current level took
    effect; has_prev (N,) bool; prev_motion, prev_params, prev_t0, prev_place: level 1 of
    the fade chain, the spec shown before (zeros where absent); texts (N,) the spec texts.

    The whole fade chain (L = FADE_LEVELS levels below the current, newest first):
    chain_has (N, L) bool; chain_motion (N, L); chain_params (N, L, P); chain_t0 (N, L) and
    chain_since (N, L) seconds *relative to* ``since`` (so shifting ``t0``, ``since`` and
    ``prev_t0`` shifts the whole chain); chain_place (N, L, 5); chain_texts (N, L) object
    array of str.  Every field but ``texts`` is an array with one row per avatar, so rows
    can be taken or concatenated field by field.  All arrays are read-only.
    """

    ids: NDArray[np.int64]
    motion: NDArray[np.int64]
    params: NDArray[np.float64]
    t0: NDArray[np.float64]
    place: NDArray[np.float64]
    since: NDArray[np.float64]
    has_prev: NDArray[np.bool_]
    prev_motion: NDArray[np.int64]
    prev_params: NDArray[np.float64]
    prev_t0: NDArray[np.float64]
    prev_place: NDArray[np.float64]
    texts: tuple[str, ...]
    chain_has: NDArray[np.bool_]
    chain_motion: NDArray[np.int64]
    chain_params: NDArray[np.float64]
    chain_t0: NDArray[np.float64]
    chain_since: NDArray[np.float64]
    chain_place: NDArray[np.float64]
    chain_texts: NDArray[np.object_]

    def __len__(self) -> int:
        return int(self.ids.shape[0])

    @property
    def levels(self) -> int:
        """Depth of the fade chain below the current spec."""
        return int(self.chain_has.shape[1])


def resolve_spec(spec: Spec, before: Spec | None, reference: float | None = None) -> Spec:
    """``spec`` with a None placement/text replaced by ``before``'s (or the origin and ""),
    and ``t0`` unwrapped to the value nearest ``reference`` (server time, seconds) if given."""
    update: dict[str, Any] = {}
    if spec.placement is None:
        update["placement"] = before.placement if before is not None else _ORIGIN
    if spec.text is None:
        update["text"] = before.text if before is not None else ""
    if reference is not None:
        t0 = unwrap_time(spec.t0, reference)
        if t0 != spec.t0:
            update["t0"] = max(0.0, t0)
    return spec.model_copy(update=update) if update else spec


def _place_row(spec: Spec) -> tuple[float, float, float, float, float]:
    p = spec.placement if spec.placement is not None else _ORIGIN
    return (p.x, p.z, p.heading, p.vx, p.vz)


class Mirror:
    """The client's copy of the world: avatar id -> :class:`AvatarState`.

    kinds: the motion kind of each wire motion index (``Animator.kinds``); it tells which
    same-motion specs are continuous (see the module docstring).  Without it, every
    same-motion, same-text spec is taken as continuous.  blend_time: the fade time,
    seconds, by which a full chain chooses the level to drop.  Mutated only through
    ``apply_*`` / ``remove`` / ``clear`` (each returns whether anything changed);
    ``version`` counts changes.  ``counts`` tallies what was applied.
    """

    def __init__(self, kinds: Sequence[str] | None = None,
                 blend_time: float = BLEND_TIME) -> None:
        self.kinds: tuple[str, ...] | None = tuple(kinds) if kinds is not None else None
        self.blend_time = float(blend_time)
        self._states: dict[int, AvatarState] = {}
        self._slot: dict[int, int] = {}
        self._ids: list[int] = []  # slot -> avatar id
        self._texts: list[str] = []  # slot -> spec text
        self._cap = 0
        self._motion: NDArray[np.int64]
        self._params: NDArray[np.float64]
        self._t0: NDArray[np.float64]
        self._place: NDArray[np.float64]
        self._since: NDArray[np.float64]
        self._has_prev: NDArray[np.bool_]
        self._prev_motion: NDArray[np.int64]
        self._prev_params: NDArray[np.float64]
        self._prev_t0: NDArray[np.float64]
        self._prev_place: NDArray[np.float64]
        self._chain_has: NDArray[np.bool_]
        self._chain_motion: NDArray[np.int64]
        self._chain_params: NDArray[np.float64]
        self._chain_t0: NDArray[np.float64]
        self._chain_since: NDArray[np.float64]
        self._chain_place: NDArray[np.float64]
        self._chain_texts: NDArray[np.object_]
        self._alloc(16)
        self.version = 0
        self.counts: dict[str, int] = {"specs": 0, "ticks": 0, "snapshots": 0, "leaves": 0}
        self._columns: Columns | None = None

    # --------------------------------------------------------------- queries

    def __len__(self) -> int:
        return len(self._states)

    def __contains__(self, avatar: object) -> bool:
        return avatar in self._states

    def __getitem__(self, avatar: int) -> AvatarState:
        return self._states[avatar]

    def __iter__(self) -> Iterator[int]:
        return iter(sorted(self._states))

    def get(self, avatar: int) -> AvatarState | None:
        """The state of ``avatar`` or None."""
        return self._states.get(avatar)

    @property
    def specs(self) -> dict[int, Spec]:
        """A new dict: avatar id -> current (resolved) spec, in id order."""
        return {a: self._states[a].spec for a in sorted(self._states)}

    # --------------------------------------------------------------- updates

    def apply_spec(self, spec: Spec, reference: float | None = None) -> bool:
        """Apply one spec (from a tick, a snapshot, or our own optimistic update).

        reference: estimated server time, seconds, used to unwrap ``t0``.  Returns False
        if the resolved spec equals the current one (e.g. the server echoing our own).
        """
        old = self._states.get(spec.avatar)
        current = old.spec if old is not None else None
        new = resolve_spec(spec, current, reference)
        if new == current:
            return False
        if old is None:
            state = AvatarState(new, new.t0)
        elif self.continues(old.spec, new):
            state = AvatarState(new, old.since, old.chain)
        else:
            chain = ((old.spec, old.since),) + old.chain
            state = AvatarState(new, new.t0, self._bounded(chain, new.t0))
        self._states[new.avatar] = state
        self._write(state)
        self.counts["specs"] += 1
        self._changed()
        return True

    def continues(self, old: Spec, new: Spec) -> bool:
        """Whether resolved ``new`` continues ``old`` without a fade (module docstring)."""
        if old.motion != new.motion or old.text != new.text:
            return False
        if old.t0 == new.t0 or self.kinds is None:
            return True
        kind = self.kinds[new.motion] if new.motion < len(self.kinds) else ""
        return kind in CONTINUOUS_KINDS

    def _bounded(self, chain: tuple[tuple[Spec, float], ...],
                 at: float) -> tuple[tuple[Spec, float], ...]:
        """``chain`` (newest first) cut to FADE_LEVELS by dropping the level of least
        weight in the pose shown at server time ``at`` (a pure function of the specs)."""
        if len(chain) <= FADE_LEVELS:
            return chain
        b = max(self.blend_time, 1e-9)
        weights, rest = [], 1.0
        for k, (_, since) in enumerate(chain):  # loop over levels (<= 4)
            u = min(max((at - since) / b, 0.0), 1.0)
            w = u * u * (3.0 - 2.0 * u) if k < len(chain) - 1 else 1.0
            weights.append(w * rest)
            rest *= 1.0 - w
        drop = min(range(len(chain)), key=lambda k: (weights[k], -k))
        return chain[:drop] + chain[drop + 1:]

    def apply_tick(self, batch: TickBatch, reference: float | None = None) -> int:
        """Apply every spec of a tick batch; returns how many changed an avatar."""
        self.counts["ticks"] += 1
        return sum(self.apply_spec(s, reference) for s in batch.specs)

    def apply_snapshot(self, snapshot: Snapshot, reference: float | None = None) -> int:
        """Apply one snapshot (or one part of a multi-part snapshot)."""
        self.counts["snapshots"] += 1
        return sum(self.apply_spec(s, reference) for s in snapshot.specs)

    def apply_specs(self, specs: Iterable[Spec], reference: float | None = None) -> int:
        """Apply several specs (an offline replay, a test); returns how many changed."""
        return sum(self.apply_spec(s, reference) for s in specs)

    def apply_event(self, event: ClientEvent, reference: float | None = None) -> bool:
        """Apply a session event if it concerns the world (others are ignored)."""
        if isinstance(event, TickReceived):
            return self.apply_tick(event.batch, reference) > 0
        if isinstance(event, SnapshotReceived):
            return self.apply_snapshot(event.snapshot, reference) > 0
        if isinstance(event, AvatarLeft):
            self.counts["leaves"] += 1
            return self.remove(event.avatar)
        return False

    def remove(self, avatar: int) -> bool:
        """Forget ``avatar`` (it left); returns whether it was known."""
        if self._states.pop(avatar, None) is None:
            return False
        slot = self._slot.pop(avatar)
        last = len(self._ids) - 1
        moved = self._ids.pop()
        if slot != last:  # keep rows dense: the last row fills the hole
            self._ids[slot] = moved
            self._slot[moved] = slot
            for arr in self._arrays():
                arr[slot] = arr[last]
            self._texts[slot] = self._texts[last]
        self._texts.pop()
        self._changed()
        return True

    def clear(self) -> None:
        """Forget every avatar (a new connection: its snapshot is the new truth)."""
        if self._states:
            self._states.clear()
            self._slot.clear()
            self._ids.clear()
            self._texts.clear()
            self._changed()

    # --------------------------------------------------------------- columns

    def columns(self) -> Columns:
        """Every avatar's spec as read-only arrays sorted by id (cached per version)."""
        if self._columns is None:
            n = len(self._ids)
            order = np.argsort(np.asarray(self._ids, dtype=np.int64), kind="stable")

            def take(a: NDArray[Any]) -> NDArray[Any]:
                out = a[:n][order]
                out.setflags(write=False)
                return out

            self._columns = Columns(
                ids=take(np.asarray(self._ids, dtype=np.int64)),
                motion=take(self._motion), params=take(self._params), t0=take(self._t0),
                place=take(self._place), since=take(self._since),
                has_prev=take(self._has_prev), prev_motion=take(self._prev_motion),
                prev_params=take(self._prev_params), prev_t0=take(self._prev_t0),
                prev_place=take(self._prev_place),
                texts=tuple(self._texts[i] for i in order.tolist()),
                chain_has=take(self._chain_has), chain_motion=take(self._chain_motion),
                chain_params=take(self._chain_params), chain_t0=take(self._chain_t0),
                chain_since=take(self._chain_since), chain_place=take(self._chain_place),
                chain_texts=take(self._chain_texts))
        return self._columns

    # -------------------------------------------------------------- internals

    def _alloc(self, cap: int) -> None:
        # Columns grow by doubling; rows [0, len) are live, the rest is spare.
        for name, shape, dtype in _COLUMNS:
            new = np.zeros((cap,) + shape, dtype=dtype)
            if new.dtype == np.object_:
                new.fill("")
            if self._cap:
                old = getattr(self, name)
                new[: old.shape[0]] = old
            setattr(self, name, new)
        self._cap = cap

    def _arrays(self) -> tuple[NDArray[Any], ...]:
        return tuple(getattr(self, name) for name, _, _ in _COLUMNS)

    def _write(self, state: AvatarState) -> None:
        avatar = state.spec.avatar
        slot = self._slot.get(avatar)
        if slot is None:
            slot = len(self._ids)
            if slot >= self._cap:
                self._alloc(2 * self._cap)
            self._ids.append(avatar)
            self._texts.append("")
            self._slot[avatar] = slot
        spec, prev = state.spec, state.previous
        self._motion[slot] = spec.motion
        self._params[slot] = 0.0
        self._params[slot, : len(spec.params)] = spec.params
        self._t0[slot] = spec.t0
        self._place[slot] = _place_row(spec)
        self._since[slot] = state.since
        self._texts[slot] = spec.text or ""
        self._has_prev[slot] = prev is not None
        self._prev_params[slot] = 0.0
        if prev is None:
            self._prev_motion[slot] = 0
            self._prev_t0[slot] = 0.0
            self._prev_place[slot] = 0.0
        else:
            self._prev_motion[slot] = prev.motion
            self._prev_params[slot, : len(prev.params)] = prev.params
            self._prev_t0[slot] = prev.t0
            self._prev_place[slot] = _place_row(prev)
        # The chain, times relative to since: a shift of the world in time moves it whole.
        self._chain_texts[slot] = ""
        self._chain_has[slot] = False
        self._chain_motion[slot] = 0
        self._chain_params[slot] = 0.0
        self._chain_t0[slot] = 0.0
        self._chain_since[slot] = 0.0
        self._chain_place[slot] = 0.0
        for k, (level, since) in enumerate(state.chain):  # loop over levels (<= 3)
            self._chain_has[slot, k] = True
            self._chain_motion[slot, k] = level.motion
            self._chain_params[slot, k, : len(level.params)] = level.params
            self._chain_t0[slot, k] = level.t0 - state.since
            self._chain_since[slot, k] = since - state.since
            self._chain_place[slot, k] = _place_row(level)
            self._chain_texts[slot, k] = level.text or ""

    def _changed(self) -> None:
        self.version += 1
        self._columns = None
