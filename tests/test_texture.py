"""The texture unit (visa.texture, visa/fast/texture.py, manna.texsetup):
the fast path held to the scalar references bit for bit (hypothesis), the
whole textured VISA against visa.reference.ReferenceVisa, texture
coordinates from OBJ and PLY, the bad inputs, a flat height map's image
equal to the unbumped one, the texture memory as the limiting stage, and
the link cost of the texture record.

Every mesh and texture is generated here (tests stand alone)."""
from __future__ import annotations

import contextlib
import io
import json
import os
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from PIL import Image

from conftest import small_cfg
from manna.mesh import load_mesh
from manna.errors import MeshError
from manna.setup import phong_side_data, setup
from manna.texsetup import texture_record_scalar, texture_records
from mannavisa.cli import main as cli_main
from mannavisa.config import config_from_text
from mannavisa.errors import ConfigError
from visa import fixedpoint as fx
from visa import paramset, texture
from visa.fast.texture import tex_pixel
from visa.reference import ReferenceVisa
from visa.renderer import FastVisa

PROPS = settings(max_examples=150, deadline=None, derandomize=True, database=None,
                 suppress_health_check=[HealthCheck.too_slow])
ROOT = Path(__file__).resolve().parent.parent
EXE = [sys.executable, "-m", "mannavisa.cli"]


# ------------------------------------------------------------ generated inputs
def uv_sphere_obj(path: Path, nu: int = 16, nv: int = 8, form: str = "v/vt/vn", scale_uv: float = 1.0):
    """A unit sphere with (u, v) = (longitude, latitude) in [0, 1]."""
    V, T, F = [], [], []
    for j in range(nv + 1):
        th = np.pi * j / nv
        for i in range(nu + 1):
            ph = 2 * np.pi * i / nu
            V.append([np.sin(th) * np.sin(ph), np.cos(th), np.sin(th) * np.cos(ph)])
            T.append([scale_uv * i / nu, scale_uv * (1 - j / nv)])
    for j in range(nv):
        for i in range(nu):
            a = j * (nu + 1) + i
            b = a + nu + 1
            F += [(a, b, b + 1), (a, b + 1, a + 1)]
    lines = [f"v {p[0]:.9g} {p[1]:.9g} {p[2]:.9g}" for p in V]
    lines += [f"vt {t[0]:.9g} {t[1]:.9g}" for t in T]
    if form == "v/vt/vn":
        lines += [f"vn {p[0]:.9g} {p[1]:.9g} {p[2]:.9g}" for p in V]
    for f in F:
        if form == "v/vt/vn":
            lines.append("f " + " ".join(f"{k + 1}/{k + 1}/{k + 1}" for k in f))
        elif form == "v/vt":
            lines.append("f " + " ".join(f"{k + 1}/{k + 1}" for k in f))
        else:
            lines.append("f " + " ".join(f"{k + 1}" for k in f))
    path.write_text("\n".join(lines) + "\n")
    return np.array(V), np.array(T), np.array(F)


def plane_obj(path: Path, repeats: float = 4.0):
    """A unit square in the x-y plane, (u, v) 0..repeats."""
    path.write_text("v -1 -1 0\nv 1 -1 0\nv 1 1 0\nv -1 1 0\n"
                    f"vt 0 0\nvt {repeats} 0\nvt {repeats} {repeats}\nvt 0 {repeats}\n"
                    "vn 0 0 1\nf 1/1/1 2/2/1 3/3/1\nf 1/1/1 3/3/1 4/4/1\n")


def noise_png(path: Path, w: int = 24, h: int = 16, seed: int = 1, grey: bool = False):
    rng = np.random.default_rng(seed)
    img = rng.integers(0, 256, (h, w) if grey else (h, w, 3)).astype(np.uint8)
    Image.fromarray(img).save(path)
    return img


def flat_png(path: Path, level: int = 128, w: int = 8, h: int = 8):
    Image.fromarray(np.full((h, w), level, np.uint8)).save(path)


def run_cli(args, cwd):
    return subprocess.run(EXE + list(args), cwd=cwd, capture_output=True, text=True, timeout=600)


