"""Bad input through the `mannavisa render` command line: exit status 2 and
ONE line on stderr naming the file (and line or key), never a traceback;
and awkward scenes that must still render (exit 0, a PNG and stats.json)."""
from __future__ import annotations

import json
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

import runutil as U
from mannavisa.cli import main
from mannavisa.config import SHADINGS

W, H = 64, 48
TIMEOUT = 180          # s, per subprocess: never hang the suite
BASE_TOML = f"[display]\nwidth = {W}\nheight = {H}\n"
# c.toml: the camera as given (camera.fit = "off"): the awkward scenes below
# are placed against the default eye at z = 3 (behind it, beside the view, ...)
CAMERA_AS_GIVEN = '[camera]\nfit = "off"\n'



@pytest.fixture
def work(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "c.toml").write_text(BASE_TOML + CAMERA_AS_GIVEN)
    return tmp_path


def run_main(capsys, *args):
    rc = main(["render", *args])
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


def assert_one_line_error(rc, err, *needles):
    assert rc == 2, f"exit status {rc}, stderr {err!r}"
    lines = err.strip("\n").split("\n")
    assert len(lines) == 1, f"expected one line on stderr, got {err!r}"
    assert "Traceback" not in err
    assert lines[0].startswith("mannavisa: error: ")
    for n in needles:
        assert n in lines[0], f"{n!r} not in {lines[0]!r}"


def ply_ascii(body_vertices: str, faces: str = "3 0 1 2\n", nv: int = 3, nf: int = 1) -> str:
    return ("ply\nformat ascii 1.0\n"
            f"element vertex {nv}\nproperty float x\nproperty float y\nproperty float z\n"
            f"element face {nf}\nproperty list uchar int vertex_indices\nend_header\n"
            + body_vertices + faces)


def ply_binary(verts, faces) -> bytes:
    head = ("ply\nformat binary_little_endian 1.0\n"
            f"element vertex {len(verts)}\nproperty float x\nproperty float y\nproperty float z\n"
            f"element face {len(faces)}\nproperty list uchar int vertex_indices\nend_header\n").encode()
    body = b"".join(struct.pack("<3f", *v) for v in verts)
    body += b"".join(struct.pack("<B3i", 3, *f) for f in faces)
    return head + body


TRI = "v -1 -1 0\nv 1 -1 0\nv 0 1 0\n"

# (file name, content, needles: substrings the one error line must hold)
BAD_MESHES = [
    ("badindex.obj", TRI + "f 1 2 x\n", ["badindex.obj:4", "'x'"]),
    ("range.obj", TRI + "f 1 2 9\n", ["range.obj:4", "9"]),
    ("zero.obj", TRI + "f 0 1 2\n", ["zero.obj:4"]),
    ("word.obj", "v 0 zero 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n", ["word.obj:1", "zero"]),
    ("short.obj", "v 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n", ["short.obj:1"]),
    ("twoverts.obj", TRI + "f 1 2\n", ["twoverts.obj:4"]),
    ("stmt.obj", TRI + "q 1 2 3\nf 1 2 3\n", ["stmt.obj:4"]),
    ("nan.obj", "v 0 0 0\nv 1 0 nan\nv 0 1 0\nf 1 2 3\n", ["nan.obj:2", "non-finite"]),
    ("inf.obj", "v 0 0 0\nv 1 -inf 0\nv 0 1 0\nf 1 2 3\n", ["inf.obj:2", "non-finite"]),
    ("overflow.obj", "v 0 0 0\nv 1 1e999 0\nv 0 1 0\nf 1 2 3\n", ["overflow.obj:2"]),
    ("nan_normal.obj", TRI + "vn 0 0 nan\nf 1//1 2//1 3//1\n", ["nan_normal.obj:4"]),
    ("noply.ply", "plx\n", ["noply.ply:1"]),
    ("noend.ply", "ply\nformat ascii 1.0\nelement vertex 3\n", ["noend.ply"]),
    ("noz.ply", "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
                "end_header\n0 0\n1 0\n0 1\n", ["noz.ply:3", "'z'"]),
    ("trunc.ply", ply_ascii("0 0 0\n1 0 0\n", faces=""), ["trunc.ply:"]),
    ("nan.ply", ply_ascii("0 0 0\n1 0 nan\n0 1 0\n"), ["nan.ply:11", "non-finite"]),
    ("inf.ply", ply_ascii("0 0 0\n1 0 0\ninf 1 0\n"), ["inf.ply:12", "non-finite"]),
    ("index.ply", ply_ascii("0 0 0\n1 0 0\n0 1 0\n", faces="3 0 1 7\n"), ["index.ply:"]),
    ("badfmt.ply", "ply\nformat ascii 2.0\nend_header\n", ["badfmt.ply:2"]),
    ("binnan.ply", ply_binary([(0, 0, 0), (1, 0, float("nan")), (0, 1, 0)], [(0, 1, 2)]), ["binnan.ply"]),
    ("bintrunc.ply", ply_binary([(0, 0, 0), (1, 0, 0), (0, 1, 0)], [(0, 1, 2)])[:-5], ["bintrunc.ply"]),
    # a mesh with no triangles: nothing to draw is an input error, not a warning
    ("empty.obj", "# nothing here\n", ["empty.obj", "no triangles"]),
    ("verts_only.obj", TRI, ["verts_only.obj", "no triangles"]),
    ("empty.ply", ply_ascii("", faces="", nv=0, nf=0), ["empty.ply", "no triangles"]),
    ("verts_only.ply", ply_binary([(0, 0, 0), (1, 0, 0), (0, 1, 0)], []), ["verts_only.ply", "no triangles"]),
]


