"""RGB pipeline: normal vector initializer (Algorithm 2) and normal vector
shader (Figure 6), paper sec. 3.3.  Scalar reference and table builders;
the fused fast path is visa.fast.normal_shader.

Initializer: N_m += dN/dy per scanline; N_l = N_m + (round(x_l) - x_ref) *
dN/dx.  Shader: N += dN/dx per pixel; the top 16 bits of each component
(s1.14) go to the Z-divider, which forms xn/zn and yn/zn as sign, 5-bit
exponent and an atan_bits mantissa; the arctan tables turn each quotient
into a reflectance-map cell index; one RM access gives the lightness.

Rim clamp (documented, tests/test_rm_addressing.py): zn is raised to at
least max(|xn|, |yn|) * tan(half a cell) (u0.16 factor, and at least 1
LSB), which covers zn -> 0 and zn < 0 behind a silhouette.  The larger
quotient then stays inside the edge cell and the ratio xn : yn is kept,
so the address lands on the rim cell in the direction of (xn, yn), never
on the far side and not on a corner the normal does not point to.
"""
from __future__ import annotations

import math

import numpy as np

from . import fixedpoint as fx


def path16(acc: int) -> int:
    """s1.30 accumulator -> s1.14 on the 16-bit shader path (saturating)."""
    v = acc >> fx.N_PATH_SHIFT
    return min(max(v, -(1 << 15)), (1 << 15) - 1)


def atan_table(rm_size: int, atan_bits: int) -> np.ndarray:
    """Cell index of arctan(q) for q = (1 + (m + 1/2) / 2^M) * 2^e, q > 0:
    (exponents, 2^M) int16; rows are e = Q_EXP_MIN .. Q_EXP_MAX."""
    e = np.arange(fx.Q_EXP_MIN, fx.Q_EXP_MAX + 1, dtype=np.float64)[:, None]
    m = np.arange(1 << atan_bits, dtype=np.float64)[None, :]
    q = (1.0 + (m + 0.5) / (1 << atan_bits)) * np.exp2(e)
    idx = np.floor((np.arctan(q) / np.pi + 0.5) * rm_size)
    return np.clip(idx, 0, rm_size - 1).astype(np.int16)


def divider(a: int, b: int, atan_bits: int):
    """Z-divider for a >= 0, b >= 1: (e, m) with a/b in [2^e, 2^(e+1)),
    m the mantissa fraction's top atan_bits; None if a/b < 2^Q_EXP_MIN."""
    if a == 0:
        return None
    e = a.bit_length() - b.bit_length()
    if (a << max(-e, 0)) < (b << max(e, 0)):
        e -= 1
    if e < fx.Q_EXP_MIN:
        return None
    if e > fx.Q_EXP_MAX:
        return fx.Q_EXP_MAX, (1 << atan_bits) - 1
    m = ((a << (atan_bits + max(-e, 0))) // (b << max(e, 0))) - (1 << atan_bits)
    return e, m


def angle_index(num: int, zn: int, table: np.ndarray, rm_size: int, atan_bits: int) -> int:
    """RM cell index of arctan(num / zn), zn >= ZN_MIN."""
    d = divider(abs(num), zn, atan_bits)
    if d is None:
        pos = rm_size // 2
    else:
        pos = int(table[d[0] - fx.Q_EXP_MIN, d[1]])
    if num < 0:
        # mirror: floor cells are antisymmetric about 0
        return rm_size - 1 - pos
    return pos


def zn_rim_factor(rm_size: int) -> int:
    """tan(half a map cell) as u0.16, the rim clamp's factor."""
    return int(round(math.tan(math.pi / (2 * rm_size)) * 65536))


def rim_clamp(xn: int, yn: int, zn: int, rm_size: int) -> int:
    zlo = max((max(abs(xn), abs(yn)) * zn_rim_factor(rm_size)) >> 16, fx.ZN_MIN)
    return max(zn, zlo)


def rm_address(n_acc, table: np.ndarray, rm_size: int, atan_bits: int) -> tuple[int, int]:
    """(row j from a2, column i from a1) for one normal accumulator triple."""
    xn, yn, zn = (path16(int(c)) for c in n_acc)
    zn = rim_clamp(xn, yn, zn, rm_size)
    i = angle_index(xn, zn, table, rm_size, atan_bits)
    j = angle_index(yn, zn, table, rm_size, atan_bits)
    return j, i


def normal_initializer(p: dict, spans):
    """Algorithm 2: start normal of each scanline from (row, a, b, dx0)."""
    nm = list(p["n"])
    for row, a, b, dx0 in spans:
        yield row, a, b, [nm[c] + dx0 * p["dndx"][c] for c in range(3)]
        for c in range(3):
            nm[c] += p["dndy"][c]
