"""The public edge of the per-frame samplers: one check of a batch of avatars.

``FrameSampler`` and ``PathSampler`` take the same three arrays per frame (which motion,
its parameters, the time since its start) and validate them once here, so kernels can
assume valid input.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["check_batch"]


def check_batch(index: ArrayLike, params: ArrayLike, time: ArrayLike, *, name: str,
                count: int, min_params: int
                ) -> tuple[NDArray[np.intp], NDArray[np.float64], NDArray[np.float64]]:
    """Validate one frame's batch of N avatars.

    index: (N,) integers in [0, count) (the argument is called ``name`` in messages);
    params: (N, P) finite floats with P >= ``min_params``; time: (N,) finite seconds.
    Returns them as intp, float64 and float64 arrays.
    """
    idx = np.asarray(index)
    if idx.ndim != 1:
        raise ValueError(f"Expected `{name}` to have shape (N,), got {idx.shape}")
    if idx.size and idx.dtype.kind not in "iu":
        raise TypeError(f"Expected `{name}` to be integers, got dtype {idx.dtype}")
    idx = idx.astype(np.intp)
    n = idx.shape[0]
    if np.any((idx < 0) | (idx >= count)):
        raise ValueError(f"Expected `{name}` indices in [0, {count})")
    prm = np.asarray(params, dtype=np.float64)
    if prm.ndim != 2 or prm.shape[0] != n or prm.shape[1] < min_params:
        raise ValueError(f"Expected `params` to have shape ({n}, P) with P >= {min_params}, "
                         f"got {prm.shape}")
    tm = np.asarray(time, dtype=np.float64)
    if tm.shape != (n,):
        raise ValueError(f"Expected `time` to have shape ({n},), got {tm.shape}")
    if not (np.all(np.isfinite(prm)) and np.all(np.isfinite(tm))):
        raise ValueError("Expected `params` and `time` to be finite")
    return idx, prm, tm