@pytest.mark.parametrize("name,content,needles", BAD_MESHES, ids=[b[0] for b in BAD_MESHES])
def test_bad_mesh_one_line_exit_2(work, capsys, name, content, needles):
    p = work / name
    (p.write_bytes if isinstance(content, bytes) else p.write_text)(content)
    rc, out, err = run_main(capsys, "c.toml", "--out", "o", "--set", f"scene.mesh={name}")
    assert_one_line_error(rc, err, *needles)
    assert not (work / "o" / "stats.json").exists()


def test_mesh_error_line_is_exact(work, capsys):
    """manna's MeshError reaches the user as the application's one line:
    its message with the byte that is not printable escaped."""
    path, line = U.bad_ply(work / "bad.ply")
    rc, out, err = run_main(capsys, "c.toml", "--out", "o", "--set", f"scene.mesh={path}")
    assert rc == 2 and err == f"mannavisa: error: {line}\n", (rc, err)


BAD_CONFIGS = [
    ("syntax.toml", "[display\nwidth = 64\n", [], ["syntax.toml", "line 1"]),
    ("syntax2.toml", BASE_TOML + "x = = 3\n", [], ["syntax2.toml", "line 4"]),
    ("unknown.toml", BASE_TOML + "widht = 5\n", [], ["unknown.toml", "display.widht", "display.width"]),
    ("unknown_sec.toml", BASE_TOML + "[camra]\neye = [0, 0, 3]\n", [], ["unknown_sec.toml", "camra"]),
    ("type.toml", "[display]\nwidth = \"64\"\nheight = 48\n", [], ["type.toml", "display.width", "integer"]),
    ("type_vec.toml", BASE_TOML + "[camera]\neye = [0, \"a\", 3]\n", [], ["type_vec.toml", "camera.eye"]),
    ("range.toml", BASE_TOML + "[visa]\nrm_size = 5\n", [], ["range.toml", "visa.rm_size"]),
    ("choice.toml", BASE_TOML + "[visa]\nshading = \"fong\"\n", [], ["choice.toml", "visa.shading"]),
    ("nanf.toml", BASE_TOML + "[camera]\nfov_y = nan\n", [], ["nanf.toml", "camera.fov_y"]),
    ("c.toml", None, ["--set", "display.widht=3"], ["--set display.widht=3", "display.width"]),
    ("c.toml", None, ["--set", "display.width=abc"], ["--set display.width=abc", "display.width"]),
    ("c.toml", None, ["--set", "camera.near=0"], ["camera.near"]),
    ("c.toml", None, ["--set", "noequals"], ["--set noequals"]),
    ("c.toml", None, ["--set", "scene.mesh=missing.obj"], ["missing.obj"]),
    ("c.toml", None, ["--set", "scene.mesh=mesh.stl"], ["scene.mesh", "mesh.stl"]),
    ("c.toml", None, ["--frames", "0"], ["--frames"]),
    ("nofile.toml", None, [], ["nofile.toml"]),
]


@pytest.mark.parametrize("name,content,extra,needles", BAD_CONFIGS,
                         ids=[f"{b[0]}{' '.join(b[2])}" for b in BAD_CONFIGS])
def test_bad_config_one_line_exit_2(work, capsys, name, content, extra, needles):
    if content is not None:
        (work / name).write_text(content)
    rc, out, err = run_main(capsys, name, "--out", "o", *extra)
    assert_one_line_error(rc, err, *needles)


