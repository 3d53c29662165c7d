"""Load-test measurements: a mergeable latency histogram and the per-process tick board.

**Latency scheme.** Every worker process plays senders and receivers, and all of them
read the same system-wide ``time.monotonic`` (CLOCK_MONOTONIC is one clock per machine
on Linux).  A sender notes ``(avatar, key) -> send time`` just before it writes a
SpecUpdate, where ``key`` is the update's bytes from ``motion`` through the params
(motion u8, t0 u32 ms, params as float16).  The server relays exactly those bytes in the
tick record (it re-encodes t0 and params without loss when they are in range and
float16-exact, which the behaviours guarantee), so a receiver recognises the record.
Since every receiver of a process gets the *same* tick bytes, the records of a tick are
scanned once per process (:class:`TickBoard`), and each receiver only notes its arrival
time.  When a tick is settled, latency samples are ``arrival - send`` for every
(receiver, record sent by this process) pair, histogrammed in one numpy call.  Updates
overwritten within the same tick by a newer one from the same avatar never appear; they
expire and are counted as ``superseded``, not as latency.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "LATENCY_EDGES_MS",
    "LogHistogram",
    "TickBoard",
    "scan_records",
]

#: Bin edges, milliseconds: 480 log-spaced bins from 0.01 ms to 100 s (3.4 % wide).
LATENCY_EDGES_MS: NDArray[np.float64] = np.geomspace(0.01, 1e5, 481)
_RECORD = struct.Struct("<HB")
# Most (receiver, record) latency pairs histogrammed per tick: beyond it the receivers
# are subsampled evenly (the max stays exact).
_MAX_PAIRS = 65536


@dataclass(slots=True)
class LogHistogram:
    """Counts of values (milliseconds) in :data:`LATENCY_EDGES_MS` bins, plus the exact max.

    Values below the first edge land in bin 0, above the last in the last bin.
    Histograms from several processes merge by adding counts.
    """

    counts: NDArray[np.int64] = field(
        default_factory=lambda: np.zeros(len(LATENCY_EDGES_MS) - 1, dtype=np.int64))
    max_ms: float = 0.0

    def add(self, values_ms: NDArray[np.float64]) -> None:
        """Count ``values_ms`` (n,) milliseconds."""
        if values_ms.size == 0:
            return
        idx = np.searchsorted(LATENCY_EDGES_MS, values_ms, side="right") - 1
        np.clip(idx, 0, len(self.counts) - 1, out=idx)
        self.counts += np.bincount(idx, minlength=len(self.counts))
        self.max_ms = max(self.max_ms, float(values_ms.max()))

    def merge(self, other: LogHistogram) -> None:
        """Add ``other``'s counts into this one."""
        self.counts += other.counts
        self.max_ms = max(self.max_ms, other.max_ms)

    @property
    def total(self) -> int:
        """Number of values counted."""
        return int(self.counts.sum())

    def percentile(self, q: float) -> float | None:
        """The ``q``-th percentile (0..100), milliseconds: the geometric centre of the bin
        holding it, capped at the exact max.  None when empty."""
        total = self.total
        if total == 0:
            return None
        rank = q / 100.0 * total
        i = int(np.searchsorted(np.cumsum(self.counts), max(rank, 1e-9), side="left"))
        i = min(i, len(self.counts) - 1)
        centre = float(np.sqrt(LATENCY_EDGES_MS[i] * LATENCY_EDGES_MS[i + 1]))
        return min(centre, self.max_ms)

    def to_list(self) -> list[int]:
        """Counts as plain ints (for pipes and JSON)."""
        return [int(c) for c in self.counts]

    @classmethod
    def from_counts(cls, counts: list[int] | NDArray[np.int64], max_ms: float) -> LogHistogram:
        """Rebuild from :meth:`to_list` output and the max."""
        return cls(np.asarray(counts, dtype=np.int64).copy(), float(max_ms))


