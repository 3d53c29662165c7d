"""``--plot``: latency percentiles and downstream bandwidth over the measurement window.

Needs matplotlib (the optional ``plot`` extra); :func:`plot_report` raises a clear
RuntimeError without it.  Input is the report's ``series``: one row per second with
``t`` (s since the window began), ``p50``/``p95``/``p99``/``max`` (ms, that second's
latency samples) and ``bytes_in_per_s`` (all receivers together).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

__all__ = ["plot_report"]


def plot_report(report: Mapping[str, Any], path: Path) -> None:
    """Write a two-panel PNG of ``report["series"]`` to ``path``."""
    try:
        import matplotlib

        matplotlib.use("Agg")  # files only: no display needed
        import matplotlib.pyplot as plt
    except ModuleNotFoundError:
        raise RuntimeError("--plot needs matplotlib: pip install 'marionet[plot]'") from None
    rows = list(report.get("series", []))
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(9, 6.5), sharex=True)
    t = [r["t"] for r in rows]
    for key, style in (("p50", "-"), ("p95", "--"), ("p99", "-."), ("max", ":")):
        ax1.plot(t, [float("nan") if r[key] is None else r[key] for r in rows], style,
                 label=key)
    ax1.set_ylabel("latency, ms (send -> other clients)")
    ax1.legend(loc="upper right", ncol=4)
    ax1.grid(alpha=0.3)
    active = max(int(report.get("active_avatars", 0)), 1)
    receivers = max(int(report.get("measured_receivers", 0)), 1)
    per = [r["bytes_in_per_s"] / receivers / active for r in rows]
    ax2.plot(t, per, label="measured (spec stream)")
    ax2.axhline(50.0, color="grey", linestyle="--", label="target 50 B/s")
    ax2.set_ylabel("B/s per active avatar\nper receiver (wire)")
    ax2.set_xlabel("seconds into the window")
    ax2.grid(alpha=0.3)
    pose = report.get("pose_streaming_bytes_per_s")
    if pose:
        ax2.set_title(f"pose streaming (S={report.get('segments')}, 7 x float32, 30 Hz) "
                      f"would be {pose:,.0f} B/s: {report.get('spec_vs_pose_ratio') or 0:,.0f}x "
                      "more", fontsize=9)
    ax2.legend(loc="lower right")
    lat = report.get("latency_ms", {})
    fig.suptitle(f"avatar-loadtest: {report.get('clients')} clients, "
                 f"{report.get('duration_s', 0):.0f} s at {report.get('tick_hz', 0):g} Hz; "
                 f"p99 {lat.get('p99') or 0:.1f} ms, errors {report.get('errors')}",
                 fontsize=11)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
