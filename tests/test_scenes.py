"""Scenes of several objects (manna.objects), camera paths
(manna.camerapath), reflectance maps per material and their RM slot plan
(manna.rmplan) in the single-process driver and the distributed run,
--animate, and the one-line errors of bad object / key input."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest
from PIL import Image, ImageSequence

import runutil as U
from manna.camera import look_at
from manna.camerapath import camera_at, interpolate, key_arrays
from manna.channels import channels
from manna.objects import keyed_transform, polar
from manna.rmplan import RMPlanner
from mannavisa.cli import main
from mannavisa.config import config_from_text, load_config
from mannavisa.system import protocol as proto
from mannavisa.system.driver import FrameDriver
from mannavisa.stats import RUN, complete
from mannavisa.system.frames import RunScene, frame_warnings
from mannavisa.system.run import run
from network.host.transport import InprocTransport
from network.host.wire import decode_envelope

LIGHT = "[[scene.lights]]\ndirection = [1.0, 1.0, 1.0]\n"
SMALL = "[display]\nwidth = 160\nheight = 128\n"


def obj(mesh="sphere", x=0.0, s=0.45, **kw) -> str:
    lines = ["[[scene.objects]]", f'mesh = "{mesh}"',
             f"transform = [[{s}, 0, 0, {x}], [0, {s}, 0, 0], [0, 0, {s}, 0], [0, 0, 0, 1]]"]
    for k, v in kw.items():
        lines.append(f"{k} = {v}")
    return "\n".join(lines) + "\n"


A = obj("sphere", -1.0, hue=30.0, material="{ka = 0.1, kd = 0.7, ks = 0.5, shininess = 32.0}")
B = obj("torus", 1.0, hue=200.0, material="{ka = 0.2, kd = 0.5, ks = 0.9, shininess = 90.0}",
        spin_deg_per_frame=9.0, spin_axis="[1.0, 0.0, 0.0]")


def cfg_of(*objs: str, extra: str = "", sets=()) -> dict:
    """The objects seen by the schema's camera as given (camera.fit = off:
    a scene and its parts under one camera)."""
    return config_from_text(SMALL + LIGHT + "".join(objs) + extra, "t.toml", ["camera.fit=off", *sets])


def render(cfg, frames=1):
    drv = FrameDriver(cfg, coverage=True)
    return [drv.frame(f)[0] for f in range(frames)]


# --------------------------------------------------------------------------
# objects

@pytest.mark.parametrize("shading", ["reflectance-map", "phong", "fast-phong"])
def test_object_alone_and_in_a_scene_give_the_same_pixels(shading):
    """Two objects apart on screen, each with its own material: each one's
    pixels in the scene are the pixels it has alone (its own map, its own
    lighting registers)."""
    sets = [f"visa.shading={shading}"]
    both = render(cfg_of(A, B, sets=sets), 2)
    for alone_cfg in (cfg_of(A, sets=sets), cfg_of(B, sets=sets)):
        alone = render(alone_cfg, 2)
        for fa, fb in zip(alone, both):
            cov = fa.coverage
            assert cov.sum() > 200
            assert np.array_equal(fa.image[cov], fb.image[cov])
            assert np.array_equal(fa.depth[cov], fb.depth[cov])
    # the second object is there: the scene's pixels are the union
    cov_a, cov_b = render(cfg_of(A, sets=sets))[0].coverage, render(cfg_of(B, sets=sets))[0].coverage
    assert not (cov_a & cov_b).any()
    assert np.array_equal(both[0].coverage, cov_a | cov_b)


def run_inproc(cfg, out, frames=2):
    """`mannavisa run --embedded` in this process: (stats, PNGs)."""
    out.mkdir()
    stats, _ = run(cfg, InprocTransport(), frames=frames, out_dir=out)
    return U.comparable(json.loads(json.dumps(stats))), U.read_pngs(out)


def emb_run(cfgp, out, *sets, frames=2):
    """run_inproc of a config file, its stats completed as the CLI's
    (mannavisa.stats.complete): comparable with a `mannavisa run`."""
    notes: list = []
    cfg = load_config(cfgp, list(sets), notes)
    out.mkdir()
    stats, r = run(cfg, InprocTransport(), frames=frames, out_dir=out)
    full = complete(stats, RUN, cfg, r.mesh, r.names, str(cfgp), list(sets), notes,
                    frame_warnings(r.scene, stats["per_frame"]))
    return U.comparable(json.loads(json.dumps(full))), U.read_pngs(out)


def test_object_alone_and_in_a_scene_in_the_distributed_run(tmp_path):
    """The same through the distributed run (the objects' faces dealt to
    the MANNA nodes together): object A's pixels are those it has alone."""
    _, alone = run_inproc(cfg_of(A), tmp_path / "alone")
    _, both = run_inproc(cfg_of(A, B), tmp_path / "both")
    bg = alone["frame0000-mono.png"][0, 0]
    for f in ("frame0000-mono.png", "frame0001-mono.png"):
        a, b = alone[f], both[f]
        mine = (a != bg).any(axis=-1)
        assert mine.sum() > 200 and np.array_equal(a[mine], b[mine])
        assert (b[~mine] != bg).any(axis=-1).sum() > 200          # B is drawn


