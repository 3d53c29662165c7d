"""The status line counts the ticks that sent nothing, and the load test reads it."""

from __future__ import annotations

from client.loadtest.spawn import parse_status
from server.stats import Stats


def test_status_line_counts_empty_ticks_and_parses() -> None:
    stats = Stats(started=0.0)
    stats.tick(0.002, skipped=0, frames=1)
    stats.tick(0.001, skipped=2, frames=0)
    stats.tick(0.001, skipped=0, frames=0)
    line = stats.status_line(1.0, clients=3, live=3, avatars=2)
    assert "ticks=3 skipped=2 empty=2 " in line
    parsed = parse_status(line)
    assert parsed is not None
    assert (parsed["ticks"], parsed["skipped"], parsed["empty"]) == (3.0, 2.0, 2.0)
    assert parsed["tick_max_ms"] == 2.0
    # the window resets
    assert "ticks=0 skipped=0 empty=0 " in stats.status_line(2.0, 3, 3, 2)
    # a line from before the empty count still parses
    old = "tick=1.000/2.000 ms (mean/max) ticks=5 skipped=0 rejected=1"
    assert parse_status(old) == {"tick_mean_ms": 1.0, "tick_max_ms": 2.0, "ticks": 5.0,
                                 "skipped": 0.0, "empty": 0.0, "rejected": 1.0}