def scan_records(body: bytes, pos: int) -> list[tuple[int, bytes]]:
    """``(avatar, key)`` of every record in a TickBatch struct ``body`` from ``pos``.

    ``key`` is the record's bytes from ``motion`` through the params (see the module
    docstring).  Stops quietly at a truncated record: the real decoder judges validity.
    """
    out: list[tuple[int, bytes]] = []
    end = len(body)
    while pos + 8 <= end:
        avatar, flags = _RECORD.unpack_from(body, pos)
        n = flags & 0x0F
        key_end = pos + 8 + 2 * n
        out.append((avatar, body[pos + 3:key_end]))
        nxt = key_end
        if flags & 0x10:
            nxt += 8
            if flags & 0x20:
                nxt += 4
        if flags & 0x40:
            if nxt >= end:
                break
            nxt += 1 + body[nxt]
        pos = nxt
    return out


@dataclass(slots=True)
class _Tick:
    first: float
    sends: NDArray[np.float64]
    arrivals: list[float]


class TickBoard:
    """One process's view of the ticks: records scanned once, arrivals noted per receiver.

    ``local``: avatar id -> True for avatars whose senders live in this process (their
    send times are in :attr:`pending`).  Times are ``time.monotonic`` seconds.
    """

    def __init__(self) -> None:
        self.pending: dict[tuple[int, bytes], float] = {}
        self.local: set[int] = set()
        self.latency = LogHistogram()
        self.window = LogHistogram()  # since the last progress report
        self.matched = 0
        self.superseded = 0
        self.distinct_ticks = 0
        self.tick_intervals: list[float] = []  # first arrival of tick k+1 - of tick k
        self.server_intervals: list[float] = []  # server_time(k+1) - server_time(k), s
        self._ticks: dict[bytes, _Tick] = {}
        self._last_first: float | None = None
        self._last_server_ms: int | None = None

    def sent(self, avatar: int, key: bytes, when: float) -> None:
        """A local sender wrote an update with ``key`` for ``avatar`` at ``when``."""
        self.pending[(avatar, key)] = when

    def arrived(self, head: bytes, body: bytes, start: int, when: float) -> None:
        """A receiver got the tick whose header bytes are ``head`` (kind + server time).

        ``body``: the TickBatch struct; records begin at ``start``.  Only the first
        receiver of a tick pays for the scan.
        """
        tick = self._ticks.get(head)
        if tick is None:
            tick = self._new_tick(head, body, start, when)
        tick.arrivals.append(when)

    def _new_tick(self, head: bytes, body: bytes, start: int, when: float) -> _Tick:
        sends: list[float] = []
        if self.local:
            pending, local = self.pending, self.local
            for avatar, key in scan_records(body, start):
                if avatar in local:
                    sent = pending.pop((avatar, key), None)
                    if sent is not None:
                        sends.append(sent)
        tick = _Tick(when, np.asarray(sends, dtype=np.float64), [])
        self._ticks[head] = tick
        self.distinct_ticks += 1
        if self._last_first is not None:
            self.tick_intervals.append(when - self._last_first)
        self._last_first = when
        server_ms = int.from_bytes(head[1:5], "little")
        if self._last_server_ms is not None:
            self.server_intervals.append(((server_ms - self._last_server_ms) % (1 << 32)) / 1e3)
        self._last_server_ms = server_ms
        return tick

    def settle(self, now: float, older_than: float = 0.5, expire: float = 5.0) -> None:
        """Histogram the latencies of ticks first seen before ``now - older_than`` and
        forget them; expire sends older than ``expire`` seconds as superseded."""
        done = [h for h, t in self._ticks.items() if t.first < now - older_than]
        for head in done:
            tick = self._ticks.pop(head)
            if tick.sends.size == 0 or not tick.arrivals:
                continue
            arrivals = np.asarray(tick.arrivals, dtype=np.float64)
            worst = (arrivals.max() - tick.sends.min()) * 1e3
            step = max(1, (arrivals.size * tick.sends.size) // _MAX_PAIRS)
            lat = ((arrivals[::step, None] - tick.sends[None, :]) * 1e3).ravel()
            for hist in (self.latency, self.window):
                hist.add(lat)
                hist.max_ms = max(hist.max_ms, float(worst))
            self.matched += int(tick.sends.size)
        stale = [k for k, t in self.pending.items() if t < now - expire]
        for k in stale:
            del self.pending[k]
        self.superseded += len(stale)
