"""The fused kernel (visa.renderer.FastVisa, visa/fast/kernel.py
render_batch) against the plain-Python scalar reference
(visa.reference.ReferenceVisa) on random triangle soups (hypothesis), bit
for bit: both frame-buffer halves, z-memory, FCM, the frame counter, every
counter and the VISA clock, after every batch and every frame.

Inputs are window-space triangles set up by MANNA (manna.setup, and
manna.extend for modes 3/4, via mannavisa.studies.accuracy.window_parameter_sets),
drawn to hit the cases smooth meshes never do: vertices on pixel centres,
flat and vertical edges, 45-degree edges through centres (exact ties of
the top-left rule), coplanar overlaps with equal z (ties of the z test),
spans leaving the display; then parameter-set fields mutated: every ctrl
bit (z test, z write, RGB write, coloured light, RM index, FB half, RM /
Gouraud mode swaps) and rows run off the bottom of the display.  Every
shading mode, several batches (of mixed modes) per frame, and more frames
than a 1- or 2-bit frame counter holds, so the FCM compare runs across the
wrap.  Every mode exactly, Phong (mode 2, float64) included.

The comparison can fail: test_planted_slips_are_seen plants, in the
reference, slips the kernel once had or could have (z test "less or
equal", an FCM compare wrong after the wrap, the top-left tie of either
span end) and the same examples must see each.
"""
from __future__ import annotations

import os

import numpy as np
import pytest
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st

from conftest import front as _front
from conftest import small_cfg, window_triangles
from manna.reflectance import Lighting
from mannavisa.studies.accuracy import window_parameter_sets
from visa import extension
from visa import fixedpoint as fx
from visa import paramset
from visa.reference import RM_SLOTS, ReferenceVisa
from visa.renderer import FastVisa
from visa.shading import MODE_GOURAUD, MODE_RM
from visa.zfilter import ZFilter