def run_here(args, cwd):
    """`mannavisa ARGS` in this process (the same command line, its status and
    output; the whole runs' checks below need no process of their own: the
    bad-input ones, which read the one error line, start a real one)."""
    out, err, old = io.StringIO(), io.StringIO(), os.getcwd()
    os.chdir(cwd)
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            rc = cli_main(list(args))
    finally:
        os.chdir(old)
    return SimpleNamespace(returncode=rc, stdout=out.getvalue(), stderr=err.getvalue())


# ------------------------------------------------------------ texture coordinates
def test_obj_texture_coordinates_per_corner(tmp_path):
    p = tmp_path / "s.obj"
    V, T, F = uv_sphere_obj(p)
    m = load_mesh(str(p))
    assert m.uv is not None and m.uv.shape == (len(F), 3, 2)
    # the corners' coordinates are the file's vt of each corner
    np.testing.assert_allclose(m.uv, T[F], atol=1e-9)
    # positions and normals as without texture coordinates: reading vt changes no vertex
    q = tmp_path / "n.obj"          # the same file without its vt (faces v//vn)
    lines = []
    for l in p.read_text().splitlines():
        if l.startswith("vt"):
            continue
        if l.startswith("f "):
            l = "f " + " ".join(f"{c.split('/')[0]}//{c.split('/')[2]}" for c in l.split()[1:])
        lines.append(l)
    q.write_text("\n".join(lines) + "\n")
    m0 = load_mesh(str(q))
    assert m0.uv is None
    np.testing.assert_array_equal(m0.positions, m.positions)
    np.testing.assert_array_equal(m0.normals, m.normals)
    np.testing.assert_array_equal(m0.faces, m.faces)


def test_obj_v_vt_form_and_partial(tmp_path):
    p = tmp_path / "a.obj"
    uv_sphere_obj(p, form="v/vt")
    assert load_mesh(str(p)).uv is not None
    p2 = tmp_path / "b.obj"
    uv_sphere_obj(p2, form="v")
    assert load_mesh(str(p2)).uv is None


def test_obj_vt_index_out_of_range(tmp_path):
    p = tmp_path / "bad.obj"
    p.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nvt 1 0\nf 1/1 2/2 3/3\n")
    with pytest.raises(MeshError, match=r"bad\.obj:6: texture index 3 out of range \(2 texture coordinates"):
        load_mesh(str(p))


@pytest.mark.parametrize("names", [("u", "v"), ("s", "t")])
def test_ply_texture_coordinates(tmp_path, names):
    a, b = names
    p = tmp_path / "t.ply"
    p.write_text("ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\n"
                 f"property float z\nproperty float {a}\nproperty float {b}\nelement face 1\n"
                 "property list uchar int vertex_indices\nend_header\n"
                 "0 0 0 0 0\n1 0 0 1 0\n1 1 0 1 1\n0 1 0 0 1\n4 0 1 2 3\n")
    m = load_mesh(str(p))
    np.testing.assert_array_equal(m.uv, [[[0, 0], [1, 0], [1, 1]], [[0, 0], [1, 1], [0, 1]]])


