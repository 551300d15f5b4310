"""Checkpoint support: what a stateful object's restore() uses to put a
saved array back (mannavisa/system/checkpoint.py writes and reads the
files).  A snapshot is a dict of plain values (int, float, str, bool,
bytes, lists, dicts with str keys) and numpy arrays."""
from __future__ import annotations

import numpy as np


def copy_into(dst: np.ndarray, src, what: str) -> None:
    """dst[...] = src, refusing another shape or dtype (a saved state
    from another display size or FCM width)."""
    src = np.asarray(src)
    if src.shape != dst.shape or src.dtype != dst.dtype:
        raise ValueError(f"{what}: saved {src.dtype}{list(src.shape)}, expected {dst.dtype}{list(dst.shape)}")
    dst[...] = src


def as_int(v, what: str) -> int:
    if type(v) is not int:
        raise ValueError(f"{what}: saved {type(v).__name__}, expected an integer")
    return v


def as_float(v, what: str) -> float:
    if type(v) not in (int, float):
        raise ValueError(f"{what}: saved {type(v).__name__}, expected a number")
    return float(v)
