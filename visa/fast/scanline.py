"""Scanline initializer (SI) and pixel coordinate calculator (PCC), inline
stages of the span loop; held against visa.scanline."""
from __future__ import annotations

from numba import njit

from .. import fixedpoint as fx

X_FRAC = fx.X_FRAC_BITS
X_HALF = fx.X_HALF
X_ONE = fx.X_ONE
Z_FRAC = fx.Z_FRAC_BITS
Z_FAR = fx.Z_FAR


@njit(cache=True, inline="always")
def span_ends(xl, xr, row, x0, y0, x1, y1):
    """SI step 1: the span's pixels [a, b) by the top-left rule, scissored
    to the renderer's region [x0, x1) x [y0, y1) (within the display; the
    full display unless a tile of a sort-first split): rows outside it are
    empty; a > b stays empty."""
    a = (xl - X_HALF + X_ONE - 1) >> X_FRAC
    b = (xr - X_HALF + X_ONE - 1) >> X_FRAC
    if a < x0:
        a = x0
    if b > x1:
        b = x1
    if row < y0 or row >= y1:
        b = a
    return a, b


@njit(cache=True, inline="always")
def lower_part_edges(long_left, xl, xr, dxl, dxr, xm, dxrl, dxll):
    """SI: after the upper part the short edge side switches to the lower
    short edge (start xm); returns (xl, xr, dxl, dxr)."""
    if long_left:
        return xl, xm, dxl, dxrl
    return xm, xr, dxll, dxr


@njit(cache=True, inline="always")
def z_index(z):
    """PCC z (Z_FRAC fraction bits) -> the Z-filter's u24, clamped."""
    zi = (z + (1 << (Z_FRAC - 1))) >> Z_FRAC
    if zi < 0:
        return 0
    if zi > Z_FAR:
        return Z_FAR
    return zi
