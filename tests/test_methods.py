"""The extra shading methods: fast Phong (mode 3), polar angle (mode 4),
dirty Phong (subdivision + Gouraud); their extension records, the shared
XYZ pipeline, the exactness of the forward differences, the cost table."""
from __future__ import annotations

import math

import numpy as np
import pytest

from manna.camera import look_at, perspective
from manna.channels import channels
from manna.mesh import make_builtin_fixed
from manna.pipeline import node_frame
from manna.reflectance import Lighting
from manna.scene import model_at
from manna.subdivide import subdivide_for_view, visible_screen_length
from conftest import ReadoutHLS, read12
from mannavisa.studies import accuracy as A
from mannavisa.studies import metrics as mt
from mannavisa.config import load_config
from visa import fixedpoint as fx
from manna import extend as mext
from visa import extension as vext
from visa import paramset as ps
from visa.renderer import FastVisa
from visa.shading import METHODS as SHADING
from visa.shading import MODE_FAST_PHONG

METHODS = ("reflectance-map", "gouraud", "phong", "fast-phong", "polar-angle")


def cfg_small(*sets, w=160, h=128):
    return load_config(None, [f"display.width={w}", f"display.height={h}", *sets])


def render_vr(cfg, mesh, frame=0):
    """One frame through node_frame + FastVisa; returns (renderer, out)
    before end_frame (z-memory and FCM of the frame intact)."""
    from manna.reflectance import reflectance_maps
    ch = channels(cfg)[0]
    lt = Lighting(cfg, ch.view)
    vr = FastVisa(cfg, lt)
    vr.load_rm(0, reflectance_maps(lt, int(cfg["visa"]["rm_size"])))
    vr.begin_frame()
    out = node_frame(mesh, cfg, lt, model_at(cfg, frame), ch.view, ch.proj)
    vr.render(out.packed, out.side)
    return vr, out


@pytest.fixture(scope="module")
def torus():
    return make_builtin_fixed("torus", 10)


# --------------------------------------------------------------------------
# same XYZ pipeline


@pytest.mark.parametrize("scene", ["torus", "spheres"])
def test_coverage_and_z_identical_across_methods(scene):
    cfg = cfg_small("scene.spin_deg_per_frame=17", "camera.eye=[0.5, 1.2, 2.6]")
    mesh = make_builtin_fixed(scene, 9)
    ref = None
    for m in METHODS:
        c = A.with_settings(cfg, visa__shading=m)
        vr, out = render_vr(c, mesh, frame=2)
        state = (vr.zf.zmem.copy(), (vr.zf.fcm == vr.zf.fc).copy(), vr.counters.copy())
        if ref is None:
            ref = state
            assert state[1].sum() > 1000
        else:
            assert np.array_equal(state[0], ref[0]), m
            assert np.array_equal(state[1], ref[1]), m
            # pixels, written, z comparisons, skipped, hidden, scanlines, stalls, triangles
            assert np.array_equal(state[2], ref[2]), m


def test_dirty_phong_coverage_close_to_gouraud(torus):
    cfg = cfg_small("visa.dirty_phong_pixels=3")
    a = A.render_run(A.with_settings(cfg, visa__shading="gouraud"), 1, torus).frames[0]
    b = A.render_run(A.with_settings(cfg, visa__shading="dirty-phong"), 1, torus).frames[0]
    # the surface is the same flat facets; only rounding along split edges differs
    assert (a.coverage ^ b.coverage).sum() <= 0.002 * a.coverage.sum()
    assert b.stats["subdiv_extra_parameter_sets"] > 0


def test_mode_timing_identical(torus):
    """The timing model does not depend on the shading method (same XYZ
    pipeline, same frame-buffer writes)."""
    cfg = cfg_small()
    ts = set()
    for m in METHODS:
        vr, _ = render_vr(A.with_settings(cfg, visa__shading=m), torus)
        ts.add(vr.t)
    assert len(ts) == 1


# --------------------------------------------------------------------------
# extension records


