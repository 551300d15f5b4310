"""A VISA's screen region (scissor), for the sort-first tile split: with
the full display it changes nothing; a tile draws the full render's pixels
inside it and nothing outside, its counters and time count only its
pixels (the 2x2 tiles' pixel counters sum to the full render's); the fast
kernel equals the scalar reference with a region; bad regions are
refused."""
from __future__ import annotations

import numpy as np
import pytest

from conftest import Scene, small_cfg, window_triangles
from manna.setup import setup
from visa import extension
from visa import paramset as ps
from visa.reference import ReferenceVisa
from visa.renderer import FastVisa
from visa.scanline import scanline_initializer

W, H = 64, 48
# the counters of pixels, each decided per pixel: a partition of the
# screen partitions them (scanlines and parameter sets: every tile's SI
# steps every scanline it is sent)
PIXEL_KEYS = ("pixels_generated", "pixels_written", "pixels_hidden", "pixels_screened",
              "z_comparisons", "z_comparisons_skipped")

SCENES = {
    # name: (mesh, resolution, overrides); the edges scene crosses the display's borders
    "sphere-rm": ("sphere", 8, ["scene.spin_deg_per_frame=11"]),
    "torus-edges-gouraud": ("torus", 9, ["visa.shading=gouraud", "camera.eye=[0.0, 0.4, 1.9]",
                                         "camera.target=[0.9, 0.1, 0.0]", "visa.paramset_layout=compact",
                                         "visa.bank_sequence=plain", "scene.spin_deg_per_frame=20"]),
    "sphere-fast-phong": ("sphere", 8, ["visa.shading=fast-phong", "scene.spin_deg_per_frame=13"]),
    "torus-polar-angle": ("torus", 8, ["visa.shading=polar-angle", "camera.eye=[0.5, 1.2, 2.0]",
                                       "scene.spin_deg_per_frame=15"]),
    "sphere-phong": ("sphere", 6, ["visa.shading=phong", "scene.spin_deg_per_frame=17"]),
}

