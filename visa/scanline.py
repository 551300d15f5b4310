"""XYZ pipeline: scanline initializer (SI) and pixel coordinate calculator
(PCC), paper sec. 3.2, Algorithm 1.  Plain scalar reference; the fused fast
path is visa.fast.scanline.

SI, four steps per scanline: (1) span ends from the edge registers,
round(x) by the top-left rule; (2) step 3 of Algorithm 2's twin for z:
z_l = z_m + (round(x_l) - x_ref) * dz/dx; (3) hand (y, x_l, x_r, z_l) to
the FIFO; (4) step the edges x += dx and z_m += dz/dy.  At the end of the
upper part the short edge register is reloaded with xm and its lower slope.
The PCC steps z += dz/dx along the span (y constant, x += 1).
"""
from __future__ import annotations

import operator
from collections import deque

from . import fixedpoint as fx
from . import paramset


def span_pixels(x_left: int, x_right: int, width: int) -> tuple[int, int]:
    """Pixels [a, b) whose centres lie in [x_left, x_right) (s15.16), i.e.
    a = ceil(x_left - 1/2), b = ceil(x_right - 1/2); scissored to the line."""
    a = (x_left - fx.X_HALF + fx.X_ONE - 1) >> fx.X_FRAC_BITS
    b = (x_right - fx.X_HALF + fx.X_ONE - 1) >> fx.X_FRAC_BITS
    return max(a, 0), min(b, width)


def check_region(width: int, height: int, x0, y0, x1, y1) -> tuple[int, int, int, int]:
    """A renderer's screen region (scissor) [x0, x1) x [y0, y1) in pixels,
    as ints; ValueError unless non-empty and within the display."""
    try:
        r = tuple(operator.index(v) for v in (x0, y0, x1, y1))
    except TypeError:
        r = None
    if r is None or not (0 <= r[0] < r[2] <= width and 0 <= r[1] < r[3] <= height):
        raise ValueError(f"region x0={x0}, y0={y0}, x1={x1}, y1={y1}: not a non-empty "
                         f"[x0, x1) x [y0, y1) within the {width}x{height} display")
    return r


def scanline_initializer(p: dict, width: int, height: int | None = None, region=None):
    """Yield (row, x_a, x_b, dx0) per scanline of one parameter set (scalar
    ints); dx0 = x_a - x_ref feeds step 3 of the normal vector initializer.
    With `height`, a row off the display has an empty span (x_a = x_b).
    region (x0, y0, x1, y1), within the display: the span is scissored to
    [x0, x1), rows outside [y0, y1) empty (a sort-first tile)."""
    ctrl = p["ctrl"]
    long_left = bool(ctrl & paramset.LONG_LEFT_BIT)
    xl, xr = p["xl"], p["xr"]
    dxl, dxr = p["dxlu"], p["dxru"]
    row = p["y0"]
    for part in (0, 1):
        if part == 1:
            if long_left:
                xr, dxr = p["xm"], p["dxrl"]
            else:
                xl, dxl = p["xm"], p["dxll"]
        for _ in range(p["n1"] if part == 0 else p["n2"]):
            a, b = span_pixels(xl, xr, width)
            if region is not None:
                a, b = max(a, region[0]), min(b, region[2])
                if not region[1] <= row < region[3]:
                    b = a
            if height is not None and not 0 <= row < height:
                b = a
            yield row, a, b, a - p["xref"]
            xl += dxl
            xr += dxr
            row += 1


def z_round(zacc: int) -> int:
    """s24.7 accumulator -> 24-bit z word, clamped to [0, Z_FAR]."""
    z = (zacc + (1 << (fx.Z_FRAC_BITS - 1))) >> fx.Z_FRAC_BITS
    return min(max(z, 0), fx.Z_FAR)


def pixel_coordinate_calculator(p: dict, width: int, fifo_depth: int = 16,
                                height: int | None = None, region=None):
    """Yield (x, y, z24) for every pixel of one parameter set, through a
    bounded FIFO between the SI and the PCC (order is preserved)."""
    fifo: deque = deque()
    si = scanline_initializer(p, width, height, region)
    zm = p["z"]
    done = False
    while not done or fifo:
        while not done and len(fifo) < fifo_depth:
            try:
                row, a, b, dx0 = next(si)
            except StopIteration:
                done = True
                break
            fifo.append((row, a, b, zm + dx0 * p["dzdx"]))
            zm += p["dzdy"]
        if fifo:
            row, a, b, z = fifo.popleft()
            for x in range(a, b):
                yield x, row, z_round(z)
                z += p["dzdx"]