def test_extension_sizes_and_link_bytes(torus):
    cfg = cfg_small()
    assert vext.ext_size("fast-phong", 1) == 52
    assert vext.ext_size("fast-phong", 3) == 4 + 3 * 48
    assert vext.ext_size("polar-angle") == 16
    assert vext.ext_size("gouraud") == 0
    assert vext.paramset_size("default", "fast-phong", 1) == 148
    for m, extra in (("fast-phong", 52), ("polar-angle", 16)):
        _, out = render_vr(A.with_settings(cfg, visa__shading=m), torus)
        n = out.stats["parameter_sets"]
        assert out.packed.shape == (n, 96 + extra)
        assert out.stats["ext_bytes"] == n * extra
        base, ext = vext.split_records(out.packed, "default")
        f = ps.unpack(base, "default")          # the base record is a valid parameter set
        assert np.all(ps.mode_of(f["ctrl"]) == SHADING[m].mode)
        assert ext.shape == (n, extra)


@pytest.mark.parametrize("m", ["fast-phong", "polar-angle"])
def test_extension_checksum_detects_corruption(torus, m):
    cfg = cfg_small()
    _, out = render_vr(A.with_settings(cfg, visa__shading=m), torus)
    bad = out.packed.copy()
    bad[3, 96 + 6] ^= 0x10
    vr = FastVisa(A.with_settings(cfg, visa__shading=m), Lighting(cfg, np.eye(4)))
    with pytest.raises(ps.ParamsetError, match="checksum"):
        vr.render(bad)
    bad = out.packed.copy()
    bad[0, 96] = 0x99
    with pytest.raises(ps.ParamsetError, match="header"):
        vr.render(bad)


def test_mode3_without_extension_is_an_error(torus):
    """A mode-3/4 parameter set without its extension is refused, not
    rendered from zero side data (which would give garbage)."""
    cfg = cfg_small("visa.shading=fast-phong")
    _, out = render_vr(cfg, torus)
    base, _ = vext.split_records(out.packed, "default")
    vr = FastVisa(cfg, Lighting(cfg, np.eye(4)))
    with pytest.raises(ps.ParamsetError, match="without their extension"):
        vr.render(base)


def test_fields_with_ext_path(torus):
    """The unpacked-fields path (what a VISA node receives) with the
    extension under fields['ext'] renders the same image."""
    cfg = cfg_small("visa.shading=fast-phong")
    vr1, out = render_vr(cfg, torus)
    base, ext = vext.split_records(out.packed, "default")
    f = ps.unpack(base, "default")
    f["ext"] = ext
    ch = channels(cfg)[0]
    vr2 = FastVisa(cfg, Lighting(cfg, ch.view))
    vr2.begin_frame()
    vr2.render(None, None, fields=f)
    assert np.array_equal(vr1.fb.color, vr2.fb.color)


# --------------------------------------------------------------------------
# fast Phong: Taylor coefficients and exact forward differences


def _exact_terms(nrm, L, V, kd):
    u = nrm / np.linalg.norm(nrm)
    d = kd * (u @ L)
    r = 2 * (u @ L) * (u @ V) - L @ V
    return d, r


def test_taylor_matches_function_at_centroid():
    rng = np.random.default_rng(3)
    px = np.array([[10.0, 40.0, 22.0]])
    py = np.array([[5.0, 12.0, 37.0]])
    nrm = rng.normal(size=(1, 3, 3)) * 0.3 + np.array([0.2, 0.1, 1.0])
    L = np.array([[0.3, 0.5, 0.81]])
    L /= np.linalg.norm(L)
    V = np.array([[0.1, -0.2, 0.97]])
    V /= np.linalg.norm(V)
    refx, refy = np.array([10.5]), np.array([5.5])
    coef, degen, _ = mext.taylor_coefficients(px, py, nrm, L, V, refx, refy, kd=0.7)
    assert not degen.any()
    from manna.setup import screen_plane
    n0, nx, ny = screen_plane(px, py, nrm)

    def N(x, y):
        return n0[0] + nx[0] * (x - px[0, 0]) + ny[0] * (y - py[0, 0])

    def poly(c, x, y):
        X, Y = x - refx[0], y - refy[0]
        return c[0] + c[1] * X + c[2] * Y + c[3] * X * X + c[4] * X * Y + c[5] * Y * Y

    xc, yc = px.mean(), py.mean()
    h = 1e-3
    for k in range(2):
        f = lambda x, y: _exact_terms(N(x, y), L[0], V[0], 0.7)[k]   # noqa: E731
        c = coef[0, 0, k]
        assert poly(c, xc, yc) == pytest.approx(f(xc, yc), abs=1e-12)
        for dx, dy in ((1, 0), (0, 1)):
            num = (f(xc + h * dx, yc + h * dy) - f(xc - h * dx, yc - h * dy)) / (2 * h)
            ana = (poly(c, xc + h * dx, yc + h * dy) - poly(c, xc - h * dx, yc - h * dy)) / (2 * h)
            assert ana == pytest.approx(num, abs=1e-8)
        # second differences
        hh = 0.05
        for dx, dy in ((1, 0), (0, 1), (1, 1)):
            num = f(xc + hh * dx, yc + hh * dy) - 2 * f(xc, yc) + f(xc - hh * dx, yc - hh * dy)
            ana = poly(c, xc + hh * dx, yc + hh * dy) - 2 * poly(c, xc, yc) + poly(c, xc - hh * dx, yc - hh * dy)
            assert ana == pytest.approx(num, abs=1e-7)