def test_one_object_equals_the_single_mesh_form():
    """[[scene.objects]] with one object at the origin spinning about y is
    the [scene] form with scene.spin_deg_per_frame, pixel for pixel."""
    one = config_from_text(SMALL + LIGHT + '[[scene.objects]]\nmesh = "torus"\nspin_deg_per_frame = 7.0\n'
                           "material = {ka = 0.1, kd = 0.7, ks = 0.5, shininess = 32.0}\n", "t.toml",
                           ["camera.fit=off"])
    single = config_from_text(SMALL + LIGHT + '[scene]\nmesh = "torus"\nspin_deg_per_frame = 7.0\n', "t.toml",
                              ["camera.fit=off"])
    for a, b in zip(render(one, 2), render(single, 2)):
        assert np.array_equal(a.image, b.image)


def test_only_the_materials_a_frame_draws_get_maps():
    """An object outside the frustum is culled whole (no geometry, no map)."""
    far = obj("sphere", 40.0, material="{ka = 0.3, kd = 0.3, ks = 0.3, shininess = 3.0}")
    cf, = render(cfg_of(A, B, far))
    assert cf.stats["rm_loads"] == 2 and cf.stats["rm_entries_computed"] == 2 * 180 * 180
    assert cf.stats["object_culled"] > 0
    cf3, = render(cfg_of(A, B, obj("sphere", 0.0, s=0.2,
                                   material="{ka = 0.3, kd = 0.3, ks = 0.3, shininess = 3.0}")))
    assert cf3.stats["rm_loads"] == 3 and cf3.stats["object_culled"] == 0


def test_objects_sharing_a_material_share_a_map():
    cf, = render(cfg_of(A, obj("sphere", 1.0, hue=100.0,
                                material="{ka = 0.1, kd = 0.7, ks = 0.5, shininess = 32.0}")))
    assert cf.stats["rm_loads"] == 1


def test_an_objects_own_coloured_light_takes_three_maps():
    red = A + "[[scene.objects.lights]]\ndirection = [1.0, 0.0, 1.0]\ncolor = [1.0, 0.2, 0.1]\n"
    cf, = render(cfg_of(red, B))
    assert cf.stats["rm_loads"] == 4            # R, G, B of the sphere + the torus'
    assert cf.stats["rm_phases"] == 1


