"""Fast path of MANNA stage 5, triangle setup and packing (numba, cache=True).

Held bit for bit against manna.setup.setup (fields, kept triangles,
statistics) and visa.paramset.pack (record bytes) by tests/test_fastpath.py.
One scalar pass over the triangles computes the parameter-set fields and,
for the default layout, writes the records; window coordinates beyond the
kernel's int64 range go to manna.setup.setup itself.
"""
from __future__ import annotations

import math
import sys

import numpy as np
from numba import njit

from visa import fixedpoint as fx
from visa import paramset
from visa.shading import METHODS

from ..setup import setup

SP = fx.SUBPIXEL_BITS
SUB = float(fx.SUBPIXEL)
HALF_SUB = fx.SUBPIXEL >> 1
XS = fx.X_FRAC_BITS - SP
X_FRAC = fx.X_FRAC_BITS
Z_FAR = float(fx.Z_FAR)
ZS = float(1 << fx.Z_FRAC_BITS)
NS = float(1 << fx.N_FRAC_BITS)
LO32 = -(1 << 31)
HI32 = (1 << 31) - 1
# field columns of the int64 output (normals: 3 columns each)
F_CTRL, F_Y0, F_N1, F_N2, F_XREF, F_XL, F_XR, F_XM, F_DXLU, F_DXRU, F_DXLL, F_DXRL, \
    F_Z, F_DZDX, F_DZDY, F_N, F_DNDX, F_DNDY = range(18)
NCOL = 24
_BIG_ENDIAN = sys.byteorder != "little"


@njit(cache=True, inline="always")
def _plane3(f0, f1, f2, ex1, ey1, ex2, ey2, d, ox, oy):
    """A value's plane over the triangle (manna.setup._plane, the same sums):
    (d/dx, d/dy, value at the reference pixel centre, offset (ox, oy) from
    vertex 0)."""
    a1 = f1 - f0
    a2 = f2 - f0
    sx = (a1 * ey2 - a2 * ey1) / d
    sy = (a2 * ex1 - a1 * ex2) / d
    return sx, sy, f0 + sx * ox + sy * oy


@njit(cache=True, inline="always")
def _row_ceil(ys):
    return -((HALF_SUB - ys) >> SP)


F52 = 1 << 52


@njit(cache=True, inline="always")
def _floordiv(a, b):
    """a // b (floor) for int64 a and b > 0, exactly.  Where both are below
    2^52 in magnitude they are exact in float64 and the correctly rounded
    a / b is within one of the quotient, which one remainder test fixes:
    a float division pipelines, an int64 one does not."""
    if -F52 < a < F52 and b < F52:
        q = np.int64(math.floor(a / b))
        r = a - q * b
        if r < 0:
            q -= 1
        elif r >= b:
            q += 1
        return q
    return a // b


@njit(cache=True, inline="always")
def _edge_x(xa, ya, xb, yb, row):
    dy = yb - ya
    if dy <= 0:
        return xa << XS
    yc = (row << SP) + HALF_SUB
    return (xa << XS) + _floordiv((((yc - ya) * (xb - xa)) << XS), dy)


@njit(cache=True, inline="always")
def _edge_slope(xa, ya, xb, yb):
    dy = yb - ya
    if dy <= 0:
        return 0
    num = (xb - xa) << X_FRAC
    return _floordiv(2 * num + dy, 2 * dy)


@njit(cache=True, inline="always")
def _clamp32(v):
    if v < LO32:
        return LO32
    if v > HI32:
        return HI32
    return v


@njit(cache=True, inline="always")
def _outside32(v):
    return 1 if (v < LO32 or v > HI32) else 0


@njit(cache=True, inline="always")
def _word(v):
    """The 32-bit register (two's complement) of a saturated field."""
    return _clamp32(v) & 0xFFFFFFFF