BIG_TRIANGLE_NORMALS = np.array([[[-0.5, 0.6, 0.62], [0.1, -0.7, 0.7], [0.8, 0.2, 0.55]]])


def _readout_render(mode: str, w: int, h: int):
    """The big triangle in `mode` (viewer at infinity) on a renderer whose
    HLS table spells the 12-bit lightness: (cfg, lighting, render stats)."""
    cfg = cfg_small(f"visa.shading={mode}", "visa.local_viewer=false", w=w, h=h)
    lt = Lighting(cfg, np.eye(4))
    vr = FastVisa(cfg, lt)
    vr.hls = ReadoutHLS()
    _, st = A.render_window_triangles(cfg, big_triangle_win(w, h), BIG_TRIANGLE_NORMALS, lighting=lt,
                                      renderer=vr)
    return cfg, lt, st


def big_triangle_win(w, h):
    # sub-pixel vertices, counter-clockwise in GL = area < 0 in y-down
    xy = np.array([[[3.3, 2.7], [w * 0.35, h - 2.2], [w - 4.1, h * 0.4]]])
    win = np.zeros((1, 3, 4))
    win[:, :, :2] = np.rint(xy * 256) / 256
    win[:, :, 2] = 0.5
    win[:, :, 3] = 1.0
    return win


def test_forward_differences_are_exact():
    """Every pixel's lightness is exactly the quantised quadratic evaluated
    at its integer offsets (no accumulation error at all)."""
    w, h = 300, 120
    cfg, lt, st = _readout_render("fast-phong", w, h)
    base, ext = vext.split_records(st["packed"], "default")
    f = ps.unpack(base, "default")
    coef = vext.unpack_ext(ext, MODE_FAST_PHONG)[0, 0]
    cov = st["coverage"].reshape(-1)
    got = read12(st["image"]).reshape(-1)[cov]
    ys, xs = np.divmod(np.nonzero(cov)[0], w)
    X = xs - int(f["xref"][0])
    Y = ys - int(f["y0"][0])

    def P(c):
        return (int(c[0]) + int(c[1]) * X + int(c[2]) * Y + int(c[3]) * X * X + int(c[4]) * X * Y
                + int(c[5]) * Y * Y)
    D, R = P(coef[0]), P(coef[1])
    spec = vext.spec_table(lt.ks, lt.shininess)
    sh = fx.FP_FRAC_BITS - fx.SPEC_BITS
    idx = np.clip((R + (1 << (sh - 1))) >> sh, 0, 1 << fx.SPEC_BITS)
    lum = lt.ka + np.where(D > 0, D * 2.0 ** -fx.FP_FRAC_BITS + spec[idx], 0.0)
    want = np.where(lum <= 0, 0, np.where(lum >= 1, fx.RM_ONE, np.floor(lum * fx.RM_ONE + 0.5))).astype(np.int64)
    assert cov.sum() > 10000
    assert np.array_equal(got, want)


