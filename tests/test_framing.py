"""camera.fit: "auto" (the default when the config gives no camera.eye)
frames the scene's bounds along the view direction; "off" keeps the
camera as given; a frame that draws next to nothing gets one warning
saying why, and names no bottleneck."""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

import runutil as U
from manna.camera import FIT_FILL, fit_view, look_at, perspective
from manna.channels import channels
from manna.mesh.load import load_mesh
from manna.scene import framed_camera, model_at, scene_points, why_little
from mannavisa.cli import main
from meshdata import mesh_file
from mannavisa.config import load_config

SUZANNE = mesh_file("suzanne.obj")
SMALL = ["display.width=96", "display.height=80"]


def ndc(points, cfg, frame=0, channel=0):
    """Normalised device coordinates of world points under a channel's camera."""
    ch = channels(cfg)[channel]
    p = np.c_[np.asarray(points, float), np.ones(len(points))]
    c = p @ (ch.proj @ ch.view @ model_at(cfg, frame)).T
    assert (c[:, 3] > 0).all(), "a point behind the eye"
    return c[:, :3] / c[:, 3:]


# --- the arithmetic (manna.camera.fit_view) --------------------------------------

@pytest.mark.parametrize("direction,up,fov,aspect", [
    ([0, 0, -1], [0, 1, 0], 45.0, 1.25), ([1, -0.5, 0.2], [0, 0, 1], 20.0, 0.5),
    ([0, -1, 0], [1, 0, 0], 120.0, 2.0)])
def test_fit_view_puts_every_point_in_view_and_fills_it(direction, up, fov, aspect):
    pts = np.random.default_rng(3).normal(size=(400, 3)) * [5.0, 0.2, 1.0] + [100.0, -3.0, 7.0]
    eye, target, nearest, farthest = fit_view(pts, direction, up, fov, aspect)
    view, proj = look_at(eye, target, up), perspective(fov, aspect, nearest / 2, farthest * 2)
    c = np.c_[pts, np.ones(len(pts))] @ (proj @ view).T
    x, y = c[:, 0] / c[:, 3], c[:, 1] / c[:, 3]
    big = max(np.abs(x).max(), np.abs(y).max())
    # inside the fill margin on both axes, and touching it on one
    assert big == pytest.approx(FIT_FILL, rel=1e-9)
    d = np.asarray(target) - np.asarray(eye)
    assert np.allclose(d / np.linalg.norm(d), np.asarray(direction) / np.linalg.norm(direction))
    depth = (pts - eye) @ (d / np.linalg.norm(d))
    assert depth.min() == pytest.approx(nearest) and depth.max() == pytest.approx(farthest)
    assert nearest > 0


def test_fit_view_has_nothing_to_frame():
    assert fit_view(np.zeros((0, 3)), [0, 0, -1], [0, 1, 0], 45, 1.0) is None
    assert fit_view(np.ones((5, 3)), [0, 0, -1], [0, 1, 0], 45, 1.0) is None      # one spot
    assert fit_view(np.full((2, 3), np.nan), [0, 0, -1], [0, 1, 0], 45, 1.0) is None


# --- the config: when the camera is framed, and what it keeps --------------------

@pytest.mark.parametrize("name", ["mono", "stereo", "look-around", "manna-paper-160"])
def test_configs_that_give_an_eye_keep_their_camera(name):
    import tomllib
    given = tomllib.loads(Path(U.config(name)).read_text())["camera"]
    cam = load_config(U.config(name))["camera"]
    assert cam["fit"] == "off"
    assert {k: cam[k] for k in given} == {k: (list(map(float, v)) if isinstance(v, list) else v)
                                          for k, v in given.items()}


def test_auto_frames_a_mesh_that_the_default_camera_misses():
    """suzanne.obj lies at z = 3.3..5.0, behind the default eye at z = 3."""
    off = load_config(None, [f"scene.mesh={SUZANNE}", "camera.fit=off", *SMALL])
    notes = []
    cfg = load_config(None, [f"scene.mesh={SUZANNE}", *SMALL], notes)
    cam = cfg["camera"]
    assert cam["fit"] == "off" and cam["eye"] != off["camera"]["eye"]
    assert any(n.startswith("camera framed (camera.fit = auto): eye [") for n in notes)
    # the default view direction, -z
    d = np.subtract(cam["target"], cam["eye"])
    assert np.allclose(d / np.linalg.norm(d), [0, 0, -1])
    p = ndc(load_mesh(SUZANNE).positions, cfg)
    assert np.abs(p[:, :2]).max() == pytest.approx(FIT_FILL, rel=1e-6)
    assert (np.abs(p[:, 2]) < 1).all()           # between the near and far planes


def test_auto_keeps_a_given_direction_near_and_far():
    cfg = load_config(None, ["camera.fit=auto", "camera.eye=[4, 4, 4]", "camera.near=0.05", *SMALL])
    cam = cfg["camera"]
    d = np.subtract(cam["target"], cam["eye"])
    assert np.allclose(d / np.linalg.norm(d), -np.ones(3) / math.sqrt(3))
    assert cam["near"] == 0.05 and cam["far"] != 100.0       # near given, far framed
    assert cam["target"] == pytest.approx([0, 0, 0], abs=1e-12)


