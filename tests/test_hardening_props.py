"""Hardening, part 1: properties of the fixed-point setup, the scanline
initializer and the Z-filter on random triangles (hypothesis), each
checked against an independent exact computation in Python integers and
fractions.

* rasterizer: every span of every parameter set equals the exact
  top-left coverage of the snapped vertices row by row (a centre on a left
  edge is in, on a right edge out), except pixels whose centre lies
  within the documented SI drift ((k + 1) x 2^-16 px, k scanline steps
  since the edge register was loaded) of a boundary whose register is not
  exact on that row (start x or slope not a multiple of 2^-16 px): where
  it is exact, ties follow the rule with no drift.  In particular no pixel
  outside the triangle's closed pixel set is ever written.  General,
  degenerate, sliver, tiny, huge (to the edge of the s15.16 registers),
  on-centre, vertical-edge and 45-degree triangles.
* adjacent triangles (jittered grids, collapsed cells, vertices on pixel
  centres): no pixel is written twice and no pixel away from the outer
  boundary is missed (no crack on a shared edge, whatever the drift).
* setup never overflows silently: every packed field equals the exact
  value clipped to its register (so saturation goes to the right end),
  and `saturated`, `normal_rescaled`, `gouraud_flat`, `degenerate`,
  `empty` equal an independent recount.
* through the geometry process: triangles near / across the near plane
  and behind the eye cover exactly the pixel centres of their part beyond
  the near plane (clipped in eye space and projected here, independently
  of manna/clip.py's homogeneous clipping), away from its boundary.
* the Z-filter (frame counter memory) with random schedules, idle gaps
  around 2^bits frames and random z-test / z-write enables equals a
  conventional z-buffer cleared every frame, image and z, for the scalar
  ZFilter and the fused kernel.

Beyond the register range (vertices up to 2^24 px away) the edge
arithmetic must still saturate, never wrap (test_setup_edge_arithmetic_
never_wraps: it once wrapped in int64 beyond ~2^19 px).
"""
from __future__ import annotations

import math
import os
from fractions import Fraction as Fr

import numpy as np
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from conftest import area2_sub, small_cfg, window_triangles
from conftest import front as _front
from manna.setup import setup
from visa import fixedpoint as fx
from visa import paramset as ps
from visa.scanline import pixel_coordinate_calculator, scanline_initializer

