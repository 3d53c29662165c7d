"""Benchmark: the tick loop's CPU cost of collecting and encoding N changed avatars.

``python -m server.bench_tick [--avatars 2500] [--ticks 50] [--placed 0.1] [--json]``
fills a :class:`~server.world.World` with N avatars, then each round changes every
avatar's params (a share ``placed`` also moves) and times, per tick:

* **now**: ``World.collect_tick()`` + one ``protocol.pack_tick`` of the cached
  record bytes (what ``server.hub.Hub.tick`` does);
* **per-avatar reference**: the pre-cache algorithm on the same specs, measured in
  the same run: one pydantic ``model_copy`` per changed avatar to drop the
  unchanged placement/text, then ``protocol.encode_tick`` packing every record.

It also prints the cost of ``World.apply`` per update (paid once per message, when
the update arrives, and where the record is now encoded).  Both paths must produce
the same frame bytes; the benchmark checks that before timing.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from typing import Any

from protocol import Placement, Spec, SpecUpdate, encode_tick, pack_tick

from .world import World

__all__ = ["CATALOGUE", "main", "run"]

#: A catalogue with one 3-parameter motion (the issue's sizing case).
CATALOGUE: list[dict[str, Any]] = [{
    "index": 0, "name": "hand", "kind": "pose", "params": [
        {"name": n, "unit": "m", "lo": -1.0, "hi": 1.0, "count": 5, "periodic": False,
         "interpolation": "linear", "edge": "clamp"} for n in "xyz"],
}]


def _reference(specs: list[Spec], shown: dict[int, Spec], now: float) -> bytes:
    # The former World.collect_tick + Hub.tick: a model copy per avatar, then encode_tick.
    out: list[Spec] = []
    for spec in specs:
        prev = shown.get(spec.avatar)
        if prev is not None:
            same_place, same_text = prev.placement == spec.placement, prev.text == spec.text
            if same_place or same_text:
                spec = spec.model_copy(update={
                    "placement": None if same_place else spec.placement,
                    "text": None if same_text else spec.text,
                })
        out.append(spec)
    return encode_tick(now, out)


def run(avatars: int, ticks: int, placed: float) -> dict[str, float]:
    """Time ``ticks`` ticks of ``avatars`` changed avatars; returns medians in ms / us."""
    world = World(CATALOGUE, lambda: 100.0)
    ids = [world.join() for _ in range(avatars)]
    movers = set(ids[: round(placed * avatars)])

    def place(avatar: int, k: int) -> Placement:
        dx = 0.01 * k if avatar in movers else 0.0
        return Placement(x=(avatar % 100) * 0.5 + dx, z=(avatar // 100) * 0.5, heading=0.0)

    for a in ids:
        world.apply(a, SpecUpdate(motion=0, params=(0.0, 0.0, 0.0), t0=90.0, placement=place(a, 0)))
    world.collect_tick()
    shown: dict[int, Spec] = {a: s for a in ids if (s := world.spec(a)) is not None}
    now_ms: list[float] = []
    ref_ms: list[float] = []
    apply_us: list[float] = []
    size = 0
    for k in range(1, ticks + 1):
        updates = [SpecUpdate(motion=0, params=(0.001 * k, 0.2, -0.3), t0=90.0,
                              placement=place(a, k)) for a in ids]
        began = time.perf_counter()
        for a, update in zip(ids, updates, strict=True):
            world.apply(a, update)
        apply_us.append((time.perf_counter() - began) / avatars * 1e6)
        specs = [s for a in ids if (s := world.spec(a)) is not None]

        began = time.perf_counter()
        reference = _reference(specs, shown, 100.0)
        ref_ms.append((time.perf_counter() - began) * 1e3)

        began = time.perf_counter()
        frame = pack_tick(100.0, world.collect_tick())
        now_ms.append((time.perf_counter() - began) * 1e3)

        if frame != reference:
            raise AssertionError("cached records and the reference encode different ticks")
        shown = {s.avatar: s for s in specs}
        size = len(frame)
    now, ref = statistics.median(now_ms), statistics.median(ref_ms)
    return {"avatars": avatars, "ticks": ticks, "placed": placed, "frame_bytes": size,
            "collect_encode_ms": now, "reference_ms": ref, "speedup": ref / now,
            "apply_us_per_update": statistics.median(apply_us)}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m server.bench_tick", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--avatars", type=int, default=2500)
    p.add_argument("--ticks", type=int, default=50)
    p.add_argument("--placed", type=float, default=0.1,
                   help="share of avatars whose placement changes each tick")
    p.add_argument("--json", action="store_true")
    args = p.parse_args(argv)
    if args.avatars < 1 or args.ticks < 1 or not 0.0 <= args.placed <= 1.0:
        p.error("Expected --avatars >= 1, --ticks >= 1 and --placed in [0, 1]")
    result = run(args.avatars, args.ticks, args.placed)
    if args.json:
        print(json.dumps(result))
    else:
        print(f"tick of {result['avatars']} changed avatars ({result['frame_bytes']} B): "
              f"collect+encode {result['collect_encode_ms']:.3f} ms "
              f"(per-avatar reference {result['reference_ms']:.2f} ms, "
              f"{result['speedup']:.0f}x); apply {result['apply_us_per_update']:.1f} us/update")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