def test_polar_pixels_follow_the_documented_formula():
    w, h = 200, 100
    cfg, lt, st = _readout_render("polar-angle", w, h)
    win = big_triangle_win(w, h)
    nrm = BIG_TRIANGLE_NORMALS
    got = read12(st["image"]).reshape(-1)[st["coverage"].reshape(-1)]
    # float reference: angles interpolated linearly in screen space
    from manna.setup import screen_plane
    ang, _ = mext.polar_angles(nrm)
    px, py = win[:, :, 0], win[:, :, 1]
    a0, ax, ay = screen_plane(px, py, ang)
    ys, xs = np.divmod(np.nonzero(st["coverage"].reshape(-1))[0], w)
    xc, yc = xs + 0.5, ys + 0.5
    th = (a0[0, 0] + ax[0, 0] * (xc - px[0, 0]) + ay[0, 0] * (yc - py[0, 0])) * np.pi
    ph = (a0[0, 1] + ax[0, 1] * (xc - px[0, 0]) + ay[0, 1] * (yc - py[0, 0])) * np.pi
    n = np.stack([np.sin(th) * np.sin(ph), np.cos(th), np.sin(th) * np.cos(ph)], -1)
    want = lt.lightness(n, np.array([0.0, 0.0, 1.0]))[:, 0] * fx.RM_ONE
    # bound: the specular table's address rounding (half of 2^-12 in R.V)
    # and the 16-bit angle path (half an LSB = pi 2^-15 per angle, R turns
    # twice as fast), both through the slope n ks of the specular term
    slope = lt.shininess * lt.ks
    tol = fx.RM_ONE * slope * (0.5 / 4096 + 2 * math.sqrt(2) * math.pi * 2.0 ** -15) + 1
    assert np.abs(got - want).max() <= tol
    assert np.abs(got - want).mean() < 0.7


def test_polar_unwraps_phi_the_short_way():
    # normals straddling phi = +-pi (pointing away from the viewer, x ~ 0)
    nrm = np.array([[[0.05, 0.1, -1.0], [-0.05, 0.1, -1.0], [0.0, -0.1, -1.0]]])
    ang, st = mext.polar_angles(nrm)
    phi = ang[0, :, 1] * np.pi
    assert np.ptp(phi) < 0.2          # not ~2 pi
    assert st["polar_wrapped"] == 1
    # a vertex exactly at a pole takes the others' mean phi
    nrm = np.array([[[0.0, 1.0, 0.0], [0.3, 0.9, 0.3], [-0.3, 0.9, 0.3]]])
    ang, st = mext.polar_angles(nrm)
    assert st["polar_pole_fixes"] == 1
    assert ang[0, 0, 1] == pytest.approx(0.0, abs=1e-12)


# --------------------------------------------------------------------------
# subdivision


def _edges(faces):
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    return np.sort(e, axis=1)


def test_subdivision_watertight_and_under_budget():
    mesh = make_builtin_fixed("sphere", 6)
    w, h = 160, 128
    view = look_at([0, 0, 3], [0, 0, 0], [0, 1, 0])
    proj = perspective(45, w / h, 0.1, 100)
    sub, parent, st = subdivide_for_view(mesh, np.eye(4), view, proj, w, h, 5.0)
    assert st["subdiv_capped"] == 0 and st["subdiv_levels"] >= 2
    assert len(sub.faces) == len(parent) == st["subdiv_faces_out"]
    # closed mesh stays closed: every undirected edge is shared by two faces
    _, cnt = np.unique(_edges(sub.faces.astype(np.int64)), axis=0, return_counts=True)
    assert np.all(cnt == 2)
    np.testing.assert_allclose(np.linalg.norm(sub.normals, axis=1), 1.0, atol=1e-12)
    # every edge of a front face is under budget on screen
    mvp = proj @ view
    P = np.c_[sub.positions, np.ones(len(sub.positions))] @ mvp.T
    f = sub.faces.astype(np.int64)
    from manna.cull import facing_det
    front = facing_det(P[f]) > 0
    e = _edges(f[front])
    assert visible_screen_length(P[e[:, 0]], P[e[:, 1]], w, h).max() <= 5.0
    # children cover their parent: same area in model space
    def area(pos, faces):
        p = pos[faces]
        return 0.5 * np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1)
    a_child = np.bincount(parent, weights=area(sub.positions, f), minlength=mesh.n_faces)
    np.testing.assert_allclose(a_child, area(mesh.positions, mesh.faces.astype(np.int64)), rtol=1e-9)


def test_subdivision_respects_caps():
    mesh = make_builtin_fixed("sphere", 4)
    view = look_at([0, 0, 3], [0, 0, 0], [0, 1, 0])
    proj = perspective(45, 1.25, 0.1, 100)
    _, _, st = subdivide_for_view(mesh, np.eye(4), view, proj, 160, 128, 0.5, max_levels=2)
    assert st["subdiv_capped"] == 1 and st["subdiv_levels"] == 2
    sub, _, st = subdivide_for_view(mesh, np.eye(4), view, proj, 160, 128, 0.5, max_faces=500)
    assert st["subdiv_capped"] == 1 and len(sub.faces) <= 500