SUB = fx.SUBPIXEL                      # 256 sub-pixels per pixel
XONE = fx.X_ONE                        # s15.16
W, H = 48, 40
#: examples per property; HARDENING_EXAMPLES=2000 for a long campaign
N_EXAMPLES = int(os.environ.get("HARDENING_EXAMPLES", "60"))
PROPS = settings(max_examples=N_EXAMPLES, deadline=None, derandomize=True, database=None,
                 suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
LO32, HI32 = fx.sat_range(32)


# ------------------------------------------------------------ exact oracle
def _ceil_div(a, b):
    return -((-a) // b)


def _sorted_vertices(tri):
    """Top to bottom, ties left first (the order setup uses)."""
    return sorted(((int(x), int(y)) for x, y in tri), key=lambda v: (v[1], v[0]))


def _first_row(y):
    """First row whose centre 256 r + 128 is >= y (sub-pixels)."""
    return _ceil_div(y - SUB // 2, SUB)


def _x_at(a, b, Y) -> Fr:
    """Exact x (sub-pixels) of the line a-b at sub-pixel height Y."""
    (xa, ya), (xb, yb) = a, b
    if yb == ya:
        return Fr(xa)
    return Fr(xa) + Fr((Y - ya) * (xb - xa), yb - ya)


def exact_rows(tri, width, height):
    """{row: (first px, end px, xL, xR, left_k0, right_k0, left exact,
    right exact)} of the exact top-left coverage of the snapped triangle,
    rows and columns scissored; xL, xR exact boundary x (sub-pixels); *_k0:
    row at which the SI loaded the register of the boundary edge of that
    row (for the drift); *exact: that register holds the exact x on this
    row (no drift allowed)."""
    v0, v1, v2 = _sorted_vertices(tri)
    cross = (v1[0] - v0[0]) * (v2[1] - v0[1]) - (v1[1] - v0[1]) * (v2[0] - v0[0])
    long_left = cross > 0
    rf = min(max(_first_row(v0[1]), 0), height)
    rm = min(max(_first_row(v1[1]), 0), height)
    re = min(max(_first_row(v2[1]), 0), height)
    out = {}
    for r in range(rf, re):
        Y = r * SUB + SUB // 2
        xlong = _x_at(v0, v2, Y)
        long_exact = _register_exact(v0, v2, rf, r)
        if Y < v1[1]:
            xshort, k_short, short_exact = _x_at(v0, v1, Y), rf, _register_exact(v0, v1, rf, r)
        else:
            xshort, k_short, short_exact = _x_at(v1, v2, Y), rm, _register_exact(v1, v2, rm, r)
        if long_left:
            xl, xr, kl, kr, el, er = xlong, xshort, rf, k_short, long_exact, short_exact
        else:
            xl, xr, kl, kr, el, er = xshort, xlong, k_short, rf, short_exact, long_exact
        # centres X = 256 c + 128 with xl <= X < xr
        a = math.ceil((xl - SUB // 2) / SUB)
        b = math.ceil((xr - SUB // 2) / SUB)
        out[r] = (max(a, 0), min(b, width), xl, xr, kl, kr, el, er)
    return out


def _register_exact(a, b, k0, r) -> bool:
    """The SI's s15.16 register of edge a-b (a above b), loaded on row k0,
    holds the exact x on row r: the start x is a multiple of 2^-16 px in
    the register's range and, after a step, so is the slope per scanline."""
    (xa, ya), (xb, yb) = a, b
    if yb <= ya:
        return False
    x0 = _x_at(a, b, k0 * SUB + SUB // 2) * (XONE // SUB)         # s15.16 units
    slope = Fr((xb - xa) * XONE, yb - ya)

    def fits(v):
        return v.denominator == 1 and LO32 <= v <= HI32
    return fits(x0) and (r == k0 or fits(slope))


def si_rows(packed_row: dict, width):
    return {row: (a, b) for row, a, b, _ in scanline_initializer(packed_row, width)}


def _rec(f, k):
    return {n: (tuple(int(c) for c in f[n][k]) if f[n].ndim > 1 else int(f[n][k])) for n in ps.FIELDS}


def _drift_ok(X, xb: Fr, steps: int) -> bool:
    """|X - x_boundary| within the SI drift after `steps` additions."""
    return abs(Fr(X) - xb) / SUB <= Fr(steps + 1, XONE)


def check_spans(tri, rec, width, height):
    """The spans of one parameter set against the exact coverage; returns
    the number of pixels that differ, each within the drift of an edge
    whose register is not exact on that row: where it is, a pixel centre
    on the edge goes by the top-left rule (in on a left edge, out on a
    right one; rows likewise, exactly)."""
    ex = exact_rows(tri, width, height)
    si = si_rows(rec, width) if rec is not None else {}
    assert set(si) <= set(ex), f"{tri.tolist()}: SI rows {sorted(set(si) - set(ex))} outside the triangle"
    diffs = 0
    for r, (ea, eb, xl, xr, kl, kr, exact_l, exact_r) in ex.items():
        a, b = si.get(r, (0, 0))
        a, b = max(a, 0), min(b, width)
        ea_, eb_ = ea, eb
        if a >= b:
            a = b = None
        if ea_ >= eb_:
            ea_ = eb_ = None
        got = set() if a is None else set(range(a, b))
        want = set() if ea_ is None else set(range(ea_, eb_))
        for c in got ^ want:
            X = c * SUB + SUB // 2
            near_l = not exact_l and _drift_ok(X, xl, r - kl)
            near_r = not exact_r and _drift_ok(X, xr, r - kr)
            assert near_l or near_r, (
                f"triangle {tri.tolist()} row {r}: pixel {c} {'written outside' if c in got else 'missing from'} "
                f"the exact coverage [{ea}, {eb}) (SI [{a}, {b})), beyond the SI drift "
                f"(edge registers exact: left {exact_l}, right {exact_r})")
            diffs += 1
    return diffs


# ------------------------------------------------------------ generators
coord = st.integers(-8 * SUB, (W + 8) * SUB)
ycoord = st.integers(-8 * SUB, (H + 8) * SUB)


@st.composite
def triangles(draw, reach=2 ** 15):
    """One triangle in sub-pixels, of a drawn kind."""
    kind = draw(st.sampled_from(["general", "degenerate", "sliver", "tiny", "huge", "centres", "flat",
                                 "vertical", "diag45"]))
    p0 = (draw(coord), draw(ycoord))
    if kind == "general":
        pts = [p0, (draw(coord), draw(ycoord)), (draw(coord), draw(ycoord))]
    elif kind == "degenerate":
        p1 = (draw(coord), draw(ycoord))
        how = draw(st.sampled_from(["collinear", "duplicate", "point"]))
        if how == "collinear":
            t = draw(st.integers(-4, 8))
            off = draw(st.sampled_from([0, 0, 1, -1]))          # exactly or 1/256 px off the line
            pts = [p0, p1, (p0[0] + t * (p1[0] - p0[0]) + off, p0[1] + t * (p1[1] - p0[1]))]
        elif how == "duplicate":
            pts = [p0, p1, p1]
        else:
            pts = [p0, p0, p0]
    elif kind == "sliver":
        p1 = (draw(coord), draw(ycoord))
        dx, dy = p1[0] - p0[0], p1[1] - p0[1]
        t = draw(st.floats(0.0, 1.0))
        off = draw(st.integers(-4, 4))
        n = max(abs(dx), abs(dy), 1)
        pts = [p0, p1, (int(p0[0] + t * dx - off * dy / n * 2), int(p0[1] + t * dy + off * dx / n * 2))]
    elif kind == "tiny":
        pts = [p0] + [(p0[0] + draw(st.integers(-300, 300)), p0[1] + draw(st.integers(-300, 300)))
                      for _ in range(2)]
    elif kind == "huge":
        big = st.integers(-reach * SUB + 1, reach * SUB - 1)
        pts = [(draw(big), draw(big)), (draw(big), draw(big)), draw(st.sampled_from([p0, (draw(big), draw(big))]))]
    elif kind == "centres":      # every vertex on a pixel centre (+-1/256 px)
        pts = [((draw(st.integers(-2, W + 2)) * SUB + SUB // 2 + draw(st.integers(-1, 1))),
                (draw(st.integers(-2, H + 2)) * SUB + SUB // 2 + draw(st.integers(-1, 1)))) for _ in range(3)]
    elif kind == "flat":         # flat top or bottom, possibly on a centre row
        y = draw(st.sampled_from([p0[1], (p0[1] // SUB) * SUB + SUB // 2]))
        pts = [(p0[0], y), (draw(coord), y), (draw(coord), draw(ycoord))]
    elif kind == "vertical":     # a vertical edge on a centre column: exact ties on every row
        x = (p0[0] // SUB) * SUB + SUB // 2
        pts = [(x, p0[1]), (x, draw(ycoord)), (draw(coord), draw(ycoord))]
    else:                        # 45-degree edges through pixel centres (exact slope 1)
        c = ((p0[0] // SUB) * SUB + SUB // 2, (p0[1] // SUB) * SUB + SUB // 2)
        d = draw(st.integers(1, 24)) * SUB * draw(st.sampled_from([1, -1]))
        e = draw(st.integers(1, 24)) * SUB * draw(st.sampled_from([1, -1]))
        pts = [c, (c[0] + d, c[1] + d), draw(st.sampled_from([(c[0] + e, c[1] - e), (c[0] - e, c[1] + e),
                                                              (draw(coord), draw(ycoord))]))]
    return _front(pts)


# ------------------------------------------------------------ rasterizer
@PROPS
@given(st.lists(triangles(), min_size=1, max_size=6))
def test_spans_equal_exact_coverage_within_drift(tris):
    tris = np.array(tris, np.int64).reshape(-1, 3, 2)
    packed, keep, stats = setup(window_triangles(tris), np.zeros((len(tris), 3, 3)), width=W, height=H,
                                mode="gouraud", hue_deg=0.0, saturation=0.0)
    f = ps.unpack(packed)
    kept = dict(zip(keep.tolist(), range(len(keep))))
    for i, t in enumerate(tris):
        rec = _rec(f, kept[i]) if i in kept else None
        if rec is None:          # dropped: degenerate, back-facing or no scanline centre
            ex = exact_rows(t, W, H)
            assert all(a >= b for a, b, *_ in ex.values()) or area2_sub(t[None])[0] < 0, t.tolist()
            assert all(b - a <= 1 for a, b, *_ in ex.values()), f"{t.tolist()}: dropped but covers pixels"
        check_spans(t, rec, W, H)


@PROPS
@given(st.lists(triangles(reach=2 ** 24), min_size=1, max_size=4))
def test_beyond_the_registers_only_saturated_sets_may_deviate(tris):
    """Vertices up to 2^24 px away (x registers hold +-2^15 px): a set
    whose spans are wrong must have been reported as saturated."""
    for t in tris:
        packed, keep, stats = setup(window_triangles(t[None]), np.zeros((1, 3, 3)), width=W, height=H,
                                    mode="gouraud", hue_deg=0.0, saturation=0.0)
        rec = _rec(ps.unpack(packed), 0) if len(keep) else None
        if stats["saturated"] == 0:
            check_spans(t, rec, W, H)


# ------------------------------------------------------------ adjacent triangles
@st.composite
def grids(draw):
    nx, ny = draw(st.integers(1, 6)), draw(st.integers(1, 6))
    cell = draw(st.sampled_from([SUB // 3, SUB, 3 * SUB, 7 * SUB + 13, 19 * SUB]))
    ox = draw(st.integers(-cell * nx, W * SUB))
    oy = draw(st.integers(-cell * ny, H * SUB))
    on_centres = draw(st.booleans())
    if on_centres:
        cell = max(SUB, (cell // SUB) * SUB)
        ox, oy = (ox // SUB) * SUB + SUB // 2, (oy // SUB) * SUB + SUB // 2
    jit = cell // 5
    P = {}
    for i in range(nx + 1):
        for j in range(ny + 1):
            jx = draw(st.integers(-jit, jit)) if 0 < i < nx or draw(st.booleans()) else 0
            jy = draw(st.integers(-jit, jit)) if 0 < j < ny or draw(st.booleans()) else 0
            P[i, j] = (ox + i * cell + jx, oy + j * cell + jy)
    # collapse some interior points onto a neighbour (zero-area triangles)
    for _ in range(draw(st.integers(0, 2))):
        i, j = draw(st.integers(0, nx - 1)), draw(st.integers(0, ny - 1))
        P[i + 1, j] = P[i, j] if draw(st.booleans()) else P[i + 1, j]
    diag = draw(st.lists(st.booleans(), min_size=nx * ny, max_size=nx * ny))
    tris = []
    for i in range(nx):
        for j in range(ny):
            a, b, c, d = (i, j), (i + 1, j), (i + 1, j + 1), (i, j + 1)
            if diag[i * ny + j]:
                tris += [(a, b, c), (a, c, d)]
            else:
                tris += [(a, b, d), (b, c, d)]
    return P, tris


@PROPS
@given(grids())
def test_shared_edges_no_double_write_no_crack(grid):
    P, idx = grid
    tris = np.array([[P[v] for v in t] for t in idx], np.int64)
    a2 = area2_sub(tris)
    # y down: the grid is clockwise on screen (area > 0) -> all must agree
    assume((a2 >= 0).all())          # jitter folded a cell: not a triangulation
    nondeg = a2 > 0
    t_front = tris[:, ::-1]
    # (a nearly horizontal edge may saturate a register no scanline uses,
    # e.g. xm of a set with n2 = 0: harmless, so not excluded)
    packed, keep, stats = setup(window_triangles(t_front), np.zeros((len(tris), 3, 3)), width=W, height=H,
                                mode="gouraud", hue_deg=0.0, saturation=0.0)
    f = ps.unpack(packed)
    count = np.zeros((H, W), np.int64)
    for k in range(len(keep)):
        for r, (a, b) in si_rows(_rec(f, k), W).items():
            if a < b:
                count[r, a:b] += 1
    assert count.max(initial=0) <= 1, f"double write at {np.argwhere(count > 1)[:4].tolist()}"
    # edges used once are the outer boundary
    uses = {}
    for t, ok in zip(idx, nondeg):
        if not ok:
            continue
        for e in ((t[0], t[1]), (t[1], t[2]), (t[2], t[0])):
            key = tuple(sorted((P[e[0]], P[e[1]])))
            uses[key] = uses.get(key, 0) + 1
    outer = [e for e, n in uses.items() if n == 1]
    tol = Fr(H + 1, XONE)            # the largest drift on this display, px
    exact = np.zeros((H, W), np.int64)
    for t in t_front[nondeg]:
        for r, (a, b, *_) in exact_rows(t, W, H).items():
            if a < b:
                exact[r, a:b] += 1
    assert exact.max(initial=0) <= 1      # the oracle tiles too
    for r, c in np.argwhere(exact != count).tolist():
        X, Y = c * SUB + SUB // 2, r * SUB + SUB // 2
        near = False
        for (pa, pb) in outer:
            (xa, ya), (xb, yb) = sorted((pa, pb), key=lambda p: p[1])
            if ya <= Y <= yb and yb > ya and abs(Fr(X) - _x_at((xa, ya), (xb, yb), Y)) / SUB <= tol:
                near = True
                break
        assert near, (f"pixel ({r}, {c}) {'missing (crack)' if exact[r, c] else 'extra'} away from the outer "
                      f"boundary of the grid")


# ------------------------------------------------------------ setup fields and stats
def _exact_edge(xa, ya, xb, yb, row):
    """Exact s15.16 x (floor) at the centre of `row` and the rounded slope."""
    if yb <= ya:
        return xa << 8, 0
    yc = row * SUB + SUB // 2
    x = (xa << 8) + (((yc - ya) * (xb - xa)) << 8) // (yb - ya)   # Python ints: no wrap
    num = (xb - xa) << 16
    slope = (2 * num + (yb - ya)) // (2 * (yb - ya))
    return x, slope


def _plane_exact(P, vals):
    """Exact plane of float values over exact vertices: (f0, a, b)."""
    (x0, y0), (x1, y1), (x2, y2) = P
    dx1, dy1, dx2, dy2 = x1 - x0, y1 - y0, x2 - x0, y2 - y0
    d = dx1 * dy2 - dx2 * dy1
    if d == 0:
        d = Fr(1)
    f0, f1, f2 = (Fr(v) for v in vals)
    a = ((f1 - f0) * dy2 - (f2 - f0) * dy1) / d
    b = ((f2 - f0) * dx1 - (f1 - f0) * dx2) / d
    mag_a = (abs(f1 - f0) * abs(dy2) + abs(f2 - f0) * abs(dy1)) / abs(d)
    mag_b = (abs(f2 - f0) * abs(dx1) + abs(f1 - f0) * abs(dx2)) / abs(d)
    return f0, a, b, mag_a, mag_b


class Expect:
    """Expected packed value of each field (exact, clipped) with a
    tolerance, and the saturation bounds (surely / possibly over)."""

    def __init__(self):
        self.vals = {}
        self.sat_lo = 0
        self.sat_hi = 0

    def field(self, name, exact, tol=0.0, bits=32):
        lo, hi = fx.sat_range(bits)
        self.vals[name] = (exact, tol)
        if exact - tol > hi or exact + tol < lo:
            self.sat_lo += 1
        if exact + tol > hi or exact - tol < lo:
            self.sat_hi += 1


def expected_setup(tri, depth, shade, mode, width, height):
    """Independent recomputation of one triangle's setup: Expect, and
    the flags (degenerate, empty, rescaled, flat) as (surely, possibly)."""
    v = [(int(x), int(y)) for x, y in tri]
    area2 = (v[1][0] - v[0][0]) * (v[2][1] - v[0][1]) - (v[2][0] - v[0][0]) * (v[1][1] - v[0][1])
    s = sorted(range(3), key=lambda i: (v[i][1], v[i][0]))
    (x0, y0), (x1, y1), (x2, y2) = (v[i] for i in s)
    rf = min(max(_first_row(y0), 0), height)
    rm = min(max(_first_row(y1), 0), height)
    re = min(max(_first_row(y2), 0), height)
    e = Expect()
    cross = (x1 - x0) * (y2 - y0) - (y1 - y0) * (x2 - x0)
    long_left = cross > 0
    xlong, dlong = _exact_edge(x0, y0, x2, y2, rf)
    xup, dup = _exact_edge(x0, y0, x1, y1, rf)
    xlow, dlow = _exact_edge(x1, y1, x2, y2, rm)
    xl, xr = (xlong, xup) if long_left else (xup, xlong)
    for name, val in (("xl", xl), ("xr", xr), ("xm", xlow),
                      ("dxlu", dlong if long_left else dup), ("dxru", dup if long_left else dlong),
                      ("dxll", dlong if long_left else dlow), ("dxrl", dlow if long_left else dlong)):
        e.field(name, val)
    xref = min(max(x0 >> 8, 0), width - 1)
    Pp = [(Fr(x, SUB), Fr(y, SUB)) for x, y in v]
    cx, cy = Fr(2 * xref + 1, 2), Fr(2 * rf + 1, 2)
    zq = [float(np.clip(z, 0.0, 1.0) * fx.Z_FAR) for z in depth]
    z0, a, b, ma, mb = _plane_exact(Pp, zq)
    zs = 1 << fx.Z_FRAC_BITS
    ddx, ddy = cx - Pp[0][0], cy - Pp[0][1]
    mag = abs(z0) + ma * abs(ddx) + mb * abs(ddy)
    tol = 1 + 1e-10 * float(mag * zs)
    e.field("z", (z0 + a * ddx + b * ddy) * zs, tol)
    e.field("dzdx", a * zs, 1 + 1e-10 * float(ma * zs))
    e.field("dzdy", b * zs, 1 + 1e-10 * float(mb * zs))
    comps = []
    big, bigtol = Fr(0), 0.0
    for c in range(3):
        s0, sa, sb, sma, smb = _plane_exact(Pp, [shade[k][c] for k in range(3)])
        sref = s0 + sa * ddx + sb * ddy
        smag = abs(s0) + sma * abs(ddx) + smb * abs(ddy)
        comps.append((sref, sa, sb, smag, sma, smb))
        for val, m in ((sref, smag), (sa, sma), (sb, smb)):
            if abs(val) > big:
                big = abs(val)
            bigtol = max(bigtol, 1e-10 * float(m))
    ns = 1 << fx.N_FRAC_BITS
    flags = {}
    over = (float(big) - bigtol > 1.875, float(big) + bigtol > 1.875)
    if mode != "gouraud":
        flags["normal_rescaled"] = over
        k = 0
        while big / (1 << k) > Fr(15, 8):
            k += 1
        border = any(abs(float(big) / 2 ** j - 1.875) <= bigtol / 2 ** j + 1e-12 for j in range(0, 62))
        for name, idx, m_i in (("n", 0, 3), ("dndx", 1, 4), ("dndy", 2, 5)):
            for c in range(3):
                val = comps[c][idx] / (1 << k) * ns
                t = math.inf if border else 1 + 1e-10 * float(comps[c][m_i] * ns)
                e.field(f"{name}{c}", val, t)
        flags["gouraud_flat"] = (False, False)
    else:
        flags["normal_rescaled"] = (False, False)
        flags["gouraud_flat"] = over
        flat_surely, flat_maybe = over
        for name, idx, m_i in (("n", 0, 3), ("dndx", 1, 4), ("dndy", 2, 5)):
            for c in range(3):
                if flat_surely:
                    val = (Fr(shade[0][c]) + Fr(shade[1][c]) + Fr(shade[2][c])) / 3 * ns if idx == 0 else Fr(0)
                    t = 1 + 1e-9 * ns
                else:
                    val = comps[c][idx] * ns
                    t = math.inf if flat_maybe else 1 + 1e-10 * float(comps[c][m_i] * ns)
                e.field(f"{name}{c}", val, t)
    flags["degenerate"] = (area2 >= 0, area2 >= 0)
    flags["empty"] = (re - rf <= 0, re - rf <= 0)
    rows = dict(y0=rf, n1=rm - rf, n2=re - rm, xref=xref, long_left=long_left)
    return e, flags, rows


shade_val = st.floats(-1.0, 1.0, allow_nan=False)
depth_val = st.one_of(st.floats(0.0, 1.0), st.floats(-0.2, 1.2), st.sampled_from([0.0, 1e-9, 1.0 - 1e-9, 1.0]))


@PROPS
@given(st.lists(st.tuples(triangles(reach=2 ** 15),
                          st.lists(depth_val, min_size=3, max_size=3),
                          st.lists(st.lists(shade_val, min_size=3, max_size=3), min_size=3, max_size=3)),
                min_size=1, max_size=5),
       st.sampled_from(["gouraud", "reflectance-map", "phong"]))
def test_setup_saturates_rescales_or_drops_and_says_so(items, mode):
    tris = np.array([t for t, _, _ in items], np.int64)
    win = window_triangles(tris)
    win[:, :, 2] = np.array([d for _, d, _ in items])
    shade = np.array([s for _, _, s in items], np.float64)
    if mode == "gouraud":
        shade = (shade + 1.0) / 2.0          # lightness 0..1
    packed, keep, stats = setup(win, shade, width=W, height=H, mode=mode, hue_deg=10.0, saturation=0.5)
    f = ps.unpack(packed)
    kept = dict(zip(keep.tolist(), range(len(keep))))
    tot_lo = {k: 0 for k in ("saturated", "normal_rescaled", "gouraud_flat", "degenerate", "empty")}
    tot_hi = dict(tot_lo)
    for i, t in enumerate(tris):
        e, flags, rows = expected_setup(t, win[i, :, 2], shade[i], mode, W, H)
        tot_lo["saturated"] += e.sat_lo
        tot_hi["saturated"] += e.sat_hi
        for k in ("normal_rescaled", "gouraud_flat", "degenerate", "empty"):
            tot_lo[k] += int(flags[k][0])
            tot_hi[k] += int(flags[k][1])
        dropped = flags["degenerate"][0] or flags["empty"][0]
        assert (i in kept) == (not dropped), f"triangle {t.tolist()}: kept {i in kept}, flags {flags}"
        if i not in kept:
            continue
        k = kept[i]
        for name, want in rows.items():
            if name == "long_left":
                assert bool(f["ctrl"][k] & ps.LONG_LEFT_BIT) == want
            else:
                assert f[name][k] == want, f"{t.tolist()}: {name} {f[name][k]} != {want}"
        for name, (exact, tol) in e.vals.items():
            got = int(f[name[:-1]][k][int(name[-1])]) if name[-1].isdigit() else int(f[name][k])
            want = min(max(exact, LO32), HI32)
            assert abs(got - want) <= tol, (
                f"triangle {t.tolist()} depth {win[i, :, 2].tolist()} ({mode}): field {name} = {got}, "
                f"exact {float(exact):.6g} clipped to {float(want):.6g} (tolerance {tol:.3g})")
    for key in tot_lo:
        assert tot_lo[key] <= stats.get(key, 0) <= tot_hi[key], \
            f"stats[{key!r}] = {stats.get(key, 0)}, independent recount {tot_lo[key]}..{tot_hi[key]}"


def test_recount_agrees_on_a_hand_sliver():
    """A needle of 1/256 px width: the normal planes exceed s1.30 and are
    rescaled (reflectance-map) or shaded flat (gouraud); the slopes of
    the near-horizontal edge saturate; all counted."""
    t = _front([(0, 10 * SUB), (40 * SUB, 10 * SUB + 1), (20 * SUB, 10 * SUB + 3)])
    win = window_triangles(t[None])
    shade = np.array([[[1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0]]])
    _, _, s_rm = setup(win, shade, width=W, height=H, mode="reflectance-map", hue_deg=0, saturation=0)
    _, _, s_g = setup(win, shade, width=W, height=H, mode="gouraud", hue_deg=0, saturation=0)
    assert s_rm["normal_rescaled"] == 1 and s_g["gouraud_flat"] == 1
    e, _, _ = expected_setup(t, win[0, :, 2], shade[0], "gouraud", W, H)
    assert s_g["saturated"] == e.sat_lo == e.sat_hi


def test_setup_edge_arithmetic_never_wraps():
    t = _front([(0, -(1 << 27) + 128), ((1 << 29) + 1, 30 * SUB), (0, 40 * SUB)])
    packed, keep, stats = setup(window_triangles(t[None]), np.full((1, 3, 3), 0.5), width=W, height=H,
                                mode="gouraud", hue_deg=0.0, saturation=0.0)
    e, _, _ = expected_setup(t, [0.5] * 3, np.full((3, 3), 0.5), "gouraud", W, H)
    f = ps.unpack(packed)
    for name in ("xl", "xr", "xm", "dxlu", "dxru", "dxll", "dxrl"):
        exact, _ = e.vals[name]
        assert int(f[name][0]) == min(max(exact, LO32), HI32), name
    assert stats["saturated"] == e.sat_lo


# ------------------------------------------------------------ near plane, through geometry
@st.composite
def eye_triangles(draw):
    """A triangle in eye space near the near plane (0.1): vertices in
    front of it, just behind it, or behind the eye."""
    zs = st.one_of(st.floats(-0.3, -0.1), st.floats(-0.12, -0.08), st.floats(-0.1, 0.2),
                   st.floats(-3.0, -0.3))
    pts = []
    for _ in range(3):
        z = draw(zs)
        s = max(-z, 0.05) * draw(st.floats(0.05, 1.5))
        pts.append([draw(st.floats(-1, 1)) * s, draw(st.floats(-1, 1)) * s, z])
    return np.array(pts)


@settings(max_examples=max(40, N_EXAMPLES * 2 // 3), deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
@given(eye_triangles())
def test_near_plane_coverage_equals_the_exact_visible_region(P):
    from manna.camera import perspective
    from manna.mesh import Mesh
    from manna.pipeline import geometry
    Wn, Hn, near, fov = 40, 32, 0.1, 60.0
    nrm = np.cross(P[1] - P[0], P[2] - P[0])
    facing = float(np.dot(nrm, -P[0]))
    assume(abs(facing) > 1e-6 * np.linalg.norm(nrm) * (np.linalg.norm(P[0]) + 1e-9))
    if facing < 0:
        P = P[::-1].copy()
    mesh = Mesh(P, np.tile([0.0, 0.0, 1.0], (3, 1)), np.array([[0, 1, 2]]), "t")
    proj = perspective(fov, Wn / Hn, near, 100.0)
    tris, win, stg = geometry(mesh, np.eye(4), np.eye(4), proj, Wn, Hn)
    packed, keep, _ = setup(win, np.zeros((len(win), 3, 3)), width=Wn, height=Hn, mode="gouraud",
                            hue_deg=0.0, saturation=0.0)
    f = ps.unpack(packed)
    count = np.zeros((Hn, Wn), np.int64)
    for k in range(len(keep)):
        for r, (a, b) in si_rows(_rec(f, k), Wn).items():
            if a < b:
                count[r, a:b] += 1
    assert count.max(initial=0) <= 1, "double write inside one clipped polygon"
    # the exact visible region: the triangle clipped to z <= -near in eye
    # space (exact for the near plane), projected; pixel centres farther
    # than 0.01 px inside (outside) it must (must not) be covered.  A
    # triangle within 1e-9 of the near plane may go either way: the
    # region "surely" clips at near (1 + 1e-9), "maybe" at near (1 - 1e-9).
    ty = math.tan(math.radians(fov) / 2)
    tx = ty * Wn / Hn
    yy, xx = np.mgrid[0:Hn, 0:Wn] + 0.5

    def region(zcut):
        poly = []
        for i in range(3):
            a, b = P[i], P[(i + 1) % 3]
            ina, inb = a[2] <= -zcut, b[2] <= -zcut
            if ina:
                poly.append(a)
            if ina != inb:
                t = (-zcut - a[2]) / (b[2] - a[2])
                poly.append(a + t * (b - a))
        scr = np.array([[(q[0] / -q[2] / tx + 1) / 2 * Wn, (1 - q[1] / -q[2] / ty) / 2 * Hn] for q in poly])
        if len(scr) < 3:
            return np.full((Hn, Wn), -np.inf)
        area = sum(scr[i, 0] * scr[(i + 1) % len(scr), 1] - scr[(i + 1) % len(scr), 0] * scr[i, 1]
                   for i in range(len(scr)))
        sgn = 1.0 if area > 0 else -1.0
        dist = np.full((Hn, Wn), np.inf)
        for i in range(len(scr)):
            (ax, ay), (bx, by) = scr[i], scr[(i + 1) % len(scr)]
            ln = math.hypot(bx - ax, by - ay)
            if ln == 0:
                continue
            dist = np.minimum(dist, sgn * ((bx - ax) * (yy - ay) - (by - ay) * (xx - ax)) / ln)
        return dist

    surely = region(near * (1 + 1e-9)) > 0.01
    maybe = region(near * (1 - 1e-9)) > -0.01
    extra = np.argwhere((count == 1) & ~maybe)
    missing = np.argwhere((count == 0) & surely)
    assert extra.size == 0, (f"{len(extra)} pixels written outside the visible part of the triangle "
                             f"{P.tolist()}, e.g. {extra[:4].tolist()}")
    assert missing.size == 0, f"{len(missing)} pixels missing inside {P.tolist()}, e.g. {missing[:4].tolist()}"


# ------------------------------------------------------------ Z-filter vs z-buffer
ZW, ZH = 12, 10


@st.composite
def schedules(draw):
    bits = draw(st.sampled_from([1, 2, 3]))
    period = 1 << bits
    n_frames = draw(st.integers(1, 3 * period + 3))
    frames = []
    for _ in range(n_frames):
        if draw(st.integers(0, 3)) == 0:
            frames.append([])                    # idle frame: nothing drawn
            continue
        tris = []
        for _ in range(draw(st.integers(1, 4))):
            cx, cy = draw(st.integers(0, ZW * SUB)), draw(st.integers(0, ZH * SUB))
            pts = [(cx, cy)] + [(cx + draw(st.integers(-6 * SUB, 6 * SUB)), cy + draw(st.integers(-6 * SUB, 6 * SUB)))
                                for _ in range(2)]
            z = draw(st.sampled_from(["random", "tie", "far"]))
            if z == "random":
                depth = [draw(st.floats(0.0, 1.0)) for _ in range(3)]
            elif z == "tie":
                depth = [0.5] * 3
            else:
                depth = [1.0] * 3                # Z_FAR: still in front of Z_CLEAR
            tris.append((_front(pts), depth, None, draw(st.sampled_from([1, 1, 1, 0])),
                         draw(st.sampled_from([1, 1, 1, 0]))))
        frames.append(tris)
    # a pixel left alone for 2^bits - 1, 2^bits or 2^bits + 1 frames
    gap = draw(st.sampled_from([period - 1, period, period + 1]))
    frames += [[] for _ in range(gap)] + [frames[0] if frames and frames[0] else []]
    return bits, frames


@settings(max_examples=max(40, N_EXAMPLES * 2 // 3), deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.too_slow])
@given(schedules())
def test_zfilter_equals_zbuffer_random_schedules(sched):
    from visa.hls import table_row
    from visa.renderer import FastVisa
    from visa.zfilter import ZFilter
    bits, frames = sched
    cfg = small_cfg("visa.shading=gouraud", f"visa.fcm_bits={bits}", "display.background=[0, 0, 0]",
                    width=ZW, height=ZH)
    vr = FastVisa(cfg)
    zf = ZFilter(ZW, ZH, bits)                     # the scalar model, fed the z-test+write fragments
    zf_ref = np.full(ZW * ZH, fx.Z_CLEAR, np.int64)
    hues = [(k * 65536) // 5 for k in range(5)]
    colours = np.array([table_row(h, 255)[2048] for h in hues])
    for fno, tris in enumerate(frames):
        assert not (vr.zf.fcm == vr.zf.fc).any(), f"frame {fno}: FC found in the FCM"
        zbuf = np.full(ZW * ZH, fx.Z_CLEAR, np.int64)
        zf_ref[:] = fx.Z_CLEAR
        img = np.zeros((ZH, ZW, 3), np.uint8)
        vr.begin_frame()
        if tris:
            t = np.array([x[0] for x in tris])
            win = window_triangles(t)
            win[:, :, 2] = np.array([x[1] for x in tris])
            packed, keep, _ = setup(win, np.full((len(t), 3, 3), 0.5), width=ZW, height=ZH,
                                    mode="gouraud", hue_deg=0.0, saturation=1.0)
            fl = ps.unpack(packed)
            fl["hue"] = np.array([hues[i % 5] for i in keep], np.int64)
            for k, src in enumerate(keep.tolist()):
                ztest, zwrite = tris[src][3], tris[src][4]
                c = int(fl["ctrl"][k]) & ~(ps.ZTEST_BIT | ps.ZWRITE_BIT)
                fl["ctrl"][k] = c | (ps.ZTEST_BIT if ztest else 0) | (ps.ZWRITE_BIT if zwrite else 0)
                for x, y, z in pixel_coordinate_calculator(_rec(fl, k), ZW):
                    q = y * ZW + x
                    if not ztest or z < zbuf[q]:
                        img[y, x] = colours[src % 5]
                        if zwrite:
                            zbuf[q] = z
                    if ztest and zwrite:          # the scalar filter models test + write
                        assert zf.test_and_write(q, z) == (z < zf_ref[q])
                        zf_ref[q] = min(zf_ref[q], z)
            vr.render(None, fields=fl)
        # z words written this frame (FCM == FC) hold the z-buffer's z;
        # every pixel the z-buffer wrote was written
        cur = vr.zf.fcm == vr.zf.fc
        assert np.array_equal(vr.zf.zmem[cur], zbuf[cur]), f"frame {fno}: z-memory differs"
        assert cur[zbuf != fx.Z_CLEAR].all()
        cur_s = zf.fcm == zf.fc
        assert np.array_equal(zf.zmem[cur_s], zf_ref[cur_s]) and cur_s[zf_ref != fx.Z_CLEAR].all()
        vr.end_frame()
        zf.end_frame()
        assert np.array_equal(vr.image(), img), \
            f"frame {fno} (fcm_bits {bits}): {int((vr.image() != img).any(-1).sum())} pixels differ"
