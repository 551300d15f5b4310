"""The fused fast path (FastVisa / visa.fast.kernel.render_batch) against the
plain-Python scalar reference (visa.reference), bit for bit: both frame
buffer halves, z-memory, frame counter memory, every counter and the VISA
clock, over consecutive frames (Z-filter state carried)."""
from __future__ import annotations

import numpy as np
import pytest

from conftest import Scene, small_cfg
from visa import paramset as ps
from visa.reference import ReferenceVisa, render_reference
from visa.renderer import FastVisa

SCENES = {
    # name: (mesh, resolution, overrides)
    "sphere-rm": ("sphere", 8, ["scene.spin_deg_per_frame=11"]),
    "sphere-near-plane": ("sphere", 10, ["camera.eye=[0.2, 0.1, 1.6]", "camera.near=0.68",
                                         "scene.spin_deg_per_frame=9"]),
    "torus-gouraud": ("torus", 10, ["visa.shading=gouraud", "camera.eye=[0.5, 1.2, 2.0]",
                                    "scene.spin_deg_per_frame=15"]),
    "torus-edges-compact": ("torus", 9, ["camera.eye=[0.0, 0.4, 1.9]", "camera.target=[0.9, 0.1, 0.0]",
                                         "visa.paramset_layout=compact", "visa.bank_sequence=plain",
                                         "visa.bank_fifo=1", "scene.spin_deg_per_frame=20"]),
    "sphere-gouraud-infinite-fcm2": ("sphere", 7, ["visa.shading=gouraud", "visa.local_viewer=false",
                                                   "visa.fcm_bits=2", "camera.eye=[1.2, 0.3, 1.8]",
                                                   "scene.spin_deg_per_frame=13"]),
    "torus-coloured-lights": ("torus", 8, [
        "scene.lights=[{direction=[1.0, 1.0, 1.0], color=[1.0, 0.4, 0.2]},"
        " {direction=[-1.0, 0.2, 0.5], color=[0.1, 0.3, 0.9]}]",
        "camera.eye=[0.3, -1.0, 2.2]", "visa.rm_size=90", "visa.atan_bits=7",
        "scene.spin_deg_per_frame=25"]),
    # modes 3 and 4 against their own scalar references (extension records)
    "sphere-fast-phong": ("sphere", 8, ["visa.shading=fast-phong", "scene.spin_deg_per_frame=13"]),
    "torus-fast-phong-coloured-lights-infinite": ("torus", 8, [
        "visa.shading=fast-phong", "visa.local_viewer=false", "visa.fcm_bits=2",
        "scene.lights=[{direction=[1.0, 1.0, 1.0], color=[1.0, 0.4, 0.2]},"
        " {direction=[-1.0, 0.2, 0.5], color=[0.1, 0.3, 0.9]}]",
        "camera.eye=[0.3, -1.0, 2.2]", "scene.spin_deg_per_frame=21"]),
    "torus-polar-angle": ("torus", 9, ["visa.shading=polar-angle", "camera.eye=[0.5, 1.2, 2.0]",
                                       "scene.spin_deg_per_frame=15"]),
    "sphere-polar-angle-coloured-lights-compact": ("sphere", 8, [
        "visa.shading=polar-angle", "visa.paramset_layout=compact", "scene.material.shininess=0",
        "scene.lights=[{direction=[0.2, 1.0, 1.0], color=[0.9, 0.9, 0.3]},"
        " {direction=[-1.0, -0.4, 0.6], color=[0.2, 0.5, 1.0]}]",
        "scene.spin_deg_per_frame=19"]),
}


def run_both(cfg, scene, frames=3, check_phong_tolerance=None):
    fast = FastVisa(cfg, scene.lighting)
    ref = ReferenceVisa(cfg, scene.lighting)
    fast.load_rm(0, scene.maps)
    ref.load_rm(0, scene.maps)
    geo = []
    for f in range(frames):
        out = scene.frame(f)
        geo.append(out.stats)
        fast.begin_frame()
        ref.begin_frame()
        # the reference's own (z, FC) state must agree before every frame
        assert fast.zf.fc == ref.zf.fc
        fast.render(out.packed, out.side)
        ref.render(out.packed, out.side)
        a, b = fast.end_frame(), ref.end_frame()
        for k in b:
            assert a[k] == b[k], f"frame {f}: {k}: fast {a[k]} reference {b[k]}"
        assert fast.t == ref.t, f"frame {f}: VISA clock fast {fast.t} ps, reference {ref.t} ps"
        if check_phong_tolerance is None:
            assert np.array_equal(fast.fb.color, ref.fb.color), (
                f"frame {f}: {int((fast.fb.color != ref.fb.color).any(-1).sum())} pixels differ")
        else:
            d = np.abs(fast.fb.color.astype(int) - ref.fb.color.astype(int))
            assert d.max() <= check_phong_tolerance
        assert np.array_equal(fast.image(), ref.image())
        assert np.array_equal(fast.zf.zmem, ref.zf.zmem), f"frame {f}: z-memory differs"
        assert np.array_equal(fast.zf.fcm, ref.zf.fcm), f"frame {f}: FCM differs"
        assert a["pixels_written"] > 0
    return fast, ref, geo, a