@njit(cache=True)
def _setup_loop(win, shade, width, height, gouraud, ctrl_base, pack, out, ok, hue16, sat8, rec,
                keep, cnt):
    """Parameter-set fields of each triangle (manna.setup.setup, scalar).
    pack False: the (saturated) fields into the rows of out, kept flags in
    ok.  pack True: the default-layout record of every kept triangle
    (visa.paramset.pack, as 24 little-endian 32-bit words; checksum: the
    16-bit sum of 16-bit words 2..47) at the next row of rec, its index in
    keep.  cnt: [saturated, degenerate, empty, normal_rescaled,
    gouraud_flat].  Returns how many were kept.  All scalar locals: no
    array goes through a call in the loop (each would cost a reference
    count pair per triangle)."""
    nsat = 0
    ndeg = 0
    nempty = 0
    nresc = 0
    nflat = 0
    m = 0
    for k in range(win.shape[0]):
        xs0 = np.int64(np.rint(win[k, 0, 0] * SUB))
        ys0 = np.int64(np.rint(win[k, 0, 1] * SUB))
        xs1 = np.int64(np.rint(win[k, 1, 0] * SUB))
        ys1 = np.int64(np.rint(win[k, 1, 1] * SUB))
        xs2 = np.int64(np.rint(win[k, 2, 0] * SUB))
        ys2 = np.int64(np.rint(win[k, 2, 1] * SUB))
        area2 = (xs1 - xs0) * (ys2 - ys0) - (xs2 - xs0) * (ys1 - ys0)
        good = area2 < 0
        if not good:
            ndeg += 1
        # stable sort of 3 keys (y, then x)
        ka = ys0 * (1 << 24) + xs0
        kb = ys1 * (1 << 24) + xs1
        kc = ys2 * (1 << 24) + xs2
        x0, y0, x1, y1, x2, y2 = xs0, ys0, xs1, ys1, xs2, ys2
        if kb < ka:
            x0, y0, x1, y1 = x1, y1, x0, y0
            ka, kb = kb, ka
        if kc < kb:
            x1, y1, x2, y2 = x2, y2, x1, y1
            kb, kc = kc, kb
            if kb < ka:
                x0, y0, x1, y1 = x1, y1, x0, y0
                ka, kb = kb, ka
        rf = min(max(_row_ceil(y0), 0), height)
        rm = min(max(_row_ceil(y1), 0), height)
        re = min(max(_row_ceil(y2), 0), height)
        n1 = rm - rf
        n2 = re - rm
        if n1 + n2 <= 0:
            nempty += 1
            good = False
        cross = (x1 - x0) * (y2 - y0) - (y1 - y0) * (x2 - x0)
        long_left = cross > 0
        xlong = _edge_x(x0, y0, x2, y2, rf)
        dlong = _edge_slope(x0, y0, x2, y2)
        xup = _edge_x(x0, y0, x1, y1, rf)
        dup = _edge_slope(x0, y0, x1, y1)
        xlow = _edge_x(x1, y1, x2, y2, rm)
        dlow = _edge_slope(x1, y1, x2, y2)
        if long_left:
            xl, xr, dxlu, dxru, dxll, dxrl = xlong, xup, dlong, dup, dlong, dlow
        else:
            xl, xr, dxlu, dxru, dxll, dxrl = xup, xlong, dup, dlong, dlow, dlong
        xref = min(max(x0 >> SP, 0), width - 1)
        # plane equations from the snapped vertices in their given order
        px0 = xs0 / SUB
        py0 = ys0 / SUB
        px1 = xs1 / SUB
        py1 = ys1 / SUB
        px2 = xs2 / SUB
        py2 = ys2 / SUB
        cx = xref + 0.5
        cy = rf + 0.5
        ex1 = px1 - px0
        ey1 = py1 - py0
        ex2 = px2 - px0
        ey2 = py2 - py0
        d = ex1 * ey2 - ex2 * ey1
        if d == 0:
            d = 1.0
        z0 = min(max(win[k, 0, 2], 0.0), 1.0) * Z_FAR
        z1 = min(max(win[k, 1, 2], 0.0), 1.0) * Z_FAR
        z2 = min(max(win[k, 2, 2], 0.0), 1.0) * Z_FAR
        ox, oy = cx - px0, cy - py0
        dzx, dzy, zref = _plane3(z0, z1, z2, ex1, ey1, ex2, ey2, d, ox, oy)
        iz = np.int64(np.rint(zref * ZS))
        idzx = np.int64(np.rint(dzx * ZS))
        idzy = np.int64(np.rint(dzy * ZS))
        sx0, sy0, sr0 = _plane3(shade[k, 0, 0], shade[k, 1, 0], shade[k, 2, 0], ex1, ey1, ex2, ey2, d, ox, oy)
        sx1, sy1, sr1 = _plane3(shade[k, 0, 1], shade[k, 1, 1], shade[k, 2, 1], ex1, ey1, ex2, ey2, d, ox, oy)
        sx2, sy2, sr2 = _plane3(shade[k, 0, 2], shade[k, 1, 2], shade[k, 2, 2], ex1, ey1, ex2, ey2, d, ox, oy)
        big = 0.0
        big = max(big, abs(sr0))
        big = max(big, abs(sr1))
        big = max(big, abs(sr2))
        big = max(big, abs(sx0))
        big = max(big, abs(sx1))
        big = max(big, abs(sx2))
        big = max(big, abs(sy0))
        big = max(big, abs(sy1))
        big = max(big, abs(sy2))
        if not gouraud:
            q = max(big, 1e-300) / 1.875
            mq, e = math.frexp(q)
            kk = e if mq > 0.5 else e - 1
            if kk > 0:
                nresc += 1
                sc = math.ldexp(1.0, -min(kk, 60))
                sr0 *= sc
                sx0 *= sc
                sy0 *= sc
                sr1 *= sc
                sx1 *= sc
                sy1 *= sc
                sr2 *= sc
                sx2 *= sc
                sy2 *= sc
        elif big > 1.875:
            nflat += 1
            sr0 = (shade[k, 0, 0] + shade[k, 1, 0] + shade[k, 2, 0]) / 3.0
            sr1 = (shade[k, 0, 1] + shade[k, 1, 1] + shade[k, 2, 1]) / 3.0
            sr2 = (shade[k, 0, 2] + shade[k, 1, 2] + shade[k, 2, 2]) / 3.0
            sx0 = 0.0
            sx1 = 0.0
            sx2 = 0.0
            sy0 = 0.0
            sy1 = 0.0
            sy2 = 0.0
        nr0 = np.int64(np.rint(sr0 * NS))
        nr1 = np.int64(np.rint(sr1 * NS))
        nr2 = np.int64(np.rint(sr2 * NS))
        nx0 = np.int64(np.rint(sx0 * NS))
        nx1 = np.int64(np.rint(sx1 * NS))
        nx2 = np.int64(np.rint(sx2 * NS))
        ny0 = np.int64(np.rint(sy0 * NS))
        ny1 = np.int64(np.rint(sy1 * NS))
        ny2 = np.int64(np.rint(sy2 * NS))
        nsat += (_outside32(iz) + _outside32(idzx) + _outside32(idzy)
                 + _outside32(nr0) + _outside32(nr1) + _outside32(nr2)
                 + _outside32(nx0) + _outside32(nx1) + _outside32(nx2)
                 + _outside32(ny0) + _outside32(ny1) + _outside32(ny2)
                 + _outside32(xl) + _outside32(xr) + _outside32(xlow) + _outside32(dxlu)
                 + _outside32(dxru) + _outside32(dxll) + _outside32(dxrl))
        ctrl = ctrl_base | (paramset.LONG_LEFT_BIT if long_left else 0)
        if not pack:
            ok[k] = good
            out[k, F_Z] = _clamp32(iz)
            out[k, F_DZDX] = _clamp32(idzx)
            out[k, F_DZDY] = _clamp32(idzy)
            out[k, F_N + 0] = _clamp32(nr0)
            out[k, F_N + 1] = _clamp32(nr1)
            out[k, F_N + 2] = _clamp32(nr2)
            out[k, F_N + 3] = _clamp32(nx0)
            out[k, F_N + 4] = _clamp32(nx1)
            out[k, F_N + 5] = _clamp32(nx2)
            out[k, F_N + 6] = _clamp32(ny0)
            out[k, F_N + 7] = _clamp32(ny1)
            out[k, F_N + 8] = _clamp32(ny2)
            out[k, F_XL] = _clamp32(xl)
            out[k, F_XR] = _clamp32(xr)
            out[k, F_XM] = _clamp32(xlow)
            out[k, F_DXLU] = _clamp32(dxlu)
            out[k, F_DXRU] = _clamp32(dxru)
            out[k, F_DXLL] = _clamp32(dxll)
            out[k, F_DXRL] = _clamp32(dxrl)
            out[k, F_Y0] = rf
            out[k, F_N1] = n1
            out[k, F_N2] = n2
            out[k, F_XREF] = xref
            out[k, F_CTRL] = ctrl
        elif good:
            # default layout (visa/paramset.py), 32-bit words: 1 ctrl, 2 hue
            # sat 0, 3 y0 n1, 4 n2 xref, 5..14 xl xr xm dxlu dxru dxll dxrl
            # z dzdx dzdy, 15..23 n dndx dndy
            w = (ctrl & 0xFFFFFFFF, hue16 | (sat8 << 16), (rf & 0xFFFF) | ((n1 & 0xFFFF) << 16),
                 (n2 & 0xFFFF) | ((xref & 0xFFFF) << 16),
                 _word(xl), _word(xr), _word(xlow), _word(dxlu), _word(dxru), _word(dxll),
                 _word(dxrl), _word(iz), _word(idzx), _word(idzy),
                 _word(nr0), _word(nr1), _word(nr2), _word(nx0), _word(nx1), _word(nx2),
                 _word(ny0), _word(ny1), _word(ny2))
            cs = 0
            for i in range(23):
                v = w[i]
                rec[m, i + 1] = v
                cs += (v & 0xFFFF) + (v >> 16)
            rec[m, 0] = 1 | (24 << 8) | ((cs & 0xFFFF) << 16)   # type, words, checksum
            keep[m] = k
            m += 1
    cnt[0] += nsat
    cnt[1] += ndeg
    cnt[2] += nempty
    cnt[3] += nresc
    cnt[4] += nflat
    return m


