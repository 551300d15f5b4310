"""The texture unit's pixel stage on the numba path (cache=True): what
visa.texture does per pixel (its scalar reference), as one inlined call of
the span kernel (visa.fast.kernel).  Held to the reference bit for bit
(tests/test_texture.py)."""
from __future__ import annotations

from numba import njit

from .. import fixedpoint as fx
from ..texture import (D_BOFF, D_BH, D_BUMPK, D_BW, D_CH, D_COFF, D_CW, D_FILTER, D_WRAP,
                       FILTER_NEAREST, WRAP_REPEAT)

UVF = fx.TEX_UV_FRAC_BITS
DIV = fx.TEX_DIV_SHIFT
WB = fx.TEX_WEIGHT_BITS
BKF = fx.BUMP_K_FRAC_BITS


@njit(cache=True, inline="always")
def wrap_index(i, n, mode):
    if mode == WRAP_REPEAT:
        return i % n
    if i < 0:
        return 0
    if i >= n:
        return n - 1
    return i


@njit(cache=True, inline="always")
def bank(i, j, banks):
    if banks >= 4:
        return (i & 1) + 2 * (j & 1)
    if banks == 2:
        return i & 1
    return 0


@njit(cache=True)
def tex_pixel(words, desc, tid, planes, uoff, voff, x, row, xref, y0, affine, bump, banks,
              t_texel, bcount):
    """One pixel of parameter set k's texture record: returns (r, g, b,
    d1, d2, fetches, ps).  planes: (3, 3) [start, dx, dy] x [q, s, t];
    bump: the shading reads the RM (d1, d2 apply); bcount: (4,) scratch."""
    dr = row - y0
    dc = x - xref
    s = planes[0, 1] + dr * planes[2, 1] + dc * planes[1, 1]
    t = planes[0, 2] + dr * planes[2, 2] + dc * planes[1, 2]
    if affine:
        u = (s << DIV) >> fx.TEX_Q_FRAC_BITS
        v = (t << DIV) >> fx.TEX_Q_FRAC_BITS
    else:
        q = planes[0, 0] + dr * planes[2, 0] + dc * planes[1, 0]
        if q < 1:
            q = 1
        u = (s << DIV) // q
        v = (t << DIV) // q
    u += uoff << UVF
    v += voff << UVF
    for b in range(4):
        bcount[b] = 0
    nf = 0
    cr, cg, cb = 255, 255, 255
    wrap = desc[tid, D_WRAP]
    w = desc[tid, D_CW]
    if w > 0:
        h = desc[tid, D_CH]
        off = desc[tid, D_COFF]
        U = u * w
        V = v * h
        if desc[tid, D_FILTER] == FILTER_NEAREST:
            i = wrap_index(U >> UVF, w, wrap)
            j = wrap_index(V >> UVF, h, wrap)
            a = off + (h - 1 - j) * w + i
            cr, cg, cb = int(words[a, 0]), int(words[a, 1]), int(words[a, 2])
            bcount[bank(i, j, banks)] += 1
            nf += 1
        else:
            half = 1 << (UVF - 1)
            U -= half
            V -= half
            one = 1 << WB
            fu = (U >> (UVF - WB)) & (one - 1)
            fv = (V >> (UVF - WB)) & (one - 1)
            i0 = U >> UVF
            j0 = V >> UVF
            ar = 0
            ag = 0
            ab = 0
            for dj in range(2):
                j = wrap_index(j0 + dj, h, wrap)
                wv = fv if dj else one - fv
                for di in range(2):
                    i = wrap_index(i0 + di, w, wrap)
                    wu = fu if di else one - fu
                    a = off + (h - 1 - j) * w + i
                    ww = wu * wv
                    ar += int(words[a, 0]) * ww
                    ag += int(words[a, 1]) * ww
                    ab += int(words[a, 2]) * ww
                    bcount[bank(i, j, banks)] += 1
                    nf += 1
            r = 1 << (2 * WB - 1)
            cr = (ar + r) >> (2 * WB)
            cg = (ag + r) >> (2 * WB)
            cb = (ab + r) >> (2 * WB)
    d1 = 0
    d2 = 0
    bw = desc[tid, D_BW]
    if bump and bw > 0:
        bh = desc[tid, D_BH]
        boff = desc[tid, D_BOFF]
        i = wrap_index((u * bw) >> UVF, bw, wrap)
        j = wrap_index((v * bh) >> UVF, bh, wrap)
        hv = 0
        for m in range(4):
            ii = i + (1 if m == 0 else (-1 if m == 1 else 0))
            jj = j + (1 if m == 2 else (-1 if m == 3 else 0))
            ii = wrap_index(ii, bw, wrap)
            jj = wrap_index(jj, bh, wrap)
            val = int(words[boff + (bh - 1 - jj) * bw + ii, 3])
            if m == 0:
                hv = val
            elif m == 1:
                d1 = hv - val
            elif m == 2:
                hv = val
            else:
                d2 = hv - val
            bcount[bank(ii, jj, banks)] += 1
            nf += 1
        k = desc[tid, D_BUMPK]
        rr = 1 << (BKF - 1)
        d1 = (d1 * k + rr) >> BKF
        d2 = (d2 * k + rr) >> BKF
    mx = 0
    for b in range(4):
        if bcount[b] > mx:
            mx = bcount[b]
    return cr, cg, cb, d1, d2, nf, mx * t_texel


@njit(cache=True, inline="always")
def modulate(c, t):
    return (2 * c * t + 255) // 510