# regions splitting triangles: an odd interior box, a single column, a
# single row, a corner tile touching two display edges
REGIONS = [(13, 7, 45, 38), (31, 0, 32, H), (0, 23, W, 24), (40, 30, W, H)]
# 2x2 tile splits: at the centre and off it
SPLITS = [(W // 2, H // 2), (19, 29)]


class Hand:
    """Gouraud triangles placed by hand: overlapping at two depths (hidden
    pixels), some over the display's edges, and a screen-door one."""
    lighting = None
    maps = None

    def __init__(self, cfg):
        self.cfg = cfg

    def frame(self, f):
        tris = np.array([[(-9, -6), (50, 4), (8, 40)],
                         [(20, 10), (70, 30), (30, 53)],
                         [(5, 20), (60, 18), (33, 47)]], np.float64) + f
        batches = []
        for k, (depth, transp) in enumerate(((0.5, 0), (0.3, 0), (0.4, 170))):
            t = np.rint(tris[k:k + 1] * 256).astype(np.int64)
            if ((t[0, 1, 0] - t[0, 0, 0]) * (t[0, 2, 1] - t[0, 0, 1])
                    - (t[0, 2, 0] - t[0, 0, 0]) * (t[0, 1, 1] - t[0, 0, 1])) > 0:
                t = t[:, ::-1]       # the winding setup keeps
            shade = np.array([[[0.2, 0.5, 0.9], [0.9, 0.3, 0.1], [0.5, 0.8, 0.4]]])
            packed, keep, _ = setup(window_triangles(t, depth), shade, width=W, height=H,
                                    mode="gouraud", hue_deg=40.0 * k, saturation=0.6,
                                    transp=transp)
            assert len(keep) == 1
            batches.append(packed)
        return _Out(np.concatenate(batches), None)


class _Out:
    def __init__(self, packed, side):
        self.packed, self.side = packed, side


def scene_of(name):
    if name == "hand":
        cfg = small_cfg("visa.shading=gouraud", width=W, height=H)
        return cfg, Hand(cfg)
    mesh, res, sets = SCENES[name]
    cfg = small_cfg(*sets, width=W, height=H)
    return cfg, Scene(cfg, mesh, res)


def run(cfg, scene, region=None, frames=2, cls=FastVisa, first=None):
    """Per frame: (batch time, stats, shown image, z-memory, FCM, clock);
    first: a region set before `region`."""
    r = cls(cfg, scene.lighting)
    if scene.maps is not None:
        r.load_rm(0, scene.maps)
    for reg in (first, region):
        if reg is not None:
            r.set_region(*reg)
    out = []
    for f in range(frames):
        o = scene.frame(f)
        r.begin_frame()
        dt = r.render(o.packed, o.side)
        st = r.end_frame()
        out.append((dt, st, r.image().copy(), r.zf.zmem.reshape(H, W).copy(),
                    r.zf.fcm.reshape(H, W).copy(), r.t))
    return out


def background(cfg):
    return np.rint(np.asarray(cfg["display"]["background"], np.float64) * 255).astype(np.uint8)


def inside(region):
    x0, y0, x1, y1 = region
    m = np.zeros((H, W), bool)
    m[y0:y1, x0:x1] = True
    return m


ALL = ["hand", *SCENES]


# ---- (a) the full display as region changes nothing ----------------------

@pytest.mark.parametrize("name", ["hand", "torus-edges-gouraud", "sphere-fast-phong"])
def test_full_display_region_is_the_default(name):
    cfg, scene = scene_of(name)
    r = FastVisa(cfg)
    assert r.region == (0, 0, W, H)
    plain = run(cfg, scene)
    for got in (run(cfg, scene, region=(0, 0, W, H)),
                run(cfg, scene, region=(0, 0, W, H), first=(3, 4, 20, 30))):
        for (dt, st, img, z, fcm, t), (dt0, st0, img0, z0, fcm0, t0) in zip(got, plain):
            assert dt == dt0 and t == t0 and st == st0
            assert np.array_equal(img, img0) and np.array_equal(z, z0) and np.array_equal(fcm, fcm0)
    # and the default is the display scissor itself: the pixels the scalar
    # SI gives without a region, here over the display's edges too
    layout = cfg["visa"]["paramset_layout"]
    for f, (_, st, *_rest) in enumerate(plain):
        fields = ps.unpack(extension.split_records(scene.frame(f).packed, layout)[0], layout)
        n = 0
        for k in range(len(fields["ctrl"])):
            p = {m: (tuple(int(c) for c in fields[m][k]) if fields[m].ndim > 1 else int(fields[m][k]))
                 for m in ps.FIELDS}
            n += sum(b - a for _, a, b, _ in scanline_initializer(p, W, H) if b > a)
        assert st["pixels_generated"] == n


def test_scenes_reach_the_display_edges():
    """The edge cases above are exercised: drawing at every display border."""
    for name in ("hand", "torus-edges-gouraud"):
        cfg, scene = scene_of(name)
        img = run(cfg, scene, frames=1)[0][2]
        drawn = (img != background(cfg)).any(-1)
        assert drawn[:, 0].any() or drawn[:, -1].any(), name
        assert drawn[0].any() or drawn[-1].any(), name


# ---- (b) a tile draws the full render's pixels inside it, nothing outside --

@pytest.mark.parametrize("name", ALL)
@pytest.mark.parametrize("region", REGIONS, ids=str)
def test_tile_is_the_full_render_inside_background_outside(name, region):
    cfg, scene = scene_of(name)
    full = run(cfg, scene)
    tile = run(cfg, scene, region=region)
    m = inside(region)
    bg = background(cfg)
    for (dt, st, img, z, fcm, _), (dt0, st0, img0, z0, fcm0, _) in zip(tile, full):
        drawn0 = (img0 != bg).any(-1)
        assert drawn0[m].any() and drawn0[~m].any(), "the region does not split the image"
        assert np.array_equal(img[m], img0[m])
        assert (img[~m] == bg).all()
        assert np.array_equal(z[m], z0[m]) and np.array_equal(fcm[m], fcm0[m])
        assert 0 < st["pixels_generated"] < st0["pixels_generated"]
        assert st["scanlines"] == st0["scanlines"] and st["parameter_sets"] == st0["parameter_sets"]
        # fewer pixels, no later end; strictly earlier where the PCC, not
        # the SI's scanline steps, bounds the time (the hand scene's long spans)
        assert dt < dt0 if name == "hand" else dt <= dt0


@pytest.mark.parametrize("name", ALL)
@pytest.mark.parametrize("split", SPLITS, ids=str)
def test_quadrant_counters_sum_to_the_full_render(name, split):
    cfg, scene = scene_of(name)
    sx, sy = split
    quads = [(0, 0, sx, sy), (sx, 0, W, sy), (0, sy, sx, H), (sx, sy, W, H)]
    full = run(cfg, scene)
    runs = [run(cfg, scene, region=q) for q in quads]
    bg = background(cfg)
    for f, (_, st0, img0, z0, fcm0, _) in enumerate(full):
        img = np.empty_like(img0)
        for q, out in zip(quads, runs):
            m = inside(q)
            tile_img = out[f][2]
            img[m] = tile_img[m]
            assert (tile_img[~m] == bg).all()
        assert np.array_equal(img, img0), f"frame {f}: the tiles do not compose the full image"
        for k in PIXEL_KEYS:
            assert sum(out[f][1][k] for out in runs) == st0[k], f"frame {f}: {k}"
        assert all(out[f][1]["scanlines"] == st0["scanlines"] for out in runs)
        # each tile's time counts only its pixels (the SI's steps: all scanlines)
        assert all(out[f][0] < full[f][0] if name == "hand" else out[f][0] <= full[f][0]
                   for out in runs)
    assert sum(out[-1][1]["pixels_generated"] for out in runs) > 0


# ---- (c) the fast kernel against the scalar reference, with a region ---------

@pytest.mark.parametrize("name", ["hand", "sphere-rm", "torus-edges-gouraud", "sphere-fast-phong",
                                  "torus-polar-angle"])
@pytest.mark.parametrize("region", [REGIONS[0], REGIONS[1], (0, 0, W // 2, H // 2)], ids=str)
def test_kernel_equals_reference_with_a_region(name, region):
    cfg, scene = scene_of(name)
    fast = run(cfg, scene, region=region)
    ref = run(cfg, scene, region=region, cls=ReferenceVisa)
    for f, ((dt, st, img, z, fcm, t), (rdt, rst, rimg, rz, rfcm, rt)) in enumerate(zip(fast, ref)):
        for k in rst:
            assert st[k] == rst[k], f"frame {f}: {k}: fast {st[k]} reference {rst[k]}"
        assert dt == rdt and t == rt, f"frame {f}: VISA time fast {dt} ps, reference {rdt} ps"
        assert np.array_equal(img, rimg), f"frame {f}: {int((img != rimg).any(-1).sum())} pixels differ"
        assert np.array_equal(z, rz) and np.array_equal(fcm, rfcm)
        assert st["pixels_written"] > 0


# ---- (d) bad regions ---------------------------------------------------------

BAD = [(0, 0, 0, H), (10, 5, 10, 20), (20, 5, 10, 20), (0, 30, W, 30), (-1, 0, W, H),
       (0, -1, W, H), (0, 0, W + 1, H), (0, 0, W, H + 1), (0.5, 0, W, H), (0, 0, W, None)]


@pytest.mark.parametrize("cls", [FastVisa, ReferenceVisa])
@pytest.mark.parametrize("region", BAD, ids=str)
def test_bad_region_is_refused(cls, region):
    r = cls(small_cfg(width=W, height=H))
    r.set_region(2, 3, 40, 30)
    x0, y0, x1, y1 = region
    with pytest.raises(ValueError, match=rf"x0={x0}, y0={y0}, x1={x1}, y1={y1}"):
        r.set_region(*region)
    assert r.region == (2, 3, 40, 30), "a refused region must leave the old one"


def test_region_is_ints():
    r = FastVisa(small_cfg(width=W, height=H))
    r.set_region(np.int64(1), 2, np.int32(3), 4)
    assert r.region == (1, 2, 3, 4) and all(type(v) is int for v in r.region)