# ------------------------------------------------------------ the unit's pixel stage
@st.composite
def unit_case(draw):
    cw, ch = draw(st.integers(1, 9)), draw(st.integers(1, 9))
    bw, bh = draw(st.integers(1, 7)), draw(st.integers(1, 7))
    seed = draw(st.integers(0, 2**16))
    rng = np.random.default_rng(seed)
    words = np.zeros((cw * ch + bw * bh, 4), np.uint8)
    words[:cw * ch, :3] = rng.integers(0, 256, (cw * ch, 3))
    words[cw * ch:, 3] = rng.integers(0, 256, bw * bh)
    has_tex = draw(st.booleans())          # False: a bump-only texture (no colour image)
    desc = np.zeros((1, texture.DESC_COLS), np.int64)
    desc[0, texture.D_COFF], desc[0, texture.D_CW], desc[0, texture.D_CH] = 0, cw if has_tex else 0, ch
    desc[0, texture.D_BOFF], desc[0, texture.D_BW], desc[0, texture.D_BH] = cw * ch, bw, bh
    desc[0, texture.D_WRAP] = draw(st.integers(0, 1))
    desc[0, texture.D_FILTER] = draw(st.integers(0, 1))
    desc[0, texture.D_BUMPK] = draw(st.integers(0, 1 << 18))
    i32 = st.integers(-(1 << 31), (1 << 31) - 1)
    small = st.integers(-(1 << 20), 1 << 20)
    planes = np.array([[draw(st.integers(-(1 << 10), 1 << 31 - 1)), draw(i32), draw(i32)],
                       [draw(small), draw(small), draw(small)],
                       [draw(small), draw(small), draw(small)]], np.int64)
    return dict(words=words, desc=desc, planes=planes, uoff=draw(st.integers(-300, 300)),
                voff=draw(st.integers(-300, 300)), x=draw(st.integers(0, 1279)), row=draw(st.integers(0, 1023)),
                xref=draw(st.integers(0, 1279)), y0=draw(st.integers(0, 1023)), affine=draw(st.booleans()),
                bump=draw(st.booleans()), banks=draw(st.sampled_from([1, 2, 4])),
                t_texel=draw(st.integers(0, 100_000)))


@PROPS
@given(unit_case())
def test_fast_pixel_stage_equals_reference(c):
    ref = texture.pixel(c["words"], c["desc"], 0, c["planes"], c["uoff"], c["voff"], c["x"], c["row"],
                        c["xref"], c["y0"], c["affine"], c["bump"], c["banks"], c["t_texel"])
    fast = tex_pixel(c["words"], c["desc"], 0, c["planes"], c["uoff"], c["voff"], c["x"], c["row"],
                     c["xref"], c["y0"], c["affine"], c["bump"], c["banks"], c["t_texel"],
                     np.zeros(4, np.int64))
    assert tuple(int(v) for v in fast) == tuple(int(v) for v in ref)


def test_addressing_conventions():
    """OBJ's convention: (0, 0) the image's lower-left, texel i's centre at
    (i + 0.5) / w; repeat and clamp; bilinear at a texel centre is the
    texel; modulate is round(a b / 255)."""
    img = np.arange(4 * 3 * 3, dtype=np.uint8).reshape(3, 4, 3)      # rows top to bottom
    words = np.zeros((12, 4), np.uint8)
    words[:, :3] = img.reshape(-1, 3)
    d = np.zeros(texture.DESC_COLS, np.int64)
    d[texture.D_CW], d[texture.D_CH] = 4, 3
    one = 1 << fx.TEX_UV_FRAC_BITS

    def at(u, v, filt=0, wrap=0):
        d[texture.D_FILTER], d[texture.D_WRAP] = filt, wrap
        return texture.sample(words, d, int(round(u * one)), int(round(v * one)), 4)[0]
    assert at(0.5 / 4, 0.5 / 3) == tuple(img[2, 0])          # lower-left texel
    assert at(3.5 / 4, 2.5 / 3) == tuple(img[0, 3])          # upper-right texel
    assert at(1 + 0.5 / 4, 0.5 / 3) == tuple(img[2, 0])      # repeat
    assert at(1.7, -0.4, wrap=1) == tuple(img[2, 3])         # clamp
    for i in range(4):
        for j in range(3):
            assert at((i + 0.5) / 4, (j + 0.5) / 3, filt=1) == tuple(img[2 - j, i])
    assert [texture.modulate(a, b) for a, b in ((255, 255), (255, 0), (100, 255), (128, 128), (3, 85))] \
        == [255, 0, 100, 64, 1]