def test_auto_stereo_converges_on_the_target_unless_given():
    cfg = load_config(None, ["system.output=stereo", "scene.transform=[[10,0,0,0],[0,10,0,0],[0,0,10,0],"
                                                     "[0,0,0,1]]", *SMALL])
    dist = float(np.linalg.norm(np.subtract(cfg["camera"]["target"], cfg["camera"]["eye"])))
    assert dist > 20 and cfg["stereo"]["convergence"] == pytest.approx(dist)
    assert cfg["stereo"]["eye_separation"] == pytest.approx(dist / 30)
    given = load_config(None, ["system.output=stereo", "stereo.convergence=5", *SMALL])
    assert given["stereo"]["convergence"] == 5.0


def test_a_spinning_scene_stays_in_view_in_every_frame(tmp_path):
    mesh = U.grid_obj(tmp_path / "g.obj", 3, half=0.5)
    cfg = load_config(None, [f"scene.mesh={mesh}", "scene.transform=[[1,0,0,3],[0,1,0,1],[0,0,1,0],[0,0,0,1]]",
                             "scene.spin_deg_per_frame=37", *SMALL])
    pos = load_mesh(mesh).positions
    for f in range(12):
        p = ndc(pos, cfg, f)
        assert np.abs(p).max() < 1.0, f


def test_the_resolved_config_reproduces_the_framed_camera(tmp_path):
    from mannavisa.config import dump_config
    cfg = load_config(None, ["scene.mesh=torus", *SMALL])
    p = tmp_path / "c.toml"
    p.write_text(dump_config(cfg))
    assert load_config(p) == cfg


# --- a frame that draws next to nothing --------------------------------------------

def test_why_little_names_the_cause():
    cfg = load_config(None, ["camera.fit=off", *SMALL])
    view, proj = channels(cfg)[0].view, channels(cfg)[0].proj
    from manna.mesh.mesh import Mesh
    tri = np.array([[-1, -1, 0], [1, -1, 0], [0, 1, 0]], float)
    f = np.array([[0, 1, 2]])

    def why(pos, faces=f):
        return why_little(Mesh(pos, np.tile([0, 0, 1.0], (len(pos), 1)), faces, "t"), np.eye(4), view, proj, 96, 80)
    assert why(tri + [0, 0, 10])[0] == "behind"
    assert why(tri + [0, 0, -500])[0] == "beyond"
    assert why(tri + [100, 0, 0])[0] == "outside"
    assert why(tri[::-1].copy())[0] == "culled"
    assert why(tri * 1e-4)[0] == "small"
    assert why(tri, np.zeros((0, 3), int)) == ("empty", "the mesh has no triangles")


def test_render_with_the_demo_camera_warns_and_names_no_bottleneck(tmp_path, capsys):
    out = tmp_path / "o"
    rc = main(["render", U.config("mono"), "--out", str(out), "--set", f"scene.mesh={SUZANNE}",
               *[a for s in SMALL for a in ("--set", s)]])
    assert rc == 0
    err = capsys.readouterr().err
    stats = json.loads((out / "stats.json").read_text())
    assert stats["bottleneck"] == "none" and stats["pixels_written"] == 0
    warn = [ln for ln in err.splitlines() if ln.startswith("mannavisa: warning: ")]
    assert warn == [f"mannavisa: warning: {stats['warnings'][0]}"]
    assert "968 triangles are behind the near plane" in warn[0] and "camera.fit=auto" in warn[0]


def test_render_with_no_camera_keys_draws_the_mesh(tmp_path, capsys):
    out = tmp_path / "o"
    rc = main(["render", "--out", str(out), "--set", f"scene.mesh={SUZANNE}",
               *[a for s in SMALL for a in ("--set", s)]])
    assert rc == 0
    cap = capsys.readouterr()
    stats = json.loads((out / "stats.json").read_text())
    assert stats["warnings"] == [] and "warning" not in cap.err
    assert stats["bottleneck"] == "visa"
    # the face fills a good part of the frame
    assert stats["pixels_written"] > 0.25 * 96 * 80
    assert f"-> {out}/" in cap.out


def test_framing_the_spun_points_covers_the_swept_volume():
    cfg = load_config(None, ["scene.mesh=spheres", "scene.spin_deg_per_frame=10", "camera.fit=off"])
    pts = scene_points(cfg)
    r = np.hypot(pts[:, 0], pts[:, 2])
    # nine spheres of radius 0.3 on a 0.8 grid: the farthest point from the
    # y axis is 0.8 + 0.3 (the built-in's vertices lie on the spheres)
    assert r.min() >= 1.1 * 0.999 and pts[:, 1].max() == pytest.approx(1.1, rel=1e-3)
    assert framed_camera(cfg) is not None
