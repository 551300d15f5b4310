"""`phong` shading mode (the float64 reference shader of the fast path)
against a per-pixel value computed here from the mesh alone: snapped window
vertices, screen barycentrics at the pixel centre, perspective-correct
normal and eye position, the lighting formula, colorsys HLS -> RGB."""
from __future__ import annotations

import colorsys

import numpy as np
import pytest

from conftest import Scene, small_cfg
from manna.camera import look_at, perspective
from visa.renderer import FastVisa

W, H = 96, 80


def expected_image(cfg, mesh):
    """Returns (rgb (H, W, 3) int, mask of pixels strictly inside exactly
    one front triangle)."""
    cam, sc = cfg["camera"], cfg["scene"]
    view = look_at(cam["eye"], cam["target"], cam["up"])
    proj = perspective(cam["fov_y"], W / H, cam["near"], cam["far"])
    p4 = np.c_[mesh.positions, np.ones(len(mesh.positions))]
    eye = (p4 @ view.T)[:, :3]
    clip = p4 @ (proj @ view).T
    assert (np.abs(clip[:, :3]) < clip[:, 3:4]).all(), "keep the mesh inside the frustum"
    ndc = clip[:, :3] / clip[:, 3:4]
    sx = np.rint((ndc[:, 0] + 1) * 0.5 * W * 256) / 256
    sy = np.rint((1 - ndc[:, 1]) * 0.5 * H * 256) / 256
    inv_w = 1.0 / clip[:, 3]
    nrm = mesh.normals @ np.linalg.inv(view[:3, :3])      # = (inv(V)^T n) per row
    lights = []
    for lt in sc["lights"]:
        d = view[:3, :3] @ np.asarray(lt["direction"], float)
        lights.append((d / np.linalg.norm(d), np.asarray(lt["color"], float)))
    m = sc["material"]
    ka, kd, ks, shin = m["ka"], m["kd"], m["ks"], m["shininess"]
    hue = (round(sc["hue"] / 360 * 65536) & 0xFFFF) / 65536      # as the parameter set carries it
    sat = round(sc["saturation"] * 255) / 255

    yy, xx = np.mgrid[0:H, 0:W]
    cx, cy = xx + 0.5, yy + 0.5
    hits = np.zeros((H, W), int)
    rgb = np.zeros((H, W, 3), int)
    for f in mesh.faces:
        x0, x1, x2 = sx[f]
        y0, y1, y2 = sy[f]
        area = (x1 - x0) * (y2 - y0) - (x2 - x0) * (y1 - y0)
        if area >= 0:                                         # back facing (y down)
            continue
        b1 = ((cx - x0) * (y2 - y0) - (x2 - x0) * (cy - y0)) / area
        b2 = ((x1 - x0) * (cy - y0) - (cx - x0) * (y1 - y0)) / area
        b0 = 1 - b1 - b2
        inside = (b0 > 1e-3) & (b1 > 1e-3) & (b2 > 1e-3)
        if not inside.any():
            continue
        hits[inside] += 1
        b = np.stack([b0[inside], b1[inside], b2[inside]], -1) * inv_w[f]
        b /= b.sum(-1, keepdims=True)
        n = b @ nrm[f]
        n /= np.linalg.norm(n, axis=-1, keepdims=True)
        if cfg["visa"]["local_viewer"]:
            p = b @ eye[f]
            v = -p / np.linalg.norm(p, axis=-1, keepdims=True)
        else:
            v = np.broadcast_to([0.0, 0.0, 1.0], n.shape)
        L = np.full(n.shape, ka)
        for d, col in lights:
            ndl = n @ d
            r = 2 * ndl[:, None] * n - d
            rv = (r * v).sum(-1)
            spec = ks * np.maximum(rv, 0.0) ** shin              # 0^0 = 1
            L += np.where(ndl > 0, kd * ndl + spec, 0.0)[:, None] * col
        L = np.clip(L, 0, 1)
        out = np.array([[colorsys.hls_to_rgb(hue, l[c], sat)[c] for c in range(3)] for l in L])
        rgb[inside] = np.floor(np.clip(out, 0, 1) * 255 + 0.5).astype(int)
    return rgb, hits == 1


@pytest.mark.parametrize("local_viewer", [True, False])
@pytest.mark.parametrize("eye,lights,shininess", [
    ("[0.0, 0.0, 3.2]", None, 20),
    ("[0.8, 0.5, 2.9]", "[{direction=[-1.0, 0.5, 1.0], color=[1.0, 1.0, 1.0]},"
                        " {direction=[0.3, -1.0, 0.6], color=[1.0, 0.5, 0.25]}]", 20),
    ("[0.3, -0.6, 3.0]", None, 0),
])
def test_phong_pixels_match_an_independent_computation(local_viewer, eye, lights, shininess):
    sets = ["visa.shading=phong", f"visa.local_viewer={'true' if local_viewer else 'false'}",
            f"camera.eye={eye}", f"scene.material.shininess={shininess}", "scene.hue=200",
            "scene.material.ks=0.3"]
    if lights:
        sets.append(f"scene.lights={lights}")
    cfg = small_cfg(*sets, width=W, height=H)
    scene = Scene(cfg, "sphere", 7)
    vr = FastVisa(cfg, scene.lighting)
    vr.begin_frame()
    out = scene.frame(0)
    assert out.stats["clipped"] == 0
    vr.render(out.packed, out.side)
    vr.end_frame()
    img = vr.image().astype(int)
    want, ok = expected_image(cfg, scene.mesh)
    assert ok.sum() > 1500
    d = np.abs(img[ok] - want[ok])
    assert d.max() <= 1, f"{int((d > 1).any(-1).sum())} pixels off by more than 1, max {d.max()}"
    # the test sees shading, not just coverage: a highlight and a dark side
    lum = want[ok].sum(-1)
    assert lum.max() - lum.min() > (200 if shininess else 100)


def test_local_viewer_moves_the_highlight():
    """The check above can fail: the same pixels differ between local viewer
    and viewer at infinity by far more than 1 (close camera, sharp highlight)."""
    imgs = []
    for lv in ("true", "false"):
        cfg = small_cfg("visa.shading=phong", f"visa.local_viewer={lv}", "camera.eye=[0.8, 0.5, 2.9]",
                        "scene.material.shininess=40", width=W, height=H)
        scene = Scene(cfg, "sphere", 7)
        vr = FastVisa(cfg, scene.lighting)
        vr.begin_frame()
        o = scene.frame(0)
        vr.render(o.packed, o.side)
        vr.end_frame()
        imgs.append(vr.image().astype(int))
    assert np.abs(imgs[0] - imgs[1]).max() > 10
