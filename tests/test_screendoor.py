"""Screen-door transparency (visa.screendoor): the ordered-dither masks,
the span loop (visa.fast.kernel) held bit for bit against the scalar
reference (visa.reference) with transparent and opaque parameter sets
overlapping, write-only behaviour (no z, no colour where the mask
removes a pixel), the mask fixed to the screen, and the blended reference
of study accuracy."""
from __future__ import annotations

import numpy as np
import pytest

from conftest import Scene, small_cfg
from manna.channels import channels
from manna.mesh import make_builtin_fixed
from manna.objects import build_scene
from manna.pipeline import node_frame, transp_byte
from manna.reflectance import Lighting, reflectance_maps
from manna.scene import calibration_camera
from mannavisa.config import config_from_text
from mannavisa.studies import accuracy as acc
from mannavisa.studies import metrics as mt
from visa import paramset as ps
from visa import screendoor as sd
from visa.reference import ReferenceVisa
from visa.renderer import FastVisa


def test_mask_levels_cover_what_they_say():
    assert sd.level(0) == 0 and sd.level(255) == 16 and sd.level(128) == 8
    assert sorted(sd.BAYER4.tolist()) == list(range(16))
    prev = np.zeros((4, 4), bool)
    for lvl in range(17):
        m = np.array([[sd.screened(lvl, x, y) for x in range(4)] for y in range(4)])
        assert m.sum() == lvl                       # lvl of every 16 pixels removed
        assert (m >= prev).all()                    # a higher level removes a superset
        prev = m
        # periodic: the same on every 4 x 4 tile
        assert all(sd.screened(lvl, x + 4 * i, y + 8 * j) == m[y, x]
                   for x in range(4) for y in range(4) for i in range(3) for j in range(2))
    for t in (0.0, 0.25, 0.5, 0.8, 1.0):
        assert sd.coverage(transp_byte(t)) == pytest.approx(1.0 - t, abs=1 / 32)


def two_layers(cfg, frame=0, transparency=0.45):
    """An opaque torus behind a transparent sphere, as one batch."""
    ch = channels(cfg)[0]
    lt = Lighting(cfg, ch.view)
    back = node_frame(make_builtin_fixed("torus", 9), cfg, lt, np.eye(4), ch.view, ch.proj)
    m = np.diag([0.6, 0.6, 0.6, 1.0])
    m[:3, 3] = [0.3, 0.1, 1.0]
    front = node_frame(make_builtin_fixed("sphere", 8), cfg, lt, m, ch.view, ch.proj,
                       transparency=transparency)
    assert (ps.unpack(front.packed, cfg["visa"]["paramset_layout"])["transp"] == transp_byte(transparency)).all()
    side = None if front.side is None else np.concatenate([back.side, front.side])
    return lt, np.concatenate([front.packed, back.packed]), side


@pytest.mark.parametrize("sets", [(), ("visa.shading=gouraud",), ("visa.shading=phong",),
                                  ("visa.paramset_layout=compact", "visa.bank_fifo=1")])
def test_kernel_equals_reference_with_transparency(sets):
    cfg = small_cfg(*sets)
    lt, packed, side = two_layers(cfg)
    maps = reflectance_maps(lt, int(cfg["visa"]["rm_size"]))
    fast, ref = FastVisa(cfg, lt), ReferenceVisa(cfg, lt)
    fast.load_rm(0, maps)
    ref.load_rm(0, maps)
    for f in range(2):
        fast.begin_frame()
        ref.begin_frame()
        fast.render(packed, side)
        ref.render(packed, side)
        a, b = fast.end_frame(), ref.end_frame()
        for k in b:
            assert a[k] == b[k], f"frame {f}: {k}: fast {a[k]} reference {b[k]}"
        assert fast.t == ref.t
        tol = 1 if "phong" in str(sets) else 0
        assert np.abs(fast.fb.color.astype(int) - ref.fb.color.astype(int)).max() <= tol
        assert np.array_equal(fast.zf.zmem, ref.zf.zmem) and np.array_equal(fast.zf.fcm, ref.zf.fcm)
        assert a["pixels_screened"] > 100
        assert a["pixels_generated"] == a["pixels_written"] + a["pixels_hidden"]


