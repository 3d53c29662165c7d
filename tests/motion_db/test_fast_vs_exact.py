"""The fast frame mode stays close to the exact interpolation tree on the demo data."""

from __future__ import annotations

from motion_db.accuracy import fast_vs_exact
from motion_db.demo import demo_database


def test_fast_mode_departs_little_from_exact_on_demo_data() -> None:
    figures = fast_vs_exact(demo_database(), n=200, seed=1)
    assert set(figures) == {m.name for m in demo_database().motions}
    for name, d in figures.items():
        # positions are the same weighted sum in both modes; orientations differ slightly
        assert d["position_max_mm"] < 0.01, name
        assert 0.0 < d["angle_max_deg"] < 3.0, name
        assert d["angle_mean_deg"] <= d["angle_max_deg"]