def test_dirty_phong_stats_in_node_frame(torus):
    cfg = cfg_small("visa.shading=dirty-phong", "visa.dirty_phong_pixels=4")
    _, out = render_vr(cfg, torus)
    st = out.stats
    assert st["subdiv_extra_polygons"] == st["subdiv_faces_out"] - st["subdiv_faces_in"] > 0
    assert st["subdiv_extra_link_bytes"] == 96 * st["subdiv_extra_parameter_sets"] > 0
    # per-face stats refer to the original mesh
    assert len(st["fate"]) == torus.n_faces
    assert st["pset_source"].max() < torus.n_faces
    assert len(st["pset_source"]) == st["parameter_sets"]


def test_dirty_phong_improves_with_budget(torus):
    cfg = cfg_small("visa.local_viewer=false")
    errs = [A.method_error(cfg, "dirty-phong", mesh=torus, visa__dirty_phong_pixels=b)["psnr"]
            for b in (12.0, 6.0, 3.0)]
    g = A.method_error(cfg, "gouraud", mesh=torus)["psnr"]
    assert g <= errs[0] + 0.5 and errs[0] < errs[1] < errs[2]


# --------------------------------------------------------------------------
# accuracy and cost


def test_methods_close_to_phong():
    """Every method against exact phong (viewer at infinity, 15-pixel
    polygons).  The correctness claims are structural: the same coverage
    as phong (dirty Phong within 0.2 %: its subdivided mesh), and the RM's
    error falls with every doubling of the map (45, 90, 180 cells: its only
    error is the cell size, docs/accuracy.md).  The dB figures are
    regression floors taken below the code's own output, not derived
    bounds."""
    cfg = cfg_small("visa.local_viewer=false", "scene.polygon_pixels=15", w=256, h=200)
    mesh = A.scene_mesh(cfg)
    want = {"reflectance-map": 40.0, "fast-phong": 50.0, "polar-angle": 50.0, "gouraud": 35.0,
            "dirty-phong": 50.0}
    for m, lo in want.items():
        r = A.method_error(cfg, m, mesh=mesh)
        assert r["psnr"] > lo, (m, r)
        assert r["coverage_diff"] <= (0.002 * r["covered"] if m == "dirty-phong" else 0)
    rm = [A.method_error(cfg, "reflectance-map", mesh=mesh, visa__rm_size=n)["psnr"] for n in (45, 90, 180)]
    assert rm[0] < rm[1] < rm[2], rm


def test_cost_table_as_the_paper_counts():
    c = {name: m.cost for name, m in SHADING.items()}
    assert c["reflectance-map"]["pixel"] == 3 + 2 + 2 + 1
    assert c["fast-phong"]["pixel_light"] == 5 + 1
    assert c["fast-phong"]["polygon_light"] == 3 * 500
    ph = c["phong"]["pixel"] + c["phong"]["pixel_light"]
    assert 8 <= ph / c["gouraud"]["pixel"] <= 12       # ~10x Gouraud
    st = {"pixels_generated": 1000, "scanlines": 50, "parameter_sets": 10, "mesh_vertices": 20}
    base = A.modeled_cost("gouraud", st, 1, False)["ops"]
    assert A.modeled_cost("gouraud", st, 1, True)["ops"] > base
    assert A.modeled_cost("fast-phong", st, 2, False)["ops"] > A.modeled_cost("fast-phong", st, 1, False)["ops"]
    assert A.modeled_cost("reflectance-map", dict(st, rm_entries_computed=32400), 1, False)["rm_ops"] == 32400 * 21
    assert "| reflectance-map |" in A.cost_table_markdown()


def test_pareto():
    keep = A.pareto([1, 2, 3, 4, 2], [5, 4, 4, 1, 6])
    assert keep.tolist() == [True, True, False, True, False]


def test_multiple_and_coloured_lights():
    cfg = load_config(None, ["display.width=128", "display.height=96", "visa.local_viewer=false"])
    cfg["scene"]["lights"] = [{"direction": [1.0, 1.0, 1.0], "color": [1.0, 0.4, 0.2]},
                              {"direction": [-1.0, 0.3, 0.8], "color": [0.2, 0.5, 1.0]}]
    mesh = A.scene_mesh(cfg)
    for m in ("fast-phong", "polar-angle"):
        r = A.method_error(cfg, m, mesh=mesh)
        assert r["psnr"] > 45, (m, r)
    _, out = render_vr(A.with_settings(cfg, visa__shading="fast-phong"), mesh)
    assert out.packed.shape[1] == 96 + 4 + 2 * 48