def test_keyframed_transform():
    r90 = np.array([[0, -1, 0, 2.0], [1, 0, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]], float)
    frames, mats = np.array([10.0, 20.0]), np.stack([np.eye(4), r90])
    assert np.array_equal(keyed_transform(frames, mats, 0), np.eye(4))       # holds before
    assert np.array_equal(keyed_transform(frames, mats, 30), r90)            # and after
    mid = keyed_transform(frames, mats, 15)
    c = math.cos(math.pi / 4)
    assert np.allclose(mid[:3, :3], [[c, -c, 0], [c, c, 0], [0, 0, 1]])      # half the rotation
    assert np.allclose(mid[:3, 3], [1.0, 0, 0])                              # half the way
    # a stretch interpolates linearly, rotation and stretch apart
    s = np.diag([1.0, 3.0, 1.0, 1.0])
    q = keyed_transform(np.array([0.0, 4.0]), np.stack([np.eye(4), r90 @ s]), 2)
    rot, stretch = polar(q[:3, :3])
    assert np.allclose(np.linalg.eigvalsh(stretch), [1.0, 1.0, 2.0])
    assert np.allclose(rot, [[c, -c, 0], [c, c, 0], [0, 0, 1]])


def test_keyframes_move_an_object():
    k = ("[[scene.objects.keys]]\nframe = 0\ntransform = [[0.3, 0, 0, -1], [0, 0.3, 0, 0], [0, 0, 0.3, 0], [0, 0, 0, 1]]\n"
         "[[scene.objects.keys]]\nframe = 2\ntransform = [[0.3, 0, 0, 1], [0, 0.3, 0, 0], [0, 0, 0.3, 0], [0, 0, 0, 1]]\n")
    fr = render(cfg_of('[[scene.objects]]\nmesh = "sphere"\n' + k), 3)
    xs = [np.nonzero(f.coverage.any(axis=0))[0].mean() for f in fr]
    assert xs[0] < 60 < 100 < xs[2] and abs(xs[1] - 80) < 2


# --------------------------------------------------------------------------
# camera paths

KEYS = "".join(f"[[camera.keys]]\nframe = {f}\neye = {e}\ntarget = [0.0, 0.0, 0.0]\n"
               for f, e in ((0, "[0.0, 0.0, 3.0]"), (10, "[3.0, 0.0, 0.0]"), (30, "[0.0, 1.0, -3.0]")))


def test_camera_path_through_the_keys_smooth_and_held():
    cfg = cfg_of(A, extra=KEYS)
    frames, vals = key_arrays(cfg["camera"]["keys"])
    for f, v in zip(frames, vals):
        e, t, u = camera_at(cfg, int(f))
        assert np.allclose(e, v[0]) and np.allclose(t, v[1]) and np.allclose(u, [0, 1, 0])
    assert camera_at(cfg, 50) == camera_at(cfg, 30) and camera_at(cfg, 0) == camera_at(cfg, 0)
    # C1: the velocity at the inner key is the same from both sides, and is the chord
    h = 1e-4
    left = (interpolate(frames, vals, 10.0) - interpolate(frames, vals, 10.0 - h)) / h
    right = (interpolate(frames, vals, 10.0 + h) - interpolate(frames, vals, 10.0)) / h
    assert np.allclose(left[0], right[0], atol=1e-3)
    assert np.allclose(right[0], (vals[2, 0] - vals[0, 0]) / 30.0, atol=1e-3)
    # the ends start and stop: zero velocity
    v0 = (interpolate(frames, vals, h) - interpolate(frames, vals, 0.0)) / h
    assert np.allclose(v0[0], 0.0, atol=1e-3)


def test_stereo_follows_the_camera_path():
    cfg = cfg_of(A, extra=KEYS, sets=["system.output=stereo"])
    for f in (0, 4, 17):
        view = look_at(*camera_at(cfg, f))
        left, right = channels(cfg, f)
        for ch, sgn in ((left, -1.0), (right, 1.0)):
            t = np.eye(4)
            t[0, 3] = -sgn * cfg["stereo"]["eye_separation"] / 2
            assert np.array_equal(ch.view, t @ view)


def test_a_camera_path_renders_new_maps_every_frame():
    fr = render(cfg_of(A, B, extra=KEYS), 3)
    assert [f.stats["rm_loads"] for f in fr] == [2, 2, 2]          # the view rotates every frame
    assert not np.array_equal(fr[0].image, fr[2].image)
    still = render(cfg_of(A, B), 3)
    assert [f.stats["rm_loads"] for f in still] == [2, 0, 0]