_NO_OUT = np.empty((0, NCOL), np.int64)
_NO_OK = np.empty(0, np.bool_)
_NO_REC = np.empty((0, 24), np.uint32)
_NO_KEEP = np.empty(0, np.int64)


def setup_kernel(win, shade, width, height, gouraud, ctrl_base, out, ok, cnt):
    """Parameter-set fields of each triangle (manna.setup.setup, scalar)
    into the rows of out (saturated to 32 bits), kept flags in ok.
    cnt: [saturated, degenerate, empty, normal_rescaled, gouraud_flat]."""
    _setup_loop(win, shade, width, height, gouraud, ctrl_base, False, out, ok, 0, 0, _NO_REC,
                _NO_KEEP, cnt)


def setup_pack_kernel(win, shade, width, height, gouraud, ctrl_base, hue16, sat8, rec, keep, cnt):
    """setup_kernel and the default-layout packing in one pass: the record
    of every kept triangle at the next row of rec (as 24 uint32 words),
    its index in keep; returns how many were kept."""
    return _setup_loop(win, shade, width, height, gouraud, ctrl_base, True, _NO_OUT, _NO_OK,
                       hue16, sat8, rec, keep, cnt)


@njit(cache=True)
def win_in_range(win):
    """(np.abs(win[:, :, :2]) < 2**17).all() (False on a NaN)."""
    for k in range(win.shape[0]):
        for j in range(3):
            for c in range(2):
                if not abs(win[k, j, c]) < 131072.0:
                    return False
    return True


