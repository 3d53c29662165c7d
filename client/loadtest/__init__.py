"""``avatar-loadtest``: simulated clients against a real world server, and the report.

Most simulated clients are lean (:mod:`.receiver`: a hand-made WebSocket over asyncio, the
real protocol codec for what they send); a few are real synthesizing clients
(:mod:`.synth`).  Behaviours (:mod:`.behaviour`) make the traffic; :mod:`.worker` runs
many clients per process; :mod:`.report` merges the results and prices the same world as
pose streaming; :mod:`.cli` is the command.
"""

from __future__ import annotations

from .behaviour import BEHAVIOURS, MIX, Action, Behaviour, Catalogue, assign
from .metrics import LogHistogram, TickBoard, scan_records
from .receiver import LeanClient, connect_lean, fetch_database
from .report import aggregate, format_table, pricing
from .wsframe import FrameError, FrameParser, encode_frame

__all__ = [
    "BEHAVIOURS",
    "MIX",
    "Action",
    "Behaviour",
    "Catalogue",
    "FrameError",
    "FrameParser",
    "LeanClient",
    "LogHistogram",
    "TickBoard",
    "aggregate",
    "assign",
    "connect_lean",
    "encode_frame",
    "fetch_database",
    "format_table",
    "pricing",
    "scan_records",
]