# --------------------------------------------------------------------------
# the RM slot plan

def sets_of(n, k=1, tag=0):
    return [(i, ("m", i, tag), k) for i in range(n)]


def test_plan_double_buffered_single_set():
    p = RMPlanner()
    f0 = p.plan(0, sets_of(1))
    assert [(l.slot, l.k) for l in f0.early] == [(0, 1)] and not f0.inframe and f0.slot == {0: 0}
    f1 = p.plan(1, sets_of(1))                        # unchanged: nothing to load
    assert not f1.early and not f1.inframe and f1.slot == {0: 0}
    f2 = p.plan(2, sets_of(1, tag=2))                 # new maps: the other bank, loaded during frame 1
    assert [l.slot for l in f2.early] == [4] and f2.slot == {0: 4} and f2.double
    f3 = p.plan(3, sets_of(1, tag=3))
    assert [l.slot for l in f3.early] == [0] and f3.slot == {0: 0}
    every = RMPlanner(every_frame=True)
    assert [every.plan(g, sets_of(1)).slot[0] for g in range(4)] == [0, 4, 0, 4]


def test_plan_nine_materials_reload_between_phases():
    p = RMPlanner()
    f0 = p.plan(0, sets_of(9))
    assert f0.n_phases == 2 and not f0.double
    assert len(f0.early) == 8 and [(l.set_id, l.slot, l.phase) for l in f0.inframe] == [(8, 0, 1)]
    assert f0.slot == {**{i: i for i in range(8)}, 8: 0} and f0.phase[8] == 1 and f0.phase[7] == 0
    f1 = p.plan(1, sets_of(9))                        # slot 0 holds set 8: set 0 again, then 8
    assert not f1.early and [(l.set_id, l.slot, l.phase) for l in f1.inframe] == [(0, 0, 0), (8, 0, 1)]
    assert f1.maps == 2


def test_plan_coloured_sets_take_three_slots():
    p = RMPlanner()
    f = p.plan(0, [(0, "a", 3), (1, "b", 1), (2, "c", 3), (3, "d", 1)])
    assert f.slot == {0: 0, 1: 3, 2: 4, 3: 7} and f.n_phases == 1
    f = RMPlanner().plan(0, [(0, "a", 3), (1, "b", 3), (2, "c", 3)])
    assert f.n_phases == 2 and f.slot == {0: 0, 1: 3, 2: 0}
    assert all(s + 3 <= 8 and s <= 5 for s in f.slot.values())
    f = RMPlanner().plan(0, [(0, "a", 3)])
    assert f.double and f.slot == {0: 0}


def test_plan_from_phased_back_to_double_buffered():
    p = RMPlanner()
    p.plan(0, sets_of(6))                               # 6 maps: phased, slots 0-5
    f1 = p.plan(1, sets_of(2))                          # fits a bank, but frame 0 used both
    assert not f1.double and not f1.early and f1.slot == {0: 0, 1: 1}
    f2 = p.plan(2, sets_of(2, tag=1))                   # now the other bank, during frame 1
    assert f2.double and [l.slot for l in f2.early] == [4, 5]


# --------------------------------------------------------------------------
# nine materials: the driver and the distributed run

def nine_cfg(tmp_path):
    p = tmp_path / "nine.toml"
    p.write_text(U.CONFIGS.joinpath("nine-materials.toml").read_text())
    return p


def test_nine_materials_in_the_driver(tmp_path):
    cfg = load_config(nine_cfg(tmp_path), list(U.SMALL))
    fr = render(cfg, 3)
    assert [(f.stats["rm_loads"], f.stats["rm_reloads"], f.stats["rm_phases"]) for f in fr] == \
        [(9, 1, 2), (2, 1, 2), (2, 1, 2)]
    # frame 0's first eight loads are free (start of the frame); the reloads cost VISA time
    assert fr[0].stats["rm_entries_loaded"] == 9 * 180 * 180


def same_runs(a, b):
    (sa, ia), (sb, ib) = a, b
    assert not U.diff_stats(sa, sb)
    assert sorted(ia) == sorted(ib)
    for k, v in ia.items():
        assert np.array_equal(v, ib[k]), k