def fast_setup(win, shade, *, width, height, mode, hue_deg, saturation, rm_index=0,
               coloured=False, buffer_half=0, layout="default", transp=0):
    """Drop-in for manna.setup.setup (same outputs)."""
    n = win.shape[0]
    stats = {"degenerate": 0, "saturated": 0, "empty": 0, "normal_rescaled": 0}
    if n == 0:
        return np.zeros((0, paramset.record_size(layout)), np.uint8), np.zeros(0, np.int64), stats
    win = np.ascontiguousarray(win, np.float64)
    if not win_in_range(win):
        # vertices beyond 2^17 px (never after clipping): the int64 kernel
        # could wrap; the numpy setup computes those edges exactly
        return setup(win, shade, width=width, height=height, mode=mode, hue_deg=hue_deg,
                     saturation=saturation, rm_index=rm_index, coloured=coloured,
                     buffer_half=buffer_half, layout=layout, transp=transp)
    shade = np.ascontiguousarray(shade, np.float64)
    cnt = np.zeros(5, np.int64)
    ctrl = (METHODS[mode].mode | (rm_index << paramset.RM_SHIFT) | paramset.ZTEST_BIT
            | paramset.ZWRITE_BIT | paramset.RGBWRITE_BIT | (paramset.BUF_BIT if buffer_half else 0)
            | (paramset.COLOURED_BIT if coloured else 0))
    hue16 = int(round((hue_deg % 360.0) / 360.0 * 65536)) & 0xFFFF
    sat8 = int(round(min(max(saturation, 0.0), 1.0) * 255))
    gouraud = METHODS[mode].planes == "absolute"    # fitted like Gouraud values
    if layout == "default":
        # records written straight from the fields (every byte), a row per
        # triangle, sliced to the kept ones
        rec32 = np.empty((n, 24), np.uint32)
        keep = np.empty(n, np.int64)
        m = setup_pack_kernel(win, shade, int(width), int(height), gouraud, ctrl, hue16, sat8,
                              rec32, keep, cnt)
        rec32, keep = rec32[:m], keep[:m]
        if _BIG_ENDIAN:
            rec32.byteswap(inplace=True)
        rec = rec32.view(np.uint8)
        transp = int(transp) & 0xFF
        if transp and m:
            # byte 11 (the high byte of 16-bit word 5): the kernel wrote 0
            rec[:, 11] = transp
            cs = rec.view(np.uint16)[:, 1]
            cs += np.uint16(transp << 8)        # mod 2^16, as the checksum
        out = None
    else:
        out = np.empty((n, NCOL), np.int64)      # setup_kernel writes every row
        ok = np.zeros(n, np.bool_)
        setup_kernel(win, shade, int(width), int(height), gouraud, ctrl, out, ok, cnt)
        keep = np.nonzero(ok)[0]
        m = len(keep)
    c_sat, c_deg, c_empty, c_resc, c_flat = cnt.tolist()
    stats["saturated"] = c_sat
    stats["degenerate"] = c_deg
    stats["empty"] = c_empty
    stats["normal_rescaled"] = c_resc
    if gouraud:
        stats["gouraud_flat"] = c_flat
    if out is None:
        return rec, keep, stats
    o = out[keep]
    f = {"ctrl": o[:, F_CTRL], "y0": o[:, F_Y0], "n1": o[:, F_N1], "n2": o[:, F_N2],
         "xref": o[:, F_XREF], "xl": o[:, F_XL], "xr": o[:, F_XR], "xm": o[:, F_XM],
         "dxlu": o[:, F_DXLU], "dxru": o[:, F_DXRU], "dxll": o[:, F_DXLL], "dxrl": o[:, F_DXRL],
         "z": o[:, F_Z], "dzdx": o[:, F_DZDX], "dzdy": o[:, F_DZDY],
         "n": o[:, F_N:F_N + 3], "dndx": o[:, F_N + 3:F_N + 6], "dndy": o[:, F_N + 6:F_N + 9],
         "hue": np.full(m, hue16, np.int64), "sat": np.full(m, sat8, np.int64),
         "transp": np.full(m, int(transp) & 0xFF, np.int64)}
    return paramset.pack(f, layout), keep, stats
