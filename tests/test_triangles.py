"""Where the triangles went (stats.json "triangles", the summary's
"triangles" row): MANNA's geometry counts per view, the same for `render`
and `run` (any process count), adding up to the mesh's triangles and the
parameter sets sent; objects culled as a whole counted too."""
from __future__ import annotations

import json

import pytest

import runutil as U
from mannavisa import cli
from mannavisa.stats import TRIANGLE_KEYS

DROPPED = ("object_culled", "nonfinite", "culled", "outside", "degenerate", "empty")


def _go(tmp_path, capsys, cmd, name, config, *sets, extra=(), frames=1):
    out = tmp_path / name
    argv = [cmd, config, "--out", str(out), "--frames", str(frames), *U.sets(*U.SMALL, *sets), *extra]
    if cmd == "run" and not extra:
        argv.append("--embedded")
    assert cli.main(argv) == 0
    text = capsys.readouterr().out
    return json.loads((out / "stats.json").read_text()), text


@pytest.mark.parametrize("config", ["stereo", "mono"])
def test_triangles_add_up_and_agree_between_render_and_run(tmp_path, capsys, config):
    sets = ("scene.spin_deg_per_frame=11",)
    run, text = _go(tmp_path, capsys, "run", "r", U.config(config), *sets, frames=2)
    ren, _ = _go(tmp_path, capsys, "render", "d", U.config(config), *sets, frames=2)
    assert run["triangles"] == ren["triangles"]
    mesh = run["mesh"]["triangles"]
    for view, t in run["triangles"].items():
        assert list(t) == list(TRIANGLE_KEYS)
        assert t["object_culled"] + t["triangles_in"] == 2 * mesh
        # no clipping here: every triangle not dropped became one parameter set
        assert t["clipped"] == 0
        assert t["triangles_in"] - sum(t[k] for k in DROPPED if k != "object_culled") == t["parameter_sets"]
    assert sum(t["parameter_sets"] for t in run["triangles"].values()) == round(
        run["polygons_per_s"] * sum(run["virtual_time_s"]))
    row = next(ln for ln in text.splitlines() if ln.strip().startswith("triangles"))
    t = next(iter(run["triangles"].values()))
    assert f"{mesh:,} in" in row and "back-face culled" in row and "parameter sets sent" in row


def test_triangles_with_object_culls(tmp_path, capsys):
    """The showroom's camera path leaves objects out of some frames' views;
    clipping at the view's edges."""
    emb, _ = _go(tmp_path, capsys, "run", "e", U.config("showroom"), frames=3)
    for t in emb["triangles"].values():
        assert t["object_culled"] + t["triangles_in"] == 3 * emb["mesh"]["triangles"]


@pytest.mark.slow      # a 3-rank showroom run; the default run: the fates in one process, above
@pytest.mark.mpi
def test_triangles_at_another_process_count_and_with_object_culls(tmp_path, capsys):
    """The same fates on 3 processes as in one."""
    emb, _ = _go(tmp_path, capsys, "run", "e", U.config("showroom"), frames=3)
    r = U.run_cli(["run", U.config("showroom"), "--out", str(tmp_path / "n"), "--frames", "3", "--np", "3",
                   *U.sets(*U.SMALL)], timeout=300)
    assert r.returncode == 0, r.stderr
    assert json.loads((tmp_path / "n" / "stats.json").read_text())["triangles"] == emb["triangles"]
    for t in emb["triangles"].values():
        assert t["object_culled"] + t["triangles_in"] == 3 * emb["mesh"]["triangles"]


def test_object_culled_whole(tmp_path, capsys):
    """An object far beside the view is culled by its bounding sphere: its
    triangles are object_culled, never processed."""
    far = tmp_path / "far.toml"
    far.write_text('[[scene.objects]]\nmesh = "sphere"\n'
                   'transform = [[0.45, 0, 0, 0], [0, 0.45, 0, 0], [0, 0, 0.45, 0], [0, 0, 0, 1]]\n'
                   '[[scene.objects]]\nmesh = "torus"\n'
                   'transform = [[0.45, 0, 0, 40], [0, 0.45, 0, 0], [0, 0, 0.45, 0], [0, 0, 0, 1]]\n')
    st, text = _go(tmp_path, capsys, "run", "o", str(far), "camera.fit=off")
    t = st["triangles"]["mono"]
    assert t["object_culled"] > 0 and t["object_culled"] + t["triangles_in"] == st["mesh"]["triangles"]
    assert f"{t['object_culled']:,} object-culled" in text