def mpi_run(cfgp, out, *sets, np_=3, frames=2, extra=()):
    res = U.run_job(str(cfgp), out, *sets, np_=np_, frames=frames, timeout=300, extra=extra)
    assert res.returncode == 0, res
    return U.comparable(U.load_stats(out)), U.read_pngs(out)


@pytest.mark.slow      # the default run: the showroom's objects on several processes, below
def test_nine_materials_run_is_deterministic_at_any_process_count(tmp_path):
    cfgp = nine_cfg(tmp_path)
    cfg = load_config(cfgp, list(U.SMALL))
    emb = emb_run(cfgp, tmp_path / "emb", *U.SMALL)
    same_runs(emb, mpi_run(cfgp, tmp_path / "np2", *U.SMALL, np_=2))
    fr = emb[0]["per_frame"]
    assert [f["rm_loads"] for f in fr] == [9, 2]
    assert [f["channels"]["mono"]["rm_reloads"] for f in fr] == [1, 1]
    for f in fr:
        assert f["link_bytes"] >= f["parameter_sets"] * 96
        assert f["bottleneck"] in ("link", "visa", "manna", "frame-buffer")
    # the run's images are the driver's
    drv = render(cfg, 2)
    for f in range(2):
        assert np.array_equal(emb[1][f"frame{f:04d}-mono.png"], drv[f].image)


@pytest.mark.slow
def test_nine_materials_run_on_three_processes(tmp_path):
    cfgp = nine_cfg(tmp_path)
    same_runs(emb_run(cfgp, tmp_path / "emb", *U.SMALL), mpi_run(cfgp, tmp_path / "np3", *U.SMALL, np_=3))


def test_showroom_stereo_run_deterministic_and_animated(tmp_path):
    """The demo scene (objects, a transparent one, a coloured light, a camera
    path, stereo) in one process and on 3 MPI processes, two frames, with
    --animate."""
    cfgp = U.config("showroom")
    emb = emb_run(cfgp, tmp_path / "emb", *U.SMALL)
    out = tmp_path / "np3"
    mpi = mpi_run(cfgp, out, *U.SMALL, extra=["--animate"])
    anim = {k: v for k, v in mpi[1].items() if k.startswith("animation-")}
    same_runs(emb, (mpi[0], {k: v for k, v in mpi[1].items() if k not in anim}))
    fr = emb[0]["per_frame"]
    # seven maps (4 white sets + R, G, B of the coloured one) per eye, every
    # frame anew (the camera moves): frame 0's at start-up, frame 1's in it
    assert [f["rm_loads"] for f in fr] == [14, 14]
    assert fr[0]["rm_entries"] == 0 and fr[1]["rm_entries"] == 14 * 180 * 180
    assert fr[1]["channels"]["left"]["pixels_screened"] > 0
    assert sorted(anim) == ["animation-anaglyph.png", "animation-left.png", "animation-right.png"]
    for ch in ("left", "right", "anaglyph"):
        frames = frames_of(out / f"animation-{ch}.png")
        assert len(frames) == 2
        for f in range(2):
            assert np.array_equal(frames[f], emb[1][f"frame{f:04d}-{ch}.png"])


# --------------------------------------------------------------------------
# --animate

def frames_of(path):
    with Image.open(path) as im:
        assert im.format == "PNG" and getattr(im, "is_animated", False)
        return [np.asarray(f.convert("RGB")).copy() for f in ImageSequence.Iterator(im)]