@pytest.mark.parametrize("name", list(SCENES))
def test_fast_path_equals_reference(name):
    mesh, res, sets = SCENES[name]
    cfg = small_cfg(*sets)
    scene = Scene(cfg, mesh, res)
    fast, ref, geo, last = run_both(cfg, scene, frames=3)
    # the scenes exercise what their names say
    if "near-plane" in name:
        assert sum(g["clipped"] for g in geo) > 0
    if "edges" in name or "near-plane" in name:
        img = ref.image()
        bg = img[0, 0].copy() * 0
        edge = np.concatenate([img[:, 0], img[:, -1], img[0], img[-1]])
        assert (edge != bg).any(-1).sum() > 10, "nothing drawn at the screen edges"
    if mesh == "torus":
        assert last["pixels_hidden"] > 0 and last["z_comparisons"] > 0


@pytest.mark.parametrize("shininess", [32, 0])
def test_phong_fast_path_equals_reference(shininess):
    cfg = small_cfg("visa.shading=phong", "scene.spin_deg_per_frame=17",
                    f"scene.material.shininess={shininess}", width=64, height=48)
    scene = Scene(cfg, "sphere", 6)
    run_both(cfg, scene, frames=2, check_phong_tolerance=1)


def test_reference_sees_a_wrong_kernel_result():
    """The comparison can fail: one flipped parameter-set bit shows."""
    cfg = small_cfg("scene.spin_deg_per_frame=0")
    scene = Scene(cfg, "sphere", 8)
    out = scene.frame(0)
    f = ps.unpack(out.packed)
    fast = FastVisa(cfg, scene.lighting)
    fast.load_rm(0, scene.maps)
    fast.begin_frame()
    fast.render(None, fields=f)
    fast.end_frame()
    g = {k: v.copy() for k, v in f.items()}
    g["dzdx"][len(g["dzdx"]) // 2] += 1 << 12
    g["n"][0, 0] += 1 << 27
    imgs, zmems, _ = render_reference(cfg, [g], rms=scene.maps, lighting=scene.lighting)
    assert not np.array_equal(fast.zf.zmem.reshape(zmems[0].shape), zmems[0])
    assert not np.array_equal(fast.image(), imgs[0])


def test_render_reference_helper_matches_renderer_over_frames():
    cfg = small_cfg("visa.shading=gouraud", "scene.spin_deg_per_frame=30", width=64, height=48)
    scene = Scene(cfg, "torus", 8)
    outs = [scene.frame(f) for f in range(3)]
    imgs, zmems, stats = render_reference(cfg, [ps.unpack(o.packed) for o in outs],
                                          rms=scene.maps, lighting=scene.lighting)
    fast = FastVisa(cfg, scene.lighting)
    fast.load_rm(0, scene.maps)
    for f, o in enumerate(outs):
        fast.begin_frame()
        fast.render(o.packed)
        st = fast.end_frame()
        assert np.array_equal(fast.image(), imgs[f])
        assert np.array_equal(fast.zf.zmem.reshape(48, 64), zmems[f])
        assert st["z_comparisons_skipped"] == stats[f]["z_comparisons_skipped"]
        assert st["z_comparisons"] == stats[f]["z_comparisons"]


@pytest.mark.parametrize("ctrl_clear", [ps.ZTEST_BIT, ps.ZWRITE_BIT, ps.ZTEST_BIT | ps.ZWRITE_BIT])
def test_z_control_bits(ctrl_clear):
    """z-test / z-write disabled per parameter set: same result both ways."""
    cfg = small_cfg("scene.spin_deg_per_frame=40", width=64, height=48)
    scene = Scene(cfg, "torus", 8)
    fast = FastVisa(cfg, scene.lighting)
    ref = ReferenceVisa(cfg, scene.lighting)
    fast.load_rm(0, scene.maps)
    ref.load_rm(0, scene.maps)
    for fr in range(3):
        f = ps.unpack(scene.frame(fr).packed)
        f["ctrl"][::3] &= ~ctrl_clear
        for r in (fast, ref):
            r.begin_frame()
            r.render(None, fields=f)
        a, b = fast.end_frame(), ref.end_frame()
        assert a == {**a, **b}
        assert np.array_equal(fast.fb.color, ref.fb.color)
        assert np.array_equal(fast.zf.zmem, ref.zf.zmem)
        assert np.array_equal(fast.zf.fcm, ref.zf.fcm)


def test_rgb_write_enable_bit():
    """Parameter sets with RGB-write enable clear update z but not colour
    (a z-only pass); the reference masks the colour write."""
    cfg = small_cfg("scene.spin_deg_per_frame=0", width=64, height=48)
    scene = Scene(cfg, "torus", 8)
    f = ps.unpack(scene.frame(0).packed)
    f["ctrl"][::2] &= ~ps.RGBWRITE_BIT
    fast, ref = FastVisa(cfg, scene.lighting), ReferenceVisa(cfg, scene.lighting)
    for r in (fast, ref):
        r.load_rm(0, scene.maps)
        r.begin_frame()
        r.render(None, fields=f)
    a, b = fast.end_frame(), ref.end_frame()
    assert a == {**a, **b}
    assert np.array_equal(fast.zf.zmem, ref.zf.zmem)
    assert not np.array_equal(ref.image(), image_with_every_colour_write(cfg, scene, f))
    assert np.array_equal(fast.image(), ref.image())


def image_with_every_colour_write(cfg, scene, f):
    g = {k: v.copy() for k, v in f.items()}
    g["ctrl"] |= ps.RGBWRITE_BIT
    r = ReferenceVisa(cfg, scene.lighting)
    r.load_rm(0, scene.maps)
    r.begin_frame()
    r.render(None, fields=g)
    r.end_frame()
    return r.image()