# ------------------------------------------------------------ MANNA's texture setup
@PROPS
@given(st.integers(0, 2**31))
def test_texture_records_equal_scalar_reference(seed):
    rng = np.random.default_rng(seed)
    n = 6
    win = np.zeros((n, 3, 4))
    win[:, :, :2] = rng.uniform(-10, 90, (n, 3, 2))
    win[:, :, 2] = rng.uniform(0.1, 0.9, (n, 3))
    win[:, :, 3] = rng.uniform(0.01, 2.0, (n, 3))
    uv = rng.uniform(-5, 5, (n, 3, 2))
    packed, keep, _ = setup(win, np.zeros((n, 3, 3)), width=80, height=64, mode="gouraud",
                            hue_deg=0.0, saturation=0.0)
    affine = bool(seed & 1)
    rec, _ = texture_records(packed, win[keep], uv[keep], 0, "default", affine)
    tid, off, planes = texture.split(rec)
    f = paramset.unpack(packed)
    for k in range(len(keep)):
        r = texture_record_scalar(int(f["xref"][k]), int(f["y0"][k]), win[keep[k]], uv[keep[k]], affine)
        assert [int(off[k, 0]), int(off[k, 1])] == [r["uoff"], r["voff"]]
        assert planes[k].tolist() == [r["qst"], r["dx"], r["dy"]]


def test_record_sizes():
    """96 bytes untextured (the paper's record), 96 + 48 textured."""
    assert paramset.record_size("default") == 96
    assert texture.RECORD_BYTES == 48
    rec, _ = texture_records(np.zeros((0, 96), np.uint8), np.zeros((0, 3, 4)), None, texture.NO_TEXTURE,
                             "default")
    assert rec.shape == (0, 48)


# ------------------------------------------------------------ the whole VISA against its reference
def _textured_batch(cfg, seed, n=12, affine=False):
    rng = np.random.default_rng(seed)
    w, h = cfg["display"]["width"], cfg["display"]["height"]
    win = np.zeros((n, 3, 4))
    c = rng.uniform([0, 0], [w, h], (n, 1, 2))
    win[:, :, :2] = c + rng.uniform(-25, 25, (n, 3, 2))
    win[:, :, 2] = rng.uniform(0.1, 0.9, (n, 3))
    win[:, :, 3] = rng.uniform(0.05, 1.0, (n, 3))
    nrm = rng.normal(size=(n, 3, 3))
    nrm[:, :, 2] = np.abs(nrm[:, :, 2]) + 0.3
    nrm /= np.linalg.norm(nrm, axis=-1, keepdims=True)
    # front faces only (area < 0 in y-down window coordinates)
    a = ((win[:, 1, 0] - win[:, 0, 0]) * (win[:, 2, 1] - win[:, 0, 1])
         - (win[:, 2, 0] - win[:, 0, 0]) * (win[:, 1, 1] - win[:, 0, 1]))
    win[a > 0] = win[a > 0][:, ::-1]
    nrm[a > 0] = nrm[a > 0][:, ::-1]
    uv = rng.uniform(-2, 3, (n, 3, 2))
    mode = cfg["visa"]["shading"]
    packed, keep, _ = setup(win, nrm, width=w, height=h, mode=mode, hue_deg=40.0, saturation=0.6)
    ids = rng.integers(0, 2, len(keep))
    recs = []
    for k in range(len(keep)):
        r, _ = texture_records(packed[k:k + 1], win[keep[k]][None], uv[keep[k]][None], int(ids[k]),
                               "default", affine)
        recs.append(r)
    rec = np.concatenate(recs) if recs else np.zeros((0, 48), np.uint8)
    rec[ids == 1] = texture_records(packed[ids == 1], win[keep][ids == 1], None, texture.NO_TEXTURE,
                                    "default")[0] if (ids == 1).any() else rec[ids == 1]
    eye = np.zeros((len(keep), 3, 3))
    eye[:, :, 2] = -1.0 / win[keep][:, :, 3]
    side = phong_side_data(win[keep], eye, nrm[keep])
    return np.concatenate([packed, rec], axis=1), side


