"""The accuracy report on the demo database: measured hand-placement errors within targets."""

from __future__ import annotations

import json

import numpy as np
import pytest

from motion_db.accuracy import format_report, hand_family, report
from motion_db.archive import loads
from motion_db.database import Database
from motion_db.demo import demo_database, demo_database_bytes

FIELDS = ("direct_mean_cm", "direct_max_cm", "enforced_mean_cm", "enforced_max_cm",
          "optimised_mean_mm", "optimised_max_mm", "joint_angle_mean_cm",
          "joint_angle_max_cm", "targets", "iterations_mean")


@pytest.fixture(scope="module")
def result() -> dict[str, object]:
    return report(demo_database())


def test_fields_are_present_and_plain_json(result: dict[str, object]) -> None:
    assert all(k in result for k in FIELDS)
    assert json.loads(json.dumps(result, allow_nan=False)) == result
    assert result["targets"] == 500 and result["motion"] == "hand"
    assert result["effector"] == "RightHandEnd"


def test_measured_errors_meet_the_targets(result: dict[str, float]) -> None:
    # A measured check on the demo grid (the brief's targets), not a timed test.
    assert result["direct_mean_cm"] <= 1.0 and result["direct_max_cm"] <= 3.0
    assert result["optimised_max_mm"] <= 1.0
    assert result["optimised_mean_mm"] <= result["optimised_max_mm"]
    # Enforcement alone moves the hand off the target; the optimisation brings it back.
    assert result["enforced_mean_cm"] > result["direct_mean_cm"]
    assert result["optimised_mean_mm"] / 10 < result["enforced_mean_cm"]
    assert 0 < result["iterations_mean"] <= 10
    # The hybrid representation beats blending local joint angles (the paper's claim),
    # even after enforcement restored its limb lengths (which joint angles keep by
    # construction): the fair comparison, as both poses then have rigid limbs.
    assert result["joint_angle_mean_cm"] > result["enforced_mean_cm"]
    assert result["joint_angle_max_cm"] > result["enforced_max_cm"]


def test_deterministic_and_seeded(result: dict[str, float]) -> None:
    again = report(demo_database())
    assert again == result
    small = report(demo_database(), n=40, seed=3)
    assert small["targets"] == 40 and small != report(demo_database(), n=40, seed=4)


def test_the_archived_database_gives_the_same_figures(result: dict[str, float]) -> None:
    back = report(loads(demo_database_bytes()), n=100)
    ref = report(demo_database(), n=100)
    for k in ("direct_mean_cm", "enforced_mean_cm", "joint_angle_mean_cm"):
        assert back[k] == pytest.approx(ref[k], abs=0.01)   # quantisation: < 0.1 mm
    assert back["optimised_max_mm"] <= 1.0


def test_format_report_is_a_table(result: dict[str, float]) -> None:
    text = format_report(result)
    assert "direct synthesis" in text and "local joint angles" in text
    assert f"{result['optimised_max_mm']:.3f}mm" in text
    # 8 lines of hand accuracy, then a heading and one line per motion type for fast vs exact
    assert len(text.splitlines()) == 8 + 1 + len(result["fast_vs_exact"])


def test_needs_a_hand_family() -> None:
    db = demo_database()
    no_hand = Database(db.skeleton, db.motions[2:3])
    with pytest.raises(ValueError, match="no hand-placement family"):
        report(no_hand)
    assert hand_family(db) is db.motion("hand")
    with pytest.raises(ValueError, match="integer >= 1"):
        report(db, n=0)
    assert np.isfinite(report(db, n=1)["direct_max_cm"])