SUB = fx.SUBPIXEL
#: examples per shading mode; REFERENCE_EXAMPLES=500 for a long campaign
N_EXAMPLES = int(os.environ.get("REFERENCE_EXAMPLES", "30"))
#: no shrinking unless REFERENCE_SHRINK=1: shrinking a failing scene takes
#: minutes per mode (a failure still prints its example)
PHASES = [Phase.explicit, Phase.generate] + ([Phase.shrink] if os.environ.get("REFERENCE_SHRINK") else [])
PROPS = settings(max_examples=N_EXAMPLES, deadline=None, derandomize=True, database=None, phases=PHASES,
                 suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
MODES = ("reflectance-map", "gouraud", "phong", "fast-phong", "polar-angle")
SIZES = ((48, 40), (64, 48), (96, 64))


# ------------------------------------------------------------ triangles
@st.composite
def triangle(draw, w, h):
    """Three vertices in sub-pixels, of a drawn kind, mostly small (the
    reference is a Python loop per pixel)."""
    kind = draw(st.sampled_from(["general", "centres", "flat", "vertical", "diag45", "off", "large"]))
    reach = draw(st.integers(1, 14)) * SUB

    def near(p, r=reach):
        return (p[0] + draw(st.integers(-r, r)), p[1] + draw(st.integers(-r, r)))

    def centre(lo, hi):
        return draw(st.integers(lo, hi)) * SUB + SUB // 2

    p0 = (draw(st.integers(-2 * SUB, (w + 2) * SUB)), draw(st.integers(-2 * SUB, (h + 2) * SUB)))
    if kind == "general":
        pts = [p0, near(p0), near(p0)]
    elif kind == "centres":          # every vertex on a pixel centre
        c = (centre(-1, w), centre(-1, h))
        k = reach // SUB
        pts = [c] + [(c[0] + draw(st.integers(-k, k)) * SUB, c[1] + draw(st.integers(-k, k)) * SUB)
                     for _ in range(2)]
    elif kind == "flat":             # flat top or bottom, maybe on a centre row
        y = draw(st.sampled_from([p0[1], (p0[1] // SUB) * SUB + SUB // 2]))
        p1 = (p0[0] + draw(st.integers(-reach, reach)), y)
        pts = [(p0[0], y), p1, near(p0)]
    elif kind == "vertical":         # vertical edge, maybe on a centre column
        x = draw(st.sampled_from([p0[0], (p0[0] // SUB) * SUB + SUB // 2]))
        pts = [(x, p0[1]), (x, p0[1] + draw(st.integers(-reach, reach))), near(p0)]
    elif kind == "diag45":           # 45-degree edges through pixel centres
        c = (centre(-1, w), centre(-1, h))
        d = draw(st.integers(1, max(reach // SUB, 1))) * SUB
        sx, sy = draw(st.sampled_from([1, -1])), draw(st.sampled_from([1, -1]))
        third = draw(st.sampled_from(["diag", "centre", "any"]))
        p2 = ((c[0] + sx * d, c[1] - sy * d) if third == "diag" else
              (c[0] + sx * d, c[1]) if third == "centre" else near(c))
        pts = [c, (c[0] + sx * d, c[1] + sy * d), p2]
    elif kind == "off":              # across a display edge
        side = draw(st.sampled_from(["top", "bottom", "left", "right"]))
        c = {"top": (p0[0], 0), "bottom": (p0[0], h * SUB), "left": (0, p0[1]),
             "right": (w * SUB, p0[1])}[side]
        pts = [near(c), near(c), near(c)]
    else:                            # a few large ones
        pts = [near(p0, 3 * w * SUB // 4), near(p0, 3 * w * SUB // 4), near(p0, 3 * w * SUB // 4)]
    return _front(pts)


#: per triangle: (ztest, zwrite, rgbwrite, buffer half, coloured toggle, RM
#: index, RM/Gouraud swap, extra rows below)
ctrl_edits = st.tuples(st.sampled_from([1, 1, 1, 0]), st.sampled_from([1, 1, 1, 0]),
                       st.sampled_from([1, 1, 1, 0]), st.booleans(), st.sampled_from([0, 0, 0, 1]),
                       st.integers(0, 7), st.sampled_from([0, 0, 0, 1]),
                       st.sampled_from([0, 0, 0, 0, 1, 3, 40]))


@st.composite
def batch(draw, w, h, method, prev):
    """(method, vertex list (N, 3, 2), depth (N, 3), edits (N)): triangles
    of one batch; some copy a triangle of `prev` (the frame so far) with
    the same or another shape at the same depth (coplanar, equal z)."""
    n = draw(st.integers(1, 5))
    tris, depth, edits = [], [], []
    for _ in range(n):
        if prev and draw(st.integers(0, 3)) == 0:
            t, dz = prev[draw(st.integers(0, len(prev) - 1))]
            if draw(st.booleans()):                    # another shape on the same plane
                t = _front([t[0], t[1], (t[2][0] + draw(st.integers(-3 * SUB, 3 * SUB)),
                                         t[2][1] + draw(st.integers(-3 * SUB, 3 * SUB)))])
                dz = [dz[0]] * 3
        else:
            t = draw(triangle(w, h))
            dk = draw(st.sampled_from(["const", "const", "random"]))
            if dk == "const":
                dz = [draw(st.sampled_from([0.25, 0.5, 1.0]))] * 3
            else:
                dz = [draw(st.floats(0.0, 1.0)) for _ in range(3)]
        tris.append(t)
        depth.append(dz)
        edits.append(draw(ctrl_edits))
        prev.append((t, dz))
    return method, tris, depth, edits


@st.composite
def scenes(draw, method):
    """(config overrides, frames); a frame is a list of batches, the
    first of `method`; more frames than the frame counter holds."""
    w, h = draw(st.sampled_from(SIZES))
    bits = draw(st.sampled_from([1, 2]))
    n_lights = draw(st.integers(1, 3))
    coloured = draw(st.booleans())
    lights = []
    for _ in range(n_lights):
        d = [draw(st.sampled_from([-1.0, -0.3, 0.0, 0.4, 1.0])) for _ in range(2)] + [1.0]
        c = [draw(st.sampled_from([0.2, 0.6, 1.0])) for _ in range(3)] if coloured else [1.0] * 3
        lights.append(f"{{direction={d}, color={c}}}")
    sets = [f"visa.shading={method}", f"visa.fcm_bits={bits}",
            f"visa.local_viewer={draw(st.sampled_from(['true', 'false']))}",
            f"visa.bank_sequence={draw(st.sampled_from(['even-odd', 'plain']))}",
            f"visa.bank_fifo={draw(st.integers(1, 3))}",
            f"visa.rm_size={draw(st.sampled_from([64, 90]))}",
            f"visa.atan_bits={draw(st.sampled_from([6, 8]))}",
            f"visa.paramset_layout={draw(st.sampled_from(['default', 'default', 'compact', 'wide']))}",
            f"visa.t_scanline={draw(st.sampled_from([0.0, 5e-9]))}",
            f"visa.t_fb_write={draw(st.sampled_from([25e-9, 3e-9]))}",
            f"scene.lights=[{', '.join(lights)}]",
            f"scene.hue={draw(st.sampled_from([0.0, 30.0, 200.0]))}",
            f"scene.saturation={draw(st.sampled_from([0.0, 0.8, 1.0]))}",
            f"scene.material.ka={draw(st.sampled_from([0.0, 0.1]))}",
            f"scene.material.kd={draw(st.sampled_from([0.0, 0.7]))}",
            f"scene.material.ks={draw(st.sampled_from([0.0, 0.5, 1.0]))}",
            f"scene.material.shininess={draw(st.sampled_from([0.0, 1.0, 12.5, 40.0]))}"]
    frames = []
    for _ in range((1 << bits) + draw(st.integers(1, 2))):
        if draw(st.integers(0, 4)) == 0:
            frames.append([])                      # idle: the FCM ages
            continue
        prev: list = []
        methods = [method] + draw(st.lists(st.sampled_from(MODES), max_size=2))
        frames.append([draw(batch(w, h, m, prev)) for m in methods])
    return (w, h), sets, frames, draw(st.integers(0, 2 ** 32 - 1))


# ------------------------------------------------------------ running both
def _edit(f, keep, edits, height):
    """Apply the drawn ctrl / row edits to the kept parameter sets."""
    for k, src in enumerate(keep.tolist()):
        zt, zw, rgb, half, col, rmi, swap, extra = edits[src]
        c = int(f["ctrl"][k])
        c &= ~(paramset.ZTEST_BIT | paramset.ZWRITE_BIT | paramset.RGBWRITE_BIT | paramset.BUF_BIT
               | (7 << paramset.RM_SHIFT))
        c |= ((paramset.ZTEST_BIT if zt else 0) | (paramset.ZWRITE_BIT if zw else 0)
              | (paramset.RGBWRITE_BIT if rgb else 0) | (paramset.BUF_BIT if half else 0)
              | (rmi << paramset.RM_SHIFT))
        if col:
            c ^= paramset.COLOURED_BIT
        if swap and (c & paramset.MODE_MASK) in (MODE_RM, MODE_GOURAUD):
            c ^= MODE_RM ^ MODE_GOURAUD
        f["ctrl"][k] = c
        if extra:                 # rows past the display's last row: empty spans
            f["n2"][k] += extra + max(0, height - int(f["y0"][k] + f["n1"][k] + f["n2"][k]))


def _records(cfg, lt, rng, b, size):
    """One batch's rows as both renderers take them: packed bytes (with
    extension records behind) or fields (extension in fields["ext"])."""
    method, tris, depth, edits = b
    w, h = size
    win = window_triangles(np.array(tris, np.int64))
    win[:, :, 2] = np.array(depth)
    win[:, :, 3] = rng.uniform(0.5, 2.0, (len(tris), 3)) if method == "phong" else 1.0
    normals = rng.normal(size=(len(tris), 3, 3))
    normals[:, :, 2] = np.abs(normals[:, :, 2]) * rng.choice([1, 1, 1, -1], (len(tris), 3))
    packed, side, st_ = window_parameter_sets(cfg, win, normals, method=method, lighting=lt)
    layout = cfg["visa"]["paramset_layout"]
    base, ext = extension.split_records(packed, layout)
    f = paramset.unpack(base, layout)
    _edit(f, st_["keep"], edits, h)
    if rng.integers(2):
        return None, f if ext is None else {**f, "ext": ext}, side
    rows = paramset.pack(f, layout)
    return rows if ext is None else np.concatenate([rows, ext], axis=1), None, side


def _same(fast, ref, what):
    diff = (fast.fb.color != ref.fb.color).any(-1)
    assert not diff.any(), (f"{what}: {int(diff.sum())} pixels differ, first (half, pixel) "
                            f"{np.argwhere(diff)[:3].tolist()}")
    assert np.array_equal(fast.zf.zmem, ref.zf.zmem), f"{what}: z-memory differs"
    assert np.array_equal(fast.zf.fcm, ref.zf.fcm), f"{what}: FCM differs"
    assert fast.zf.fc == ref.zf.fc, f"{what}: frame counter"
    assert fast.t == ref.t, f"{what}: VISA clock fast {fast.t} ps, reference {ref.t} ps"


def run_scene(scene):
    size, sets, frames, seed = scene
    cfg = small_cfg(*sets, width=size[0], height=size[1])
    rng = np.random.default_rng(seed)
    lt = Lighting(cfg, np.eye(4))
    fast, ref = FastVisa(cfg, lt), ReferenceVisa(cfg, lt)
    n = int(cfg["visa"]["rm_size"])
    # every RM memory distinct; a few words beyond 12 bits (read as 4095)
    maps = rng.integers(0, fx.RM_ONE + 1, (RM_SLOTS, n, n)).astype(np.uint16)
    maps[rng.random(maps.shape) < 0.01] = 0xFFFF
    for r in (fast, ref):
        r.load_rm(0, maps)
    for fno, batches in enumerate(frames):
        fast.begin_frame()
        ref.begin_frame()
        for bno, b in enumerate(batches):
            packed, fields, side = _records(cfg, lt, rng, b, size)
            dt_fast = fast.render(packed, side, fields=fields)
            dt_ref = ref.render(packed, side, fields=fields)
            _same(fast, ref, f"frame {fno} batch {bno} ({b[0]})")
            assert dt_fast == dt_ref, f"frame {fno} batch {bno}: batch time {dt_fast} != {dt_ref} ps"
        a, b_ = fast.end_frame(), ref.end_frame()
        for k in b_:
            assert a[k] == b_[k], f"frame {fno}: {k}: fast {a[k]} reference {b_[k]}"
        _same(fast, ref, f"frame {fno} end")
        assert np.array_equal(fast.image(), ref.image())


@pytest.mark.parametrize("method", MODES)
@PROPS
@given(data=st.data())
def test_kernel_equals_reference_on_random_scenes(method, data):
    run_scene(data.draw(scenes(method)))


# ------------------------------------------------------------ the comparison can fail
_TEST_AND_WRITE = ZFilter.test_and_write


def _test_and_write_le(self, p, z):
    """ZFilter.test_and_write with the z test "less or equal"."""
    if self.fcm[p] == self.fc and z == self.zmem[p]:
        self.comparisons += 1
        return True
    return _TEST_AND_WRITE(self, p, z)


def _test_and_write_older(self, p, z):
    """ZFilter.test_and_write taking "FCM older than FC" for stale: right
    until the frame counter wraps, then a stale entry looks current."""
    if self.fcm[p] > self.fc:
        self.comparisons += 1
        if z < self.zmem[p]:
            self.zmem[p] = z
            return True
        return False
    return _TEST_AND_WRITE(self, p, z)


def _span_pixels_slip(end):
    def span(x_left, x_right, width):
        # ceil(x - 1/2) written (x - 1/2 + 1) >> 16 at one end: a centre on that edge flips
        a = (x_left - fx.X_HALF + fx.X_ONE - (end != "left")) >> fx.X_FRAC_BITS
        b = (x_right - fx.X_HALF + fx.X_ONE - (end != "right")) >> fx.X_FRAC_BITS
        return max(a, 0), min(b, width)
    return span


SLIPS = {
    "z-less-equal": ("visa.zfilter.ZFilter.test_and_write", _test_and_write_le),
    "fcm-older-than-fc": ("visa.zfilter.ZFilter.test_and_write", _test_and_write_older),
    "left-tie": ("visa.scanline.span_pixels", _span_pixels_slip("left")),
    "right-tie": ("visa.scanline.span_pixels", _span_pixels_slip("right")),
}


@pytest.mark.parametrize("slip", list(SLIPS))
def test_planted_slips_are_seen(slip, monkeypatch):
    """Each slip, planted in the reference, fails the comparison within
    the examples one mode's property runs (no shrinking: only that it
    fails is asserted)."""
    target, fn = SLIPS[slip]
    monkeypatch.setattr(target, fn)

    @settings(PROPS, phases=[Phase.explicit, Phase.generate])
    @given(st.data())
    def prop(data):
        run_scene(data.draw(scenes("gouraud")))
    with pytest.raises(AssertionError):
        prop()