def test_bad_input_through_a_real_process(work):
    """Exit status, one line and no traceback as a user sees them."""
    (work / "nan.obj").write_text("v 0 0 0\nv 1 0 nan\nv 0 1 0\nf 1 2 3\n")
    (work / "bad.toml").write_text(BASE_TOML + "[visa]\nfcm_bits = \"eight\"\n")
    for args, needles in ((["c.toml", "--set", "scene.mesh=nan.obj"], ["nan.obj:2"]),
                          (["bad.toml"], ["bad.toml", "visa.fcm_bits"])):
        r = subprocess.run([sys.executable, "-m", "mannavisa.cli", "render", *args, "--out", "o"],
                           capture_output=True, text=True, timeout=TIMEOUT, cwd=work)
        assert_one_line_error(r.returncode, r.stderr, *needles)


# --- scenes that must render ---------------------------------------------------

RENDERABLE = {
    "degenerate.obj": ("v 0 0 0\nv 1 0 0\nv 2 0 0\nv 0 1 0\nv 0.5 0.5 0\n"
                       "f 1 2 3\nf 1 1 2\nf 4 4 4\nf 1 2 4\nf 1 5 4\n"),          # collinear, repeated
    "zero_area_only.obj": "v 0 0 0\nv 1 0 0\nv 2 0 0\nf 1 2 3\nf 3 2 1\nf 1 1 1\n",
    "behind.obj": "v -1 -1 10\nv 1 -1 10\nv 0 1 10\nf 1 2 3\n",                # behind the eye (z = 3)
    "aside.obj": "v 100 100 0\nv 101 100 0\nv 100 101 0\nf 1 2 3\n",
    "far.obj": "v -1 -1 -500\nv 1 -1 -500\nv 0 1 -500\nf 1 2 3\n",             # beyond camera.far
    "near.obj": ("v -1 -1 2.95\nv 1 -1 2.95\nv 0 1 -1\nf 1 2 3\n"
                 "v -2 -2 5\nv 2 -2 5\nv 0 2 -1\nf 4 5 6\n"),                   # crossing the near plane / eye
    "eye_plane.obj": "v -1 -1 3\nv 1 -1 3\nv 0 1 -1\nf 1 2 3\n",              # a vertex at w = 0
    "huge.obj": ("v -1e30 -1e30 0\nv 1e30 -1e30 0\nv 0 1e30 0\nf 1 2 3\n"
                 "v -1 -1 0\nv 1 -1 0\nv 0 1 1e30\nf 4 5 6\n"),
    "huger.obj": "v -1e200 -1e200 0\nv 1e200 -1e200 0\nv 0 1e200 0\nf 1 2 3\n",
    "tiny.obj": "v 0 0 0\nv 1e-30 0 0\nv 0 1e-30 0\nf 1 2 3\n",
}


#: what the one warning line of a scene that draws nothing says
WHY_EMPTY = {
    "behind.obj": "behind the near plane (or behind the eye) (camera.near = 0.1)",
    "aside.obj": "every triangle is outside the view",
    "far.obj": "beyond the far plane (camera.far = 100)",
    "zero_area_only.obj": "all 3 triangles in view have zero area on screen",
}


def check_rendered(outdir: Path, frames=1):
    stats = json.loads((outdir / "stats.json").read_text())
    assert stats["frames"] == frames and len(stats["per_frame"]) == frames
    for f in range(frames):
        with Image.open(outdir / f"frame{f:04d}.png") as im:
            assert im.size == (W, H) and im.mode == "RGB"
    return stats


@pytest.mark.parametrize("name", list(RENDERABLE))
@pytest.mark.parametrize("shading", ["reflectance-map", "phong"])
def test_awkward_scene_renders(work, capsys, name, shading):
    (work / name).write_text(RENDERABLE[name])
    rc, out, err = run_main(capsys, "c.toml", "--out", "o", "--frames", "2",
                            "--set", f"scene.mesh={name}", "--set", f"visa.shading={shading}",
                            "--set", "scene.spin_deg_per_frame=30")
    assert rc == 0, err
    assert "Traceback" not in err
    stats = check_rendered(work / "o", 2)
    if name == "near.obj":
        assert stats["per_frame"][0]["channels"]["mono"]["clipped"] > 0
        assert stats["totals"]["pixels_written"] > 0
    if name in ("behind.obj", "aside.obj", "far.obj",
                "zero_area_only.obj"):
        assert stats["totals"]["pixels_written"] == 0
        img = np.asarray(Image.open(work / "o" / "frame0001.png"))
        assert (img == 0).all()
        # no work: no bottleneck, and one warning line saying why
        assert stats["bottleneck"] == "none"
        assert len(stats["warnings"]) == 1 and err.count("mannavisa: warning: ") == 1
        assert WHY_EMPTY[name] in stats["warnings"][0], (stats["warnings"], err)
        assert stats["warnings"][0].startswith("frames 0-1: nothing drawn: ")