def test_screened_pixels_write_neither_z_nor_colour():
    """Front (transparent) drawn first: where its mask removes a pixel the
    opaque surface behind shows, with its own z; elsewhere the front's."""
    cfg = small_cfg()
    lt, packed, side = two_layers(cfg)
    maps = reflectance_maps(lt, int(cfg["visa"]["rm_size"]))
    fr = ps.unpack(packed)
    front = packed[fr["transp"] > 0]
    back = packed[fr["transp"] == 0]
    imgs = {}
    for name, batch in (("both", packed), ("front", front), ("back", back)):
        r = FastVisa(cfg, lt)
        r.load_rm(0, maps)
        r.begin_frame()
        r.render(batch, None)
        cov = (r.zf.fcm == r.zf.fc).reshape(r.height, r.width).copy()
        z = r.zf.zmem.reshape(r.height, r.width).copy()
        r.end_frame()
        imgs[name] = (r.image().copy(), cov, z)
    img, cov, z = imgs["both"]
    fimg, fcov, fz = imgs["front"]
    bimg, bcov, bz = imgs["back"]
    # the front's own coverage is its mask: no covered pixel is a screened one
    lvl = sd.level(int(fr["transp"].max()))
    assert not any(sd.screened(lvl, x, y) for y, x in zip(*np.nonzero(fcov)))
    # where the front is drawn (and nearer) it shows; where only the back is, the back
    only_back = bcov & ~fcov
    assert only_back.sum() > 50
    assert np.array_equal(img[only_back], bimg[only_back]) and np.array_equal(z[only_back], bz[only_back])
    near = fcov & (~bcov | (fz < bz))
    assert np.array_equal(img[near], fimg[near])


def test_the_mask_stays_put_between_frames():
    """No temporal dither: a still transparent scene renders the same
    frame after frame (and both halves of the double buffer agree)."""
    cfg = small_cfg()
    lt, packed, side = two_layers(cfg)
    r = FastVisa(cfg, lt)
    r.load_rm(0, reflectance_maps(lt, int(cfg["visa"]["rm_size"])))
    out = []
    for f in range(3):
        r.begin_frame()
        r.render(packed, None)
        r.end_frame()
        out.append(r.image().copy())
    assert np.array_equal(out[0], out[1]) and np.array_equal(out[1], out[2])


def test_blended_reference_and_the_screen_door_point():
    text = ("[display]\nwidth = 128\nheight = 96\n[[scene.lights]]\ndirection = [1.0, 1.0, 1.0]\n"
            '[[scene.objects]]\nmesh = "sphere"\n'
            '[[scene.objects]]\nmesh = "sphere"\ntransparency = 0.5\nhue = 200.0\n'
            "transform = [[0.4, 0, 0, 0.3], [0, 0.4, 0, 0], [0, 0, 0.4, 1.3], [0, 0, 0, 1]]\n")
    cfg = config_from_text(text, "t.toml")
    scene = acc.transparency_scene(cfg)
    ref_img, ref_cov = acc.blended_reference(cfg, scene)[0]
    phong = acc.render_run(acc.with_settings(cfg, visa__shading="phong"), 1, scene).frames[0]
    # alpha 1 (transparency 0) blends to the plain z-buffered render
    solid = config_from_text(text.replace("transparency = 0.5", "transparency = 0.0"), "t.toml")
    solid_scene = build_scene(solid, *calibration_camera(solid))
    opaque = acc.render_run(acc.with_settings(solid, visa__shading="phong"), 1, solid_scene).frames[0]
    assert np.array_equal(acc.blended_reference(solid, solid_scene)[0][0], opaque.image)
    # half transparent: the screen door averages to the blend over its 4 x 4 period
    box = mt.psnr(acc.box4(ref_img), acc.box4(phong.image), acc.box4_mask(ref_cov))
    per_pixel = mt.psnr(ref_img, phong.image, ref_cov)
    assert box > 35.0 and per_pixel < box - 10
    rows = acc.transparency_rows(cfg)
    assert [r["knob"] for r in rows] == ["reflectance-map transparency=0.5", "phong transparency=0.5"]
    assert rows[1]["psnr_box4_db"] == pytest.approx(box)
    for r in rows:
        assert r["method"] == "screen-door" and r["hw_ops_per_frame"] > 0 and not r["pareto_hw"]
    # the study adds its own transparent sphere to a scene without one
    added = acc.transparency_scene(small_cfg())
    assert [o.transparency for o in added.objects] == [0.0, acc.STUDY_TRANSPARENCY]


def test_scene_fixture_unchanged_by_transparency_default():
    cfg = small_cfg()
    out = Scene(cfg).frame(0)
    assert (ps.unpack(out.packed)["transp"] == 0).all()
