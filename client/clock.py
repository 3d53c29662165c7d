"""Server clock estimation from Ping/Pong exchanges (NTP style, min-RTT filter).

Each exchange gives four stamps: ``t0`` client send, ``t1`` server receive, ``t2`` server
send, ``t3`` client receive.  Then

    offset     = ((t1 - t0) + (t2 - t3)) / 2      (server clock minus client clock)
    round_trip = (t3 - t0) - (t2 - t1)

The offset's error is at most half the asymmetry of the two network legs, which is bounded
by ``round_trip / 2``: the sample with the smallest round trip in a recent window is the
most trustworthy (queueing delay only ever adds), so that one is used.  The local clock is
monotonic (``time.monotonic``); wall clocks jump.

Schedule: a quick burst of pings when a connection opens (so a good estimate exists before
the first frame is drawn), then one every few seconds to follow drift and route changes.
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

__all__ = ["ClockSample", "ClockSync"]


@dataclass(frozen=True, slots=True)
class ClockSample:
    """One Ping/Pong exchange: ``offset`` and ``round_trip`` seconds, ``received`` local time."""

    offset: float
    round_trip: float
    received: float


class ClockSync:
    """Estimate of ``server clock - local clock`` from a window of ping samples.

    window: number of recent samples kept; the lowest round trip among them wins.
    burst: pings sent right after connecting, ``burst_interval`` seconds apart;
    interval: seconds between pings afterwards.  clock: the local monotonic clock,
    seconds (a parameter so tests can use a fake one).
    """

    def __init__(self, window: int = 16, burst: int = 5, burst_interval: float = 0.05,
                 interval: float = 2.0, clock: Callable[[], float] = time.monotonic) -> None:
        if window < 1:
            raise ValueError(f"Expected `window` >= 1, got {window}")
        if burst < 0 or burst_interval <= 0 or interval <= 0:
            raise ValueError("Expected `burst` >= 0 and positive `burst_interval`, `interval`")
        self.burst = burst
        self.burst_interval = burst_interval
        self.interval = interval
        self.clock = clock
        self._samples: deque[ClockSample] = deque(maxlen=window)
        self._seed: float | None = None
        self._best: ClockSample | None = None

    # ------------------------------------------------------------------ input

    def seed(self, server_time: float, local_time: float) -> None:
        """A first, rough estimate from a server timestamp (e.g. Welcome) received locally
        at ``local_time``; biased by the one-way delay, replaced by the first real sample."""
        self._seed = server_time - local_time

    def add(self, t0: float, t1: float, t2: float, t3: float) -> ClockSample:
        """Record one exchange (seconds: client send, server receive, server send, client
        receive) and return its sample.  Samples with a negative round trip are clamped
        to zero round trip (the clocks' resolution)."""
        offset = ((t1 - t0) + (t2 - t3)) / 2.0
        rtt = max(0.0, (t3 - t0) - (t2 - t1))
        sample = ClockSample(offset, rtt, t3)
        self._samples.append(sample)
        self._best = min(self._samples, key=lambda s: (s.round_trip, -s.received))
        return sample

    def reset(self) -> None:
        """Forget every sample (a new connection may reach another server clock)."""
        self._samples.clear()
        self._best = None
        self._seed = None

    # ----------------------------------------------------------------- output

    @property
    def synchronized(self) -> bool:
        """True once at least one Ping/Pong sample exists."""
        return self._best is not None

    @property
    def samples(self) -> int:
        """Number of samples in the window."""
        return len(self._samples)

    @property
    def offset(self) -> float:
        """Best estimate of server minus local clock, seconds (0 before any information)."""
        if self._best is not None:
            return self._best.offset
        return self._seed if self._seed is not None else 0.0

    @property
    def round_trip(self) -> float | None:
        """Round trip of the sample in use, seconds (None before the first sample)."""
        return self._best.round_trip if self._best is not None else None

    def server_time(self, local_now: float | None = None) -> float:
        """Estimated server clock, seconds, at local monotonic time ``local_now`` (default now)."""
        now = self.clock() if local_now is None else local_now
        return now + self.offset

    def next_ping_delay(self, sent: int) -> float:
        """Seconds to wait before the next ping when ``sent`` pings went out on this
        connection: the burst first, then the steady interval."""
        if sent == 0:
            return 0.0
        return self.burst_interval if sent < self.burst else self.interval