@pytest.mark.parametrize("shading", SHADINGS)
def test_every_shading_method_renders(work, capsys, shading):
    rc, out, err = run_main(capsys, "c.toml", "--out", "o", "--set", f"visa.shading={shading}",
                            "--set", "scene.mesh=torus")
    assert rc == 0, err
    stats = check_rendered(work / "o")
    assert stats["totals"]["pixels_written"] > 200


def test_renders_through_a_real_process(work):
    (work / "near.obj").write_text(RENDERABLE["near.obj"])
    (work / "huge.obj").write_text(RENDERABLE["huge.obj"])
    for mesh in ("near.obj", "huge.obj"):
        out = work / f"o_{mesh}"
        r = subprocess.run([sys.executable, "-m", "mannavisa.cli", "render", "c.toml", "--out", str(out),
                            "--set", f"scene.mesh={mesh}"],
                           capture_output=True, text=True, timeout=TIMEOUT, cwd=work)
        assert r.returncode == 0, r.stderr
        assert "Traceback" not in r.stderr and r.stderr == ""
        check_rendered(out)


@pytest.mark.parametrize("size", ["1e15", "1e30"])
def test_huge_triangle_containing_the_view_covers_every_pixel(work, capsys, size):
    (work / "h.obj").write_text(f"v -{size} -{size} 0\nv {size} -{size} 0\nv 0 {size} 0\nf 1 2 3\n")
    rc, out, err = run_main(capsys, "c.toml", "--out", "o", "--set", "scene.mesh=h.obj")
    assert rc == 0
    stats = check_rendered(work / "o")
    assert stats["totals"]["pixels_written"] == W * H


def test_huge_front_face_is_not_culled(work, capsys):
    import warnings
    (work / "h.obj").write_text(RENDERABLE["huger.obj"])
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        rc, out, err = run_main(capsys, "c.toml", "--out", "o", "--set", "scene.mesh=h.obj",
                                "--frames", "2", "--set", "scene.spin_deg_per_frame=30")
    assert rc == 0
    stats = check_rendered(work / "o", 2)
    assert not [w for w in caught if issubclass(w.category, RuntimeWarning)]
    assert stats["per_frame"][0]["channels"]["mono"]["pixels_written"] > 0
    assert stats["per_frame"][1]["channels"]["mono"]["culled"] == 0
    assert stats["per_frame"][1]["channels"]["mono"]["pixels_written"] > 0


def test_paper_machine_refuses_more_nodes(tmp_path, capsys):
    """configs/manna-paper-100.toml is exactly the paper's layout: 160 nodes do
    not fit it, one line naming the topology, exit 2."""
    from pathlib import Path
    from mannavisa.cli import main
    cfg = str(Path(__file__).resolve().parents[1] / "configs" / "manna-paper-100.toml")
    rc = main(["run", cfg, "--out", str(tmp_path / "o"), "--embedded", "--set", "system.manna_nodes=160",
               "--set", "display.width=64", "--set", "display.height=48", "--set", "scene.polygon_pixels=40"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1
    assert "topology 'clustered'" in err and "160 MANNA nodes" in err


#: the default run keeps one case (each is two real processes; test_mesh
#: reads every empty and vertices-only file in-process); the other seven are slow
_EMPTY_FAST = {("empty.ply", "auto")}


@pytest.mark.parametrize("name,fit", [pytest.param(n, f, marks=() if (n, f) in _EMPTY_FAST else pytest.mark.slow,
                                                   id=f"{n}-{f}")
                                      for f in ("auto", "off")
                                      for n in ("empty.obj", "empty.ply", "verts_only.obj", "verts_only.ply")])
def test_empty_mesh_is_an_input_error_for_run(work, name, fit):
    """`mannavisa run` (launcher and ranks, or --embedded) refuses a mesh
    with no triangles in one line, exit 2, whether the camera fit has read
    the file or not."""
    content = dict((b[0], b[1]) for b in BAD_MESHES)[name]
    (work / name).write_bytes(content if isinstance(content, bytes) else content.encode())
    for extra in (["--embedded"], ["--np", "2"]):
        r = subprocess.run([sys.executable, "-m", "mannavisa.cli", "run", "c.toml", "--out", "o", "--force",
                            "--set", f"scene.mesh={name}", "--set", f"camera.fit={fit}", *extra],
                           capture_output=True, text=True, timeout=TIMEOUT, cwd=work)
        assert_one_line_error(r.returncode, r.stderr, name, "no triangles")