def test_render_animate_writes_one_animated_png_per_channel(tmp_path):
    cfgp = tmp_path / "c.toml"
    cfgp.write_text(SMALL + LIGHT + A + B)
    out = tmp_path / "o"
    assert main(["render", str(cfgp), "--out", str(out), "--frames", "3", "--animate",
                 "--set", "system.output=stereo"]) == 0
    pngs = U.read_pngs(out)
    for ch in ("left", "right", "anaglyph"):
        anim = frames_of(out / f"animation-{ch}.png")
        assert len(anim) == 3
        for f in range(3):
            if ch != "anaglyph":
                assert np.array_equal(anim[f], pngs[f"frame{f:04d}-{ch}.png"])
    ana = frames_of(out / "animation-anaglyph.png")
    assert np.array_equal(ana[1][..., 0], pngs["frame0001-left.png"][..., 0])
    assert np.array_equal(ana[1][..., 1:], pngs["frame0001-right.png"][..., 1:])
    # without --animate: frames only
    out2 = tmp_path / "o2"
    assert main(["render", str(cfgp), "--out", str(out2), "--frames", "2"]) == 0
    assert not list(out2.glob("animation-*"))


# --------------------------------------------------------------------------
# bad input: one line naming the object's index and the key, exit status 2

@pytest.mark.parametrize("text, want", [
    (A + obj("torus", material="{ka = 0.1, kd = 1.5, ks = 0.5, shininess = 32.0}"),
     "scene.objects[1].material.kd: must be between 0 and 1, got 1.5"),
    (A + obj("torus", material="{ka = 0.1, kd = 0.5, ks = 0.5, shininess = -1.0}"),
     "scene.objects[1].material.shininess: must be >= 0, got -1.0"),
    (A + obj("torus", colour="[1, 0, 0]"), "unknown key 'scene.objects[1].colour'"),
    (A + obj("torus", material="{ka = 0.1, kdd = 0.5}"), "unknown key 'scene.objects[1].material.kdd'"),
    (A + obj("torus", transparency="1.5"), "scene.objects[1].transparency: must be between 0 and 1, got 1.5"),
    (obj("torus", transparency="-0.1"), "scene.objects[0].transparency: must be between 0 and 1, got -0.1"),
    (A + "[[scene.objects.keys]]\nframe = 5\ntransform = [1,0,0,0, 0,1,0,0, 0,0,1,0, 0,0,0,1]\n"
         "[[scene.objects.keys]]\nframe = 3\ntransform = [1,0,0,0, 0,1,0,0, 0,0,1,0, 0,0,0,1]\n",
     "scene.objects[0].keys[1].frame: comes before scene.objects[0].keys[0].frame (5)"),
    (A + B + "[[scene.objects.keys]]\nframe = 4\ntransform = [1,0,0,0, 0,1,0,0, 0,0,1,0, 0,0,0,1]\n"
             "[[scene.objects.keys]]\nframe = 4\ntransform = [1,0,0,0, 0,1,0,0, 0,0,1,0, 0,0,0,1]\n",
     "scene.objects[1].keys[1].frame: repeats scene.objects[1].keys[0].frame (4)"),
    (A + "[[scene.objects.keys]]\nframe = 4\ntransform = [1,0,0,0, 0,1,0,0, 0,0,1,0, 0,0,1,1]\n",
     "scene.objects[0].keys[0].transform: must be affine (last row [0, 0, 0, 1])"),
    (A + KEYS.replace("frame = 10", "frame = 0"), "camera.keys[1].frame: repeats camera.keys[0].frame (0)"),
    (A + KEYS + "[camera]\neye = [0.0, 0.0, 5.0]\n", "camera.eye: not used with [[camera.keys]]"),
    ('[scene]\nmesh = "torus"\n' + A, "scene.mesh: not used with [[scene.objects]]"),
])
def test_bad_object_input_is_one_line_exit_2(tmp_path, capsys, text, want):
    p = tmp_path / "bad.toml"
    p.write_text(SMALL + LIGHT + text)
    assert main(["render", str(p), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith(f"mannavisa: error: {p}: ")
    assert want in err, err


# --------------------------------------------------------------------------
# the RM phase of each batch on the wire

def test_batch_phases_travel_and_are_checked():
    data = np.zeros((5, 96), np.uint8)
    data[:, 0], data[:, 1] = 1, 24                     # record headers; checksum of zeros is 0
    bt = [[7, 0, 2], [8, 2, 3]]
    env = decode_envelope(proto.encode_psets(0, 0, 1, 7, data, "default", None, bt, [0, 1]))
    _, body = proto.payload_of(env, "t", 180, "default")
    assert body.phases.tolist() == [0, 1]
    plain = decode_envelope(proto.encode_psets(0, 0, 1, 7, data, "default", None, bt))
    assert "phases" not in plain.body and proto.payload_of(plain, "t", 180, "default")[1].phases is None
    # the check a receiver makes (the sender runs the same one before sending)
    for bad in ([0], [1, 0], [0, 99]):
        with pytest.raises(ValueError, match="phases"):
            proto.encode_psets(0, 0, 1, 7, data, "default", None, bt, bad)


# --------------------------------------------------------------------------
# camera.fit with objects and camera paths

def test_fit_auto_frames_every_object_in_every_frame():
    """No camera.eye: camera.fit = auto frames all objects, the keyed and
    the spinning ones over their whole motion (manna.objects.object_points)."""
    keyed = obj("torus", 0.0, s=0.3, material="{ka = 0.2, kd = 0.5, ks = 0.1, shininess = 2.0}") + (
        "[[scene.objects.keys]]\nframe = 0\ntransform = [[1, 0, 0, 3], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]\n"
        "[[scene.objects.keys]]\nframe = 20\n"
        "transform = [[0, -1, 0, -2], [1, 0, 0, 2], [0, 0, 1, -1], [0, 0, 0, 1]]\n")
    spin = obj("sphere", 1.5, s=0.5, spin_deg_per_frame=11.0, spin_axis="[0.0, 0.0, 1.0]")
    slide = obj("torus", 0.0, s=0.4, spin_deg_per_frame=5.0) + (       # keys that only translate
        "[[scene.objects.keys]]\nframe = 3\ntransform = [[1, 0, 0, 0], [0, 1, 0, -2], [0, 0, 1, 0], [0, 0, 0, 1]]\n"
        "[[scene.objects.keys]]\nframe = 15\ntransform = [[1, 0, 0, -3], [0, 1, 0, 1], [0, 0, 1, 0], [0, 0, 0, 1]]\n")
    spin += slide
    notes: list = []
    cfg = config_from_text(SMALL + LIGHT + A + B + keyed + spin, "t.toml", (), notes=notes)
    assert cfg["camera"]["fit"] == "off" and any("camera framed" in n for n in notes)
    assert cfg["camera"]["eye"] != [0.0, 0.0, 3.0]
    sc = RunScene(cfg)
    ch = sc.chans[0]
    for f in range(0, 26, 5):
        mesh, model = sc.objects.posed(cfg, f)
        p = np.c_[mesh.positions, np.ones(len(mesh.positions))] @ (ch.proj @ ch.view @ model).T
        assert (p[:, 3] > 0).all()
        assert (np.abs(p[:, :3]) <= p[:, 3:]).all(), f"frame {f}: a vertex outside the view"
    # the same scene with the camera as given sees less of it
    off = config_from_text(SMALL + LIGHT + A + B + keyed + spin, "t.toml", ["camera.fit=off"])
    assert off["camera"]["eye"] == [0.0, 0.0, 3.0]


def test_camera_keys_keep_the_path_as_given():
    path = ("[[camera.keys]]\nframe = 0\neye = [0.0, 0.0, 4.0]\ntarget = [0.0, 0.0, 0.0]\n"
            "[[camera.keys]]\nframe = 10\neye = [4.0, 0.0, 0.0]\ntarget = [0.0, 0.0, 0.0]\n")
    notes: list = []
    cfg = config_from_text(SMALL + LIGHT + A + path, "t.toml", (), notes=notes)
    assert cfg["camera"]["fit"] == "off" and not notes
    assert camera_at(cfg, 10)[0] == [4.0, 0.0, 0.0]
    cfg = config_from_text(SMALL + LIGHT + A + path, "t.toml", ["camera.fit=auto"], notes=notes)
    assert camera_at(cfg, 0)[0] == [0.0, 0.0, 4.0]
    assert notes == ["camera.fit = auto is ignored: camera.keys gives the camera of every frame"]
