"""Transparency by screen door: the parameter set's transparency byte
picks an ordered-dither mask, and the pixels the mask removes are not
written at all (no z, no colour), the way hardware of the time made
surfaces transparent without reading the frame buffer back (no blending:
the Z-filter and the bank timing stay write-only).

The mask is the 4 x 4 ordered-dither (Bayer) matrix: transparency byte t
(0 opaque .. 255 invisible) gives level L = round(16 t / 255) of 0..16,
and the pixel (x, y) is removed when BAYER4[y mod 4][x mod 4] < L, so L
of every 16 pixels go and the rest are drawn opaque.  17 levels; the
removed pixels of a lower level are a subset of those of a higher one.

The mask is fixed to the screen: it does not move between frames (no
temporal dither, so a still transparent surface does not flicker) and is
the same in both stereo eyes.  A removed pixel still takes its pipeline
clock (the PCC generated it); it counts as hidden and as screened.
"""
from __future__ import annotations

import numpy as np
from numba import njit

#: Bayer's 4 x 4 ordered-dither thresholds 0..15, row-major [y][x]
BAYER4 = np.array([0, 8, 2, 10,
                   12, 4, 14, 6,
                   3, 11, 1, 9,
                   15, 7, 13, 5], np.int64)
LEVELS = 16


@njit(cache=True, inline="always")
def level(transp):
    """Mask level 0..16 of a transparency byte (the kernel's too)."""
    return (transp * LEVELS + 127) // 255


@njit(cache=True, inline="always")
def screened(lvl, x, y):
    """Is pixel (x, y) removed by the mask of level lvl?"""
    return BAYER4[(y & 3) * 4 + (x & 3)] < lvl


def coverage(transp: int) -> float:
    """Fraction of pixels drawn: 1 - level / 16."""
    return 1.0 - level(transp) / LEVELS
