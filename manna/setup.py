"""MANNA stage 5: triangle setup, window coordinates -> VISA parameter sets.

Vectorised over the batch; all arithmetic after the sub-pixel snap is
exact integer (widths in visa.fixedpoint), so an edge's x on a scanline is
a function of that edge alone and shared edges never crack.

Sampling: pixel centres at half-integers; a scanline (row r, centre
r + 0.5) belongs to a triangle when y_top <= r + 0.5 < y_bottom; a pixel
centre x + 0.5 belongs to a span when x_left <= x + 0.5 < x_right: the
top-left fill rule in the y-down window the images use.
"""
from __future__ import annotations


import numpy as np

from visa import fixedpoint as fx
from visa import paramset
from visa.shading import METHODS

SP = fx.SUBPIXEL_BITS


def _row_ceil(ys: np.ndarray) -> np.ndarray:
    """First row whose centre is at or below sub-pixel y: ceil((ys-128)/256)."""
    return -((-(ys - (fx.SUBPIXEL >> 1))) >> SP)


WIDE = 1 << 26          # sub-pixel units: 2^18 px


def _clamp64(v: int) -> int:
    """Exact value clamped into int64 (it saturates to 32 bits later)."""
    return max(min(v, (1 << 62)), -(1 << 62))


def _edge(xa, ya, xb, yb, row):
    """x (s15.16) of edge a->b (ya <= yb, sub-pixel ints) at the centre of
    `row`, and its slope per scanline (s15.16, rounded to nearest)."""
    dy = yb - ya
    dx = xb - xa
    safe = np.where(dy > 0, dy, 1)
    yc = (row << SP) + (fx.SUBPIXEL >> 1)
    # x = xa + (yc - ya) * dx / dy, in 1/65536 px; floor division is exact
    # integer arithmetic, the same for every triangle sharing the edge.
    scale = fx.X_FRAC_BITS - SP
    x = (xa << scale) + (((yc - ya) * dx) << scale) // safe
    num = dx << fx.X_FRAC_BITS
    slope = (2 * num + safe) // (2 * safe)
    # int64 holds these products for vertices within 2^18 px (clipped
    # geometry always is); beyond, compute exactly with Python integers
    # (then the registers saturate, counted): never a silent wrap
    huge = (np.abs(dx) >= WIDE) | (np.abs(yc - ya) >= WIDE) | (np.abs(xa) >= WIDE)
    if huge.any():
        for i in np.nonzero(huge & (dy > 0))[0].tolist():
            a_, y_, d_, s_ = int(xa[i]), int(yc[i] - ya[i]), int(dx[i]), int(safe[i])
            x[i] = _clamp64((a_ << scale) + ((y_ * d_) << scale) // s_)
            n_ = d_ << fx.X_FRAC_BITS
            slope[i] = _clamp64((2 * n_ + s_) // (2 * s_))
    x = np.where(dy > 0, x, xa << scale)
    slope = np.where(dy > 0, slope, 0)
    return x, slope


def _sat(v: np.ndarray, bits: int, counter: list) -> np.ndarray:
    lo, hi = fx.sat_range(bits)
    over = (v < lo) | (v > hi)
    if over.any():
        counter[0] += int(over.sum())
    return np.clip(v, lo, hi)


def screen_plane(xs, ys, f):
    """Screen-space plane of per-vertex values f (N,3[,C]) over pixel coords
    xs, ys (N,3) float: returns (f0 at vertex 0, df/dx, df/dy)."""
    x1 = xs[:, 1] - xs[:, 0]
    y1 = ys[:, 1] - ys[:, 0]
    x2 = xs[:, 2] - xs[:, 0]
    y2 = ys[:, 2] - ys[:, 0]
    d = x1 * y2 - x2 * y1
    d = np.where(d == 0, 1.0, d)
    f1 = f[:, 1] - f[:, 0]
    f2 = f[:, 2] - f[:, 0]
    if f.ndim == 3:
        d, x1, y1, x2, y2 = (a[:, None] for a in (d, x1, y1, x2, y2))
    a = (f1 * y2 - f2 * y1) / d
    b = (f2 * x1 - f1 * x2) / d
    return f[:, 0], a, b


def setup(win: np.ndarray, shade: np.ndarray, *, width: int, height: int,
          mode: str, hue_deg: float, saturation: float, rm_index: int = 0,
          coloured: bool = False, buffer_half: int = 0, layout: str = "default", transp: int = 0):
    """Compute the parameter sets of front-facing window-space triangles.

    win:   (N, 3, 4) x, y (down), depth 0..1, 1/w per vertex.
    shade: (N, 3, 3) the values the RGB pipeline interpolates (the
           method's visa.shading `interpolates`: eye-space normals,
           lightness R, G, B, or polar angles).
    mode:  the shading method (a name in visa.shading.METHODS): its
           hardware mode goes into the ctrl bits, its `planes` decides how
           overflowing planes are fitted.
    Returns (packed uint8 (M, size), keep index into the input (M,), stats).
    Triangles with no pixel centre inside (zero area, slivers between
    centres) are dropped here: they would cost link bytes for nothing.
    """
    stats = {"degenerate": 0, "saturated": 0, "empty": 0, "normal_rescaled": 0}
    n = win.shape[0]
    if n == 0:
        return np.zeros((0, paramset.record_size(layout)), np.uint8), np.zeros(0, np.int64), stats
    xs = np.rint(win[:, :, 0] * fx.SUBPIXEL).astype(np.int64)
    ys = np.rint(win[:, :, 1] * fx.SUBPIXEL).astype(np.int64)
    # facing in y-down window coords: front (CCW in GL's y-up) has area < 0
    area2 = ((xs[:, 1] - xs[:, 0]) * (ys[:, 2] - ys[:, 0])
             - (xs[:, 2] - xs[:, 0]) * (ys[:, 1] - ys[:, 0]))
    ok = area2 < 0
    stats["degenerate"] = int((~ok).sum())
    # sort vertices top to bottom (ties: left first) -> v0, v1, v2
    order = np.argsort(ys * (1 << 24) + xs, axis=1, kind="stable")
    r = np.arange(n)[:, None]
    sx, sy = xs[r, order], ys[r, order]
    x0, x1, x2 = sx[:, 0], sx[:, 1], sx[:, 2]
    y0, y1, y2 = sy[:, 0], sy[:, 1], sy[:, 2]
    rf = np.clip(_row_ceil(y0), 0, height)
    rm = np.clip(_row_ceil(y1), 0, height)
    re = np.clip(_row_ceil(y2), 0, height)
    n1 = rm - rf
    n2 = re - rm
    ok &= (n1 + n2) > 0
    stats["empty"] = int(((n1 + n2) <= 0).sum())
    # long edge v0->v2 is on the left when v1 lies right of it (y down)
    cross = (x1 - x0) * (y2 - y0) - (y1 - y0) * (x2 - x0)
    long_left = cross > 0
    xlong, dlong = _edge(x0, y0, x2, y2, rf)
    xup, dup = _edge(x0, y0, x1, y1, rf)
    xlow, dlow = _edge(x1, y1, x2, y2, rm)
    xl = np.where(long_left, xlong, xup)
    xr = np.where(long_left, xup, xlong)
    dxlu = np.where(long_left, dlong, dup)
    dxru = np.where(long_left, dup, dlong)
    dxll = np.where(long_left, dlong, dlow)
    dxrl = np.where(long_left, dlow, dlong)

    sat_count = [0]
    xref = np.clip(x0 >> SP, 0, width - 1)
    # plane reference: centre of pixel (xref, rf)
    px = xs.astype(np.float64) / fx.SUBPIXEL
    py = ys.astype(np.float64) / fx.SUBPIXEL
    cx = xref + 0.5
    cy = rf + 0.5
    # vertex 0 of the plane is the input vertex 0 (unsorted): evaluate there
    zq = np.clip(win[:, :, 2], 0.0, 1.0) * fx.Z_FAR
    z0, dzx, dzy = screen_plane(px, py, zq)
    zref = z0 + dzx * (cx - px[:, 0]) + dzy * (cy - py[:, 0])
    zs = float(1 << fx.Z_FRAC_BITS)
    f = {}
    f["z"] = _sat(np.rint(zref * zs).astype(np.int64), fx.Z_REG_BITS, sat_count)
    f["dzdx"] = _sat(np.rint(dzx * zs).astype(np.int64), fx.Z_REG_BITS, sat_count)
    f["dzdy"] = _sat(np.rint(dzy * zs).astype(np.int64), fx.Z_REG_BITS, sat_count)
    s0, sdx, sdy = screen_plane(px, py, shade)
    sref = s0 + sdx * (cx - px[:, 0])[:, None] + sdy * (cy - py[:, 0])[:, None]
    if METHODS[mode].planes == "direction":
        # Only the normal's direction matters to the shader (it forms xn/zn,
        # yn/zn), so a sliver whose normal planes would overflow s1.30 is
        # scaled by a power of two instead of saturated.
        big = np.maximum(np.abs(sref).max(axis=1),
                         np.maximum(np.abs(sdx).max(axis=1), np.abs(sdy).max(axis=1)))
        # k = ceil(log2(big / 1.875)), exactly (frexp, not a libm log2)
        m, e = np.frexp(np.maximum(big, 1e-300) / 1.875)
        k = np.where(m > 0.5, e, e - 1)
        scale = np.ldexp(1.0, -np.clip(k, 0, 60))[:, None]
        sref, sdx, sdy = sref * scale, sdx * scale, sdy * scale
        stats["normal_rescaled"] = int((k > 0).sum())
    else:
        # Gouraud lightness is absolute: a sliver whose planes would overflow
        # s1.30 is shaded flat with its mean vertex lightness (documented).
        big = np.maximum(np.abs(sref).max(axis=1),
                         np.maximum(np.abs(sdx).max(axis=1), np.abs(sdy).max(axis=1)))
        flat = big > 1.875
        if flat.any():
            sref = np.where(flat[:, None], shade.mean(axis=1), sref)
            sdx = np.where(flat[:, None], 0.0, sdx)
            sdy = np.where(flat[:, None], 0.0, sdy)
        stats["gouraud_flat"] = int(flat.sum())
    ns = float(1 << fx.N_FRAC_BITS)
    f["n"] = _sat(np.rint(sref * ns).astype(np.int64), fx.N_REG_BITS, sat_count)
    f["dndx"] = _sat(np.rint(sdx * ns).astype(np.int64), fx.N_REG_BITS, sat_count)
    f["dndy"] = _sat(np.rint(sdy * ns).astype(np.int64), fx.N_REG_BITS, sat_count)
    xb = fx.X_REG_BITS
    f["xl"], f["xr"] = _sat(xl, xb, sat_count), _sat(xr, xb, sat_count)
    f["xm"] = _sat(xlow, xb, sat_count)
    f["dxlu"], f["dxru"] = _sat(dxlu, xb, sat_count), _sat(dxru, xb, sat_count)
    f["dxll"], f["dxrl"] = _sat(dxll, xb, sat_count), _sat(dxrl, xb, sat_count)
    f["y0"], f["n1"], f["n2"] = rf, n1, n2
    f["xref"] = xref
    ctrl = (METHODS[mode].mode | (rm_index << paramset.RM_SHIFT) | paramset.ZTEST_BIT
            | paramset.ZWRITE_BIT | paramset.RGBWRITE_BIT | (paramset.BUF_BIT if buffer_half else 0)
            | (paramset.COLOURED_BIT if coloured else 0))
    f["ctrl"] = np.where(long_left, ctrl | paramset.LONG_LEFT_BIT, ctrl).astype(np.int64)
    f["hue"] = np.full(n, int(round((hue_deg % 360.0) / 360.0 * 65536)) & 0xFFFF, np.int64)
    f["sat"] = np.full(n, int(round(min(max(saturation, 0.0), 1.0) * 255)), np.int64)
    f["transp"] = np.full(n, int(transp) & 0xFF, np.int64)
    stats["saturated"] = sat_count[0]
    keep = np.nonzero(ok)[0]
    f = {k: v[keep] for k, v in f.items()}
    return paramset.pack(f, layout), keep, stats


def phong_side_data(win: np.ndarray, eye: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """Float64 per-triangle record for the reference shader (not charged on
    the link: it is not hardware).  (N, 3, 9): x, y (snapped, px), 1/w,
    eye position, eye normal."""
    out = np.empty(win.shape[:2] + (9,))
    out[:, :, 0] = np.rint(win[:, :, 0] * fx.SUBPIXEL) / fx.SUBPIXEL
    out[:, :, 1] = np.rint(win[:, :, 1] * fx.SUBPIXEL) / fx.SUBPIXEL
    out[:, :, 2] = win[:, :, 3]
    out[:, :, 3:6] = eye
    out[:, :, 6:9] = normal
    return out