@pytest.mark.parametrize("shading,filt,interp,banks,bump", [
    ("reflectance-map", "nearest", "perspective", 4, True),
    ("reflectance-map", "bilinear", "affine", 1, True),
    ("gouraud", "bilinear", "perspective", 2, False),
    ("phong", "nearest", "perspective", 4, False),
])
@settings(max_examples=6, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(seed=st.integers(0, 2**20))
def test_textured_visa_equals_reference(tmp_path, shading, filt, interp, banks, bump, seed):
    """The fused kernel with the texture unit against ReferenceVisa, bit
    for bit (images, z, every counter, the clock), on random textured and
    untextured triangles mixed in each batch (hypothesis: the seed)."""
    tex = tmp_path / "t.png"
    noise_png(tex, 7, 5)
    hmap = tmp_path / "h.png"
    noise_png(hmap, 6, 9, seed=3, grey=True)
    sets = [f"visa.shading={shading}", f"scene.texture={tex}", f"scene.texture_filter={filt}",
            f"visa.texture_interp={interp}", f"visa.texture_banks={banks}", "visa.t_texel=3.5e-8"]
    if bump:
        sets += [f"scene.bump={hmap}", "scene.bump_scale=3.0"]
    cfg = small_cfg(*sets, width=64, height=48)
    from manna.reflectance import Lighting, reflectance_maps
    lt = Lighting(cfg, np.eye(4))
    fast, ref = FastVisa(cfg, lt), ReferenceVisa(cfg, lt)
    maps = reflectance_maps(lt, int(cfg["visa"]["rm_size"]))
    fast.load_rm(0, maps)
    ref.load_rm(0, maps)
    for frame in range(2):
        fast.begin_frame()
        ref.begin_frame()
        for b in range(2):
            packed, side = _textured_batch(cfg, seed + 10 * frame + b, affine=interp == "affine")
            side = side if shading == "phong" else None
            assert fast.render(packed, side) == ref.render(packed, side)
        sf, sr = fast.end_frame(), ref.end_frame()
        np.testing.assert_array_equal(fast.image(), ref.image())
        np.testing.assert_array_equal(fast.zf.zmem, ref.zf.zmem)
        for k, v in sr.items():
            assert sf[k] == v, k
        assert fast.t == ref.t
        assert sf["texels_fetched"] > 0
    if banks == 1:         # 35 ns reads: one bank cannot keep the 20 ns clock
        assert sf["texture_stall_s"] > 0


# ------------------------------------------------------------ whole runs
SCENE = """
[scene]
mesh = "s.obj"
{extra}
[camera]
eye = [0.0, 0.3, 3.0]
[display]
width = 96
height = 72
[visa]
shading = "{shading}"
{visa}
[system]
manna_nodes = 2
"""


def _write(tmp_path, extra="", shading="reflectance-map", visa=""):
    uv_sphere_obj(tmp_path / "s.obj")
    noise_png(tmp_path / "tex.png")
    (tmp_path / "c.toml").write_text(SCENE.format(extra=extra, shading=shading, visa=visa))
    return tmp_path / "c.toml"


def _render(cfg_path, out, *more):
    r = run_here(["render", str(cfg_path), "--out", str(out), "--force", *more], cwd=cfg_path.parent)
    assert r.returncode == 0, r.stderr
    return (np.asarray(Image.open(out / "frame0000.png").convert("RGB")),
            json.loads((out / "stats.json").read_text()))


def test_flat_height_map_gives_the_unbumped_image(tmp_path):
    flat_png(tmp_path / "flat.png", 90)
    plain = _write(tmp_path)
    img0, st0 = _render(plain, tmp_path / "o0")
    (tmp_path / "b.toml").write_text(SCENE.format(extra='bump = "flat.png"\nbump_scale = 5.0',
                                                  shading="reflectance-map", visa=""))
    img1, st1 = _render(tmp_path / "b.toml", tmp_path / "o1")
    np.testing.assert_array_equal(img0, img1)
    assert st1["parameter_set_bytes"] == 144 and st0["parameter_set_bytes"] == 96
    # a height map with relief does change the image
    noise_png(tmp_path / "rough.png", 16, 16, grey=True)
    (tmp_path / "r.toml").write_text(SCENE.format(extra='bump = "rough.png"\nbump_scale = 5.0',
                                                  shading="reflectance-map", visa=""))
    img2, _ = _render(tmp_path / "r.toml", tmp_path / "o2")
    assert (img2 != img0).any()


def test_textured_image_modulates_the_shaded_one(tmp_path):
    """A white texture gives the untextured image bit for bit; a textured
    one shows texel x lightness (within the rounding of modulate)."""
    Image.fromarray(np.full((4, 4, 3), 255, np.uint8)).save(tmp_path / "white.png")
    plain = _write(tmp_path)
    img0, _ = _render(plain, tmp_path / "o0")
    (tmp_path / "w.toml").write_text(SCENE.format(extra='texture = "white.png"', shading="gouraud", visa=""))
    (tmp_path / "g.toml").write_text(SCENE.format(extra="", shading="gouraud", visa=""))
    imgw, _ = _render(tmp_path / "w.toml", tmp_path / "ow")
    imgg, _ = _render(tmp_path / "g.toml", tmp_path / "og")
    np.testing.assert_array_equal(imgw, imgg)
    (tmp_path / "t.toml").write_text(SCENE.format(extra='texture = "tex.png"', shading="gouraud", visa=""))
    imgt, st = _render(tmp_path / "t.toml", tmp_path / "ot")
    cov = imgg.sum(axis=2) > 0
    assert ((imgt.sum(axis=2) > 0) <= cov).all()
    assert (imgt[cov].astype(int) <= imgg[cov].astype(int)).all()   # a texel <= 1 only darkens
    assert (imgt[cov] != imgg[cov]).any()
    assert st["totals"]["texels_fetched"] == st["pixels_written"]    # nearest: one per pixel


def test_texture_memory_limits_the_frame(tmp_path):
    """Bilinear filtering from one bank: 4 fetches x t_texel = 80 ns per
    pixel against a 20 ns pipeline clock: the frame's limiting stage is
    the texture unit; with 4 banks it is not."""
    extra = 'texture = "tex.png"\ntexture_filter = "bilinear"'
    cfg = _write(tmp_path, extra=extra, visa="texture_banks = 1")
    _, st1 = _render(cfg, tmp_path / "o1")
    assert st1["per_frame"][0]["bottleneck"] == "texture"
    assert st1["totals"]["texels_fetched"] == 4 * st1["pixels_written"]
    ch = st1["per_frame"][0]["channels"]["mono"]
    # 60 ns of stall per textured pixel (80 - 20)
    assert ch["texture_stall_s"] == pytest.approx(st1["pixels_written"] * 60e-9, rel=1e-9)
    (tmp_path / "c4.toml").write_text(SCENE.format(extra=extra, shading="reflectance-map",
                                                   visa="texture_banks = 4"))
    _, st4 = _render(tmp_path / "c4.toml", tmp_path / "o4")
    assert st4["per_frame"][0]["bottleneck"] != "texture"
    assert st4["per_frame"][0]["channels"]["mono"]["texture_stall_s"] == 0.0


LINK = """
[scene]
mesh = "s.obj"
{extra}
[display]
width = 320
height = 256
[system]
manna_nodes = 4
link_bandwidth = 2e6
"""


def test_link_bound_throughput_falls_by_the_record_ratio(tmp_path):
    """A link-bound run: polygons/s of the textured scene / the untextured
    one = 96 / 144 bytes, within 3 % (the RM blocks and latency share the
    link too)."""
    uv_sphere_obj(tmp_path / "s.obj", 48, 24)
    noise_png(tmp_path / "tex.png")
    res = {}
    for name, extra in (("plain", ""), ("tex", 'texture = "tex.png"')):
        (tmp_path / f"{name}.toml").write_text(LINK.format(extra=extra))
        out = tmp_path / name
        r = run_here(["run", f"{name}.toml", "--embedded", "--frames", "2", "--out", str(out), "--force"],
                     cwd=tmp_path)
        assert r.returncode == 0, r.stderr
        res[name] = json.loads((out / "stats.json").read_text())
    assert res["plain"]["bottleneck"] == res["tex"]["bottleneck"] == "link"
    assert res["plain"]["parameter_set_bytes"] == 96 and res["tex"]["parameter_set_bytes"] == 144
    assert res["plain"]["parameter_sets"] == res["tex"]["parameter_sets"]
    ratio = res["tex"]["polygons_per_s"] / res["plain"]["polygons_per_s"]
    assert ratio == pytest.approx(96 / 144, rel=0.03), ratio


# ------------------------------------------------------------ bad input: one line, exit 2
@pytest.mark.parametrize("case,extra,needle", [
    ("missing", 'texture = "nope.png"', "scene.texture: no texture file"),
    ("not-png", 'texture = "fake.png"', "not a PNG file"),
    ("empty", 'texture = "zero.png"', "0x0"),
    ("filter", 'texture = "tex.png"\ntexture_filter = "trilinear"', "scene.texture_filter"),
    ("no-uv", 'texture = "checker"', "has no texture coordinates"),
])
def test_bad_texture_input(tmp_path, case, extra, needle):
    _write(tmp_path, extra=extra)
    (tmp_path / "fake.png").write_text("this is not an image\n")
    # a PNG signature and an IHDR of 0 x 0
    (tmp_path / "zero.png").write_bytes(b"\x89PNG\r\n\x1a\n" + b"\x00\x00\x00\rIHDR" + b"\x00" * 8
                                        + b"\x08\x02\x00\x00\x00" + b"\x00" * 4)
    if case == "no-uv":
        uv_sphere_obj(tmp_path / "s.obj", form="v")
    r = run_cli(["render", "c.toml", "--out", str(tmp_path / "o"), "--force"], cwd=tmp_path)
    assert r.returncode == 2, (r.returncode, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], r.stderr
    assert "Traceback" not in r.stderr


def test_texture_keys_refused_where_they_cannot_work(tmp_path):
    uv_sphere_obj(tmp_path / "s.obj")
    with pytest.raises(ConfigError, match="fast-phong takes no texture"):
        config_from_text(f'[scene]\nmesh = "{tmp_path / "s.obj"}"\ntexture = "checker"\n'
                         '[visa]\nshading = "fast-phong"\n')
    flat_png(tmp_path / "f.png")
    with pytest.raises(ConfigError, match="needs visa.shading reflectance-map"):
        config_from_text(f'[scene]\nmesh = "{tmp_path / "s.obj"}"\nbump = "{tmp_path / "f.png"}"\n'
                         '[visa]\nshading = "gouraud"\n')


# ------------------------------------------------------------ study accuracy's texture rows
def test_study_texture_rows():
    """Affine against perspective-correct, nearest against bilinear, on
    their own front against the float64 reference: bilinear perspective
    is the most accurate and the dearest, affine nearest the cheapest;
    each cheaper step costs accuracy."""
    from mannavisa.studies.accuracy import texture_rows
    cfg = small_cfg("visa.local_viewer=false", width=160, height=128)
    rows = {r["knob"]: r for r in texture_rows(cfg, 1)}
    assert set(rows) == {"perspective nearest", "perspective bilinear", "affine nearest", "affine bilinear"}
    pb, ab = rows["perspective bilinear"], rows["affine bilinear"]
    pn, an = rows["perspective nearest"], rows["affine nearest"]
    assert pb["psnr_db"] > ab["psnr_db"] and pb["psnr_db"] > pn["psnr_db"]
    assert pb["psnr_db"] > 45.0
    assert an["hw_ops_per_frame"] < pn["hw_ops_per_frame"] < pb["hw_ops_per_frame"]
    assert an["hw_ops_per_frame"] < ab["hw_ops_per_frame"] < pb["hw_ops_per_frame"]
    assert pb["pareto_hw"] and an["pareto_hw"]
    assert all(r["link_bytes_per_frame"] == 144 * r["parameter_sets"] for r in rows.values())


def test_study_bump_rows():
    """Bump mapping against none, against the float64 model of the same
    tilt: the bumped render is close to it, leaving the bumps out is not,
    and costs fewer operations and link bytes."""
    from mannavisa.studies.accuracy import bump_rows
    cfg = small_cfg("visa.local_viewer=false", width=160, height=128)
    b, n = bump_rows(cfg, 1)
    assert b["knob"] == "reflectance-map bump" and n["knob"] == "reflectance-map none"
    assert b["psnr_db"] > 35.0 and n["psnr_db"] < b["psnr_db"] - 10.0
    assert n["hw_ops_per_frame"] < b["hw_ops_per_frame"]
    assert n["link_bytes_per_frame"] * 144 == b["link_bytes_per_frame"] * 96
    assert b["pareto_hw"] and n["pareto_hw"]
