"""Reflectance-map addressing (visa.normal_shader, fast path visa.fast.normal_shader):
Z-divider + arctan tables against the exact cell of arctan, the mirror for
negative quotients, the zn clamp at silhouettes (a1, a2 -> +-90 degrees,
zn -> 0, zn < 0) and the fast path's angle_index against the scalar one."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numba import njit

from conftest import Scene, small_cfg
from visa import fixedpoint as fx
from visa.fast import normal_shader as K
from visa import paramset as ps
from visa.normal_shader import (rim_clamp, angle_index, atan_table, divider, normal_initializer, path16,
                                rm_address)
from visa.reference import ReferenceVisa
from visa.renderer import FastVisa
from visa.scanline import scanline_initializer

HYP = settings(max_examples=200, deadline=None, derandomize=True, database=None)
ONE = 1 << fx.N_FRAC_BITS            # 1.0 in the s1.30 accumulators
P16_MAX = (1 << 15) - 1


def kernel_indices(nums, zns, tab, rm_size, atan_bits):
    runs, centre_hi = K.atan_runs(tab, rm_size)
    return _kernel_indices(nums, zns, tab.reshape(-1), atan_bits, runs, centre_hi, rm_size)


@njit(cache=False)
def _kernel_indices(nums, zns, flat, atan_bits, runs, centre_hi, rm_size):
    out = np.empty(nums.shape[0], np.int64)
    for k in range(nums.shape[0]):
        out[k] = K.angle_index(nums[k], zns[k], flat, atan_bits, runs, centre_hi, rm_size)
    return out


def exact_cell(num: int, zn: int, rm_size: int) -> int:
    return min(max(math.floor((math.atan(num / zn) / math.pi + 0.5) * rm_size), 0), rm_size - 1)


def samples(rng, n):
    """(num, zn) on the 16-bit path: uniform, log-uniform quotients over
    2^-15 .. 2^15, and the edges of the range."""
    nums = rng.integers(-(1 << 15), 1 << 15, n)
    zns = rng.integers(fx.ZN_MIN, 1 << 15, n)
    e = rng.uniform(-15, 15, n)
    zl = rng.integers(1, 1 << 15, n)
    nl = np.clip(np.rint(zl * np.exp2(e)), 1, 1 << 15).astype(np.int64) * rng.choice([-1, 1], n)
    edge_n = np.array([0, 1, -1, P16_MAX, -P16_MAX, -(1 << 15), 1 << 14, -(1 << 14), 3, 1000, P16_MAX, 1])
    edge_z = np.array([1, 1, 1, 1, 1, 1, 1 << 14, 1 << 14, P16_MAX, P16_MAX, P16_MAX, P16_MAX])
    num = np.concatenate([nums, nl, edge_n])
    zn = np.concatenate([zns, zl, edge_z])
    keep = num != (1 << 15)                  # -2^15 is a 16-bit value, +2^15 is not
    return num[keep], zn[keep]


@pytest.mark.parametrize("rm_size", [45, 180, 720])
@pytest.mark.parametrize("atan_bits", [6, 7, 8, 9, 10, 11, 12])
def test_cell_within_one_of_exact_and_kernel_equals_scalar(rm_size, atan_bits):
    rng = np.random.default_rng(rm_size * 100 + atan_bits)
    tab = atan_table(rm_size, atan_bits)
    num, zn = samples(rng, 700)
    got = np.array([angle_index(int(a), int(b), tab, rm_size, atan_bits) for a, b in zip(num, zn)])
    want = np.array([exact_cell(int(a), int(b), rm_size) for a, b in zip(num, zn)])
    err = np.abs(got - want)
    assert err.max() <= 1, f"q = {num[err.argmax()]}/{zn[err.argmax()]}: cell {got[err.argmax()]}, exact {want[err.argmax()]}"
    assert got.min() >= 0 and got.max() <= rm_size - 1
    # the fast path, compiled, gives the very same cells
    fast = kernel_indices(num.astype(np.int64), zn.astype(np.int64), tab, rm_size, atan_bits)
    assert np.array_equal(fast, got)
    # and so does its Python source
    runs, centre_hi = K.atan_runs(tab, rm_size)
    for a, b, g in list(zip(num, zn, got))[:100]:
        assert K.angle_index.py_func(int(a), int(b), tab.reshape(-1), atan_bits, runs, centre_hi, rm_size) == g


def test_within_one_cell_needs_enough_mantissa_bits():
    """The bound above is a property of the table, not of the test: at 4
    mantissa bits a 720-cell map is off by more than one cell near 45 deg."""
    tab = atan_table(720, 4)
    errs = [abs(angle_index(n, 1000, tab, 720, 4) - exact_cell(n, 1000, 720)) for n in range(900, 1100)]
    assert max(errs) >= 2


@pytest.mark.parametrize("rm_size", [45, 180, 720])
def test_exhaustive_sweep_kernel_equals_scalar(rm_size):
    """Every 16-bit numerator at a few zn, compiled fast path vs scalar."""
    tab = atan_table(rm_size, 10)
    nums = np.arange(-(1 << 15), 1 << 15, 7, dtype=np.int64)
    for zn in (1, 2, 3, 181, 4096, 16384, P16_MAX):
        zs = np.full_like(nums, zn)
        fast = kernel_indices(nums, zs, tab, rm_size, 10)
        scalar = [angle_index(int(a), zn, tab, rm_size, 10) for a in nums[::13]]
        assert np.array_equal(fast[::13], scalar)
        assert (np.diff(fast) >= 0).all(), "cell index not monotone in the numerator"


@HYP
@given(st.integers(1, P16_MAX), st.integers(fx.ZN_MIN, P16_MAX),
       st.sampled_from([45, 90, 180, 360, 720]), st.integers(6, 12))
def test_mirror_for_negative_quotients(num, zn, rm_size, bits):
    tab = atan_table(rm_size, bits)
    pos = angle_index(num, zn, tab, rm_size, bits)
    neg = angle_index(-num, zn, tab, rm_size, bits)
    assert neg == rm_size - 1 - pos
    assert pos >= rm_size // 2 and neg <= rm_size - 1 - rm_size // 2
    assert angle_index(0, zn, tab, rm_size, bits) == rm_size // 2


def test_divider_exponent_and_mantissa():
    assert divider(0, 5, 10) is None
    assert divider(1, 1, 10) == (0, 0)
    assert divider(3, 2, 10) == (0, 512)            # 1.5 = 2^0 * (1 + 512/1024)
    assert divider(5, 1, 10) == (2, 256)            # 5 = 2^2 * 1.25
    assert divider(1, 3, 10) == (-2, 341)           # 1/3 = 2^-2 * 1.333 -> floor(0.333 * 1024)
    assert divider(P16_MAX, 1, 10)[0] == 14
    assert divider(1, P16_MAX, 10)[0] == -15


# --- the clamp: a1, a2 near +-90 deg, zn -> 0 and zn < 0 ------------------------

@pytest.mark.parametrize("rm_size", [45, 180, 720])
@pytest.mark.parametrize("zn_acc", [ONE >> 3, 1 << 16, 1 << 14, 1, 0, -1, -(1 << 14), -(ONE >> 2), -ONE,
                                    -2 * ONE, 1 << 40, -(1 << 40)])
def test_clamp_keeps_the_side_of_xn_yn(rm_size, zn_acc):
    tab = atan_table(rm_size, 10)
    half = rm_size // 2
    for xn in (ONE, -ONE, ONE // 2, -ONE // 3, 1 << 16, -(1 << 16), 0, 1 << 33, -(1 << 33)):
        for yn in (ONE, -ONE // 5, 0, 1 << 17):
            j, i = rm_address((xn, yn, zn_acc), tab, rm_size, 10)
            assert 0 <= i < rm_size and 0 <= j < rm_size
            for comp, idx in ((xn, i), (yn, j)):
                v = path16(comp)
                if v > 0:
                    assert idx >= half, "address wrapped to the far side of the map"
                elif v < 0:
                    assert idx <= rm_size - 1 - half, "address wrapped to the far side of the map"
                else:
                    assert idx == half
            z16 = path16(zn_acc)
            x16, y16 = path16(xn), path16(yn)
            zlo = rim_clamp(x16, y16, -(1 << 20), rm_size)
            if z16 < zlo:
                # documented rim clamp: zn read as max(|xn|,|yn|) tan(half cell)
                assert (j, i) == rm_address((xn, yn, zlo << fx.N_PATH_SHIFT), tab, rm_size, 10)
                big, idx = (x16, i) if abs(x16) >= abs(y16) else (y16, j)
                if abs(big) >= 1 << 10:          # |n| >= 1/16: the larger one on the rim
                    assert idx == (rm_size - 1 if big > 0 else 0)


@pytest.mark.parametrize("rm_size", [45, 90, 180, 360, 720])
@pytest.mark.parametrize("atan_bits", [6, 10, 12])
def test_rim_clamp_puts_the_larger_quotient_in_the_edge_cell(rm_size, atan_bits):
    """Wherever the clamp raises zn above 1 LSB, the larger of |xn|, |yn|
    reads exactly the rim cell of its side (never the one before it, for
    any table precision), and the smaller keeps its ratio to it."""
    tab = atan_table(rm_size, atan_bits)
    active = 0
    for big in range(1, 1 << 15, 7):
        for small in (0, big // 3, -(big // 2)):
            for sign in (1, -1):
                zlo = rim_clamp(sign * big, small, -3, rm_size)
                assert zlo >= fx.ZN_MIN and rim_clamp(sign * big, small, zlo + 5, rm_size) == zlo + 5
                if zlo <= fx.ZN_MIN:
                    continue
                active += 1
                j, i = rm_address((sign * big << fx.N_PATH_SHIFT, small << fx.N_PATH_SHIFT, 0),
                                  tab, rm_size, atan_bits)
                assert i == (rm_size - 1 if sign > 0 else 0), (big, small, sign)
                assert j == angle_index(small, zlo, tab, rm_size, atan_bits)
    assert active > 1000


@pytest.mark.parametrize("deg", [89.0, 89.9, 89.99, 90.0, 90.01, 91.0, 120.0, 179.0])
def test_normals_swinging_past_90_degrees(deg):
    """A normal turned by deg from +z towards +x (and -x, +y, -y): below 90
    the cell follows atan2; at and past 90 it stays on the rim of that side."""
    rm = 180
    tab = atan_table(rm, 10)
    t = math.radians(deg)
    for sx, sy in ((1, 0), (-1, 0), (0, 1), (0, -1)):
        n = (round(sx * math.sin(t) * ONE), round(sy * math.sin(t) * ONE), round(math.cos(t) * ONE))
        j, i = rm_address(n, tab, rm, 10)
        idx, s = (i, sx) if sx else (j, sy)
        other = j if sx else i
        assert other == rm // 2
        if deg < 89.5:
            want = exact_cell(round(s * math.sin(t) * 16384), round(math.cos(t) * 16384), rm)
            assert abs(idx - want) <= 1
        else:
            assert idx == (rm - 1 if s > 0 else 0), f"{deg} deg towards {(sx, sy)}: cell {idx}"


def test_silhouette_pixels_of_a_rendered_sphere():
    """Interpolated normals past the silhouette (zn <= 0) do occur on a coarse
    sphere seen almost in parallel projection; every pixel's address is on
    the side of its (xn, yn), the clamp is what the fast path renders, and
    the fast path equals the reference there."""
    cfg = small_cfg("camera.eye=[7.0, 5.0, 20.0]", "camera.fov_y=7", "visa.rm_size=180")
    scene = Scene(cfg, "sphere", 3)
    out = scene.frame(0)
    f = ps.unpack(out.packed)
    tab = atan_table(180, 10)
    clamped = 0
    for k in range(len(f["ctrl"])):
        p = {n: (tuple(int(c) for c in f[n][k]) if f[n].ndim > 1 else int(f[n][k])) for n in ps.FIELDS}
        for row, a, b, n0 in normal_initializer(p, scanline_initializer(p, 96)):
            n = list(n0)
            for x in range(a, b):
                xn, yn, zn = (path16(c) for c in n)
                j, i = rm_address(n, tab, 180, 10)
                if zn < fx.ZN_MIN:
                    clamped += 1
                    assert (xn <= 0 or i >= 90) and (xn >= 0 or i <= 89)
                    assert (yn <= 0 or j >= 90) and (yn >= 0 or j <= 89)
                n = [n[c] + p["dndx"][c] for c in range(3)]
    assert clamped >= 10
    fast, ref = FastVisa(cfg, scene.lighting), ReferenceVisa(cfg, scene.lighting)
    for r in (fast, ref):
        r.load_rm(0, scene.maps)
        r.begin_frame()
        r.render(out.packed)
        r.end_frame()
    assert np.array_equal(fast.image(), ref.image())


# ------------------------------------------------------------ the kernel's cell cache
@pytest.mark.parametrize("rm_size,atan_bits", [(180, 10), (64, 6), (361, 12), (7, 4)])
def test_atan_runs_are_exact_quotient_intervals(rm_size, atan_bits):
    """visa.fast.normal_shader.atan_runs: every quotient a / zn lies in the key run of its
    own cell, [T(lo), T(hi)), and the whole run has that cell."""
    from fractions import Fraction
    from visa import fixedpoint as fx
    from visa.fast.normal_shader import atan_runs
    from visa.normal_shader import angle_index, atan_table, divider
    tab = atan_table(rm_size, atan_bits)
    flat = tab.reshape(-1).astype(int)
    runs, centre_hi = atan_runs(tab, rm_size)
    m = 1 << atan_bits

    def thr(k):
        e, q = k // m + fx.Q_EXP_MIN, k % m + m
        return Fraction(q) * Fraction(2) ** (e - atan_bits)

    rng = np.random.default_rng(rm_size)
    pairs = [(0, 1), (1, 32767), (32768, 1), (32767, 32767), (1, 1)]
    pairs += [(int(a), int(z)) for a, z in zip(rng.integers(0, 32769, 3000), rng.integers(1, 32768, 3000))]
    for a, zn in pairs:
        d = divider(a, zn, atan_bits)
        cell = angle_index(a, zn, tab, rm_size, atan_bits)
        if d is None:
            lo, hi = -1, centre_hi
        else:
            key = (d[0] - fx.Q_EXP_MIN) * m + d[1]
            lo, hi = int(runs[cell, 0]), int(runs[cell, 1])
            assert flat[key] == cell and lo <= key < hi
        r = Fraction(a, zn)
        assert lo < 0 or thr(lo) <= r, (a, zn)
        assert hi >= len(flat) or r < thr(hi), (a, zn)
        inside = flat[max(lo, 0):hi]
        assert (inside == cell).all() if len(inside) else cell == rm_size // 2
        if lo < 0:
            assert cell == rm_size // 2


@pytest.mark.parametrize("rm_size,atan_bits", [(180, 10), (180, 4), (64, 6), (361, 12), (7, 4)])
def test_at_least_is_exact_on_the_run_bounds(rm_size, atan_bits):
    """visa.fast.normal_shader.at_least, the cell cache's compare a / zn >= T(key), on every
    run bound the kernel asks about, at quotients exactly on it and one numerator step either
    side: exact rationals decide (a quotient on a bound belongs to the cell above it).  Small
    mantissas put bounds above 2^atan_bits, where the compare shifts the product, not a."""
    from fractions import Fraction
    tab = atan_table(rm_size, atan_bits)
    runs, _ = K.atan_runs(tab, rm_size)
    m = 1 << atan_bits
    nkeys = tab.size
    keys = sorted({int(k) for k in runs.reshape(-1) if 0 <= k < nkeys})
    shifted = 0
    for k in keys:
        e, q = k // m + fx.Q_EXP_MIN, k % m + m
        t = Fraction(q) * Fraction(2) ** (e - atan_bits)
        shifted += e >= atan_bits
        for zn in (t.denominator * j for j in (1, 2, 3, 5, 7, 11)):
            a = int(t * zn)
            if zn > P16_MAX or a > (1 << 15):
                break
            for aa in (a - 1, a, a + 1):
                if 0 < aa <= 1 << 15:
                    assert K.at_least(aa, zn, k, atan_bits) == (Fraction(aa, zn) >= t), (aa, zn, k)
    # at 180 cells and 4 mantissa bits the bounds of 86..89 degrees (tan >= 16) take the
    # shifted branch
    if (rm_size, atan_bits) == (180, 4):
        assert shifted > 0


@pytest.mark.parametrize("rm_size,atan_bits", [(180, 10), (45, 6), (720, 12), (7, 4)])
def test_atan_table_entry_is_the_cell_containing_the_angle(rm_size, atan_bits):
    """visa.normal_shader.atan_table: the entry of key (e, m) is the cell c whose angle
    interval [(c / rm_size - 1/2) pi, ((c + 1) / rm_size - 1/2) pi) holds arctan of the key's
    mid quotient q = (1 + (m + 1/2) / 2^M) 2^e: tan of the cell's bounds brackets q (the
    cell containing the angle, not the nearest cell boundary)."""
    tab = atan_table(rm_size, atan_bits).astype(np.int64)
    e = np.arange(fx.Q_EXP_MIN, fx.Q_EXP_MAX + 1, dtype=np.float64)[:, None]
    m = np.arange(1 << atan_bits, dtype=np.float64)[None, :]
    q = (1.0 + (m + 0.5) / (1 << atan_bits)) * np.exp2(e)
    lo = np.where(tab > 0, np.tan((tab / rm_size - 0.5) * np.pi), -np.inf)
    hi = np.where(tab < rm_size - 1, np.tan(((tab + 1) / rm_size - 0.5) * np.pi), np.inf)
    bad = ~((lo <= q) & (q < hi))
    assert not bad.any(), f"{bad.sum()} entries, first at (e, m) = {np.argwhere(bad)[0]}"
    assert tab[0, 0] == rm_size // 2 and tab[-1, -1] == rm_size - 1