def test_ambient_only_scene():
    cfg = load_config(None, ["display.width=96", "display.height=80"])
    cfg["scene"]["lights"] = []
    mesh = A.scene_mesh(cfg)
    for m in ("fast-phong", "polar-angle"):
        fr = A.render_run(A.with_settings(cfg, visa__shading=m), 1, mesh).frames[0]
        lum = mt.lightness(fr.image)[fr.coverage]
        assert fr.coverage.any() and np.allclose(lum, lum[0])


def test_cli_study_accuracy(tmp_path, monkeypatch):
    import csv
    from mannavisa.cli import main
    monkeypatch.setattr(mt, "flip_available", lambda: False)   # FLIP: tests/test_metrics.py
    cfgf = tmp_path / "c.toml"
    cfgf.write_text('[display]\nwidth = 96\nheight = 80\n[scene]\npolygon_pixels = 20.0\n')
    out = tmp_path / "out"
    rc = main(["study", "accuracy", str(cfgf), "--out", str(out), "--no-envelope",
               "--figure-size", "64"])
    assert rc == 0
    rows = list(csv.DictReader((out / "results.csv").open()))
    assert {r["viewer"] for r in rows} == {"local", "infinite"}
    methods = {r["method"] for r in rows}
    assert methods == {"phong", "reflectance-map", "dirty-phong", "fast-phong", "polar-angle", "gouraud",
                       "screen-door", "texture", "bump"}
    knobs = {r["knob"] for r in rows if r["method"] == "reflectance-map"}
    assert {f"rm_size={n} atan_bits=10" for n in (45, 90, 180, 360, 720)} <= knobs
    assert {f"rm_size=180 atan_bits={b}" for b in (6, 8, 12)} <= knobs
    for r in rows:
        assert float(r["hw_ops_per_frame"]) > 0 and float(r["wall_s_per_frame"]) > 0
    # the Pareto front holds the reflectance map.  (With the local viewer in a
    # frame this small, recomputing the map every frame costs more than the
    # few pixels save, the paper's speed-up S = Np / NE being small: there
    # Gouraud can dominate it; docs/accuracy.md.)
    assert any(r["pareto_hw"] == "True" and r["method"] == "reflectance-map"
               for r in rows if r["viewer"] == "infinite")
    inf = {r["knob"]: float(r["psnr_db"]) for r in rows
           if r["viewer"] == "infinite" and r["method"] == "reflectance-map"}
    assert inf["rm_size=45 atan_bits=10"] < inf["rm_size=180 atan_bits=10"] < inf["rm_size=720 atan_bits=10"]
    for name in ("pareto.png", "figure7.png", "figure7.csv", "results-frames.csv", "config.toml"):
        assert (out / name).stat().st_size > 0
    # an existing run is not overwritten without --force
    assert main(["study", "accuracy", str(cfgf), "--out", str(out), "--no-envelope"]) == 2


@pytest.mark.parametrize("mode", ["fast-phong", "polar-angle"])
def test_extended_modes_honour_the_rgb_write_bit(mode):
    """RGB-write enable clear: z and FCM as with it set, colour untouched
    (the ctrl bits are decoded by the same visa.fast.kernel.ctrl_bits)."""
    w, h = 120, 80
    cfg, lt, st = _readout_render(mode, w, h)
    base, ext = vext.split_records(st["packed"], "default")
    f = ps.unpack(base, "default")
    f["ctrl"] &= ~ps.RGBWRITE_BIT
    masked = np.concatenate([ps.pack(f, "default"), ext], axis=1)
    out = []
    for packed in (st["packed"], masked):
        vr = FastVisa(cfg, lt)
        vr.begin_frame()
        vr.render(packed)
        out.append((vr.zf.zmem.copy(), vr.zf.fcm.copy(), vr.fb.color[vr.fb.back].copy()))
    (z0, m0, c0), (z1, m1, c1) = out
    assert np.array_equal(z0, z1) and np.array_equal(m0, m1) and (z1 < z1.max()).any()
    assert c0.any() and not c1.any()


def test_docs_cost_table_is_the_registrys():
    """docs/accuracy.md shows the cost table the registry of shading
    methods (visa.shading) gives, one row per method."""
    from pathlib import Path
    doc = (Path(__file__).resolve().parents[1] / "docs" / "accuracy.md").read_text()
    table = A.cost_table_markdown()
    assert table in doc
    assert len(table.splitlines()) == 2 + len(SHADING)
