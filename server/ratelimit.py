"""A token bucket: the per-connection message rate limit.

Each message takes one token; tokens refill at ``rate`` per second up to ``burst``.
Time is passed in explicitly (seconds, any monotonic clock) so the bucket is pure
and testable without sleeping.
"""

from __future__ import annotations

__all__ = ["TokenBucket"]


class TokenBucket:
    """Allow ``rate`` messages per second sustained, ``burst`` at once.

    ``rate``: tokens per second (> 0).  ``burst``: bucket capacity (>= 1).
    ``now``: the clock reading, seconds, at creation; the bucket starts full.
    """

    __slots__ = ("_last", "_tokens", "burst", "rate")

    def __init__(self, rate: float, burst: float, now: float) -> None:
        if not rate > 0:
            raise ValueError(f"Expected `rate` > 0, got {rate}")
        if not burst >= 1:
            raise ValueError(f"Expected `burst` >= 1, got {burst}")
        self.rate = float(rate)
        self.burst = float(burst)
        self._tokens = self.burst
        self._last = now

    def take(self, now: float, tokens: float = 1.0) -> bool:
        """Take ``tokens`` at time ``now`` (seconds); False (and nothing taken) if short."""
        # Refill from elapsed time rather than counting ticks: exact at any call rate.
        elapsed = max(0.0, now - self._last)
        self._last = max(self._last, now)
        self._tokens = min(self.burst, self._tokens + elapsed * self.rate)
        if self._tokens < tokens:
            return False
        self._tokens -= tokens
        return True

    @property
    def tokens(self) -> float:
        """Tokens left after the last ``take`` (not refilled until the next call)."""
        return self._tokens
