"""Advice that works: every warning that suggests something is followed
here, and the outcome must change.  A frame that draws nothing because the
scene is behind the near plane, beyond the far plane, beside the view or
too small gets "--set camera.fit=auto frames the scene"; with it added
(the config's own near and far in the file, as configs/stereo.toml and
configs/mono.toml have them), the frame draws the scene and no warning
is left.  Near and far given by --set stay pinned, and the note says so."""
from __future__ import annotations

import json
import re

import pytest

import runutil as U
from mannavisa.cli import main
from mannavisa.config import load_config

SMALL = ["display.width=96", "display.height=80"]
TRI = "v -1 -1 {z}\nv 1 -1 {z}\nv 0 1 {z}\nf 1 2 3\n"
#: meshes the demo camera (eye z = 3, near 0.1, far 100) does not show, and the kind of warning
CASES = {
    # behind the eye: the camera looks down -z from z = 3
    "behind": (TRI.format(z=10), "behind the near plane"),
    "beyond": (TRI.format(z=-500), "beyond the far plane"),
    "outside": ("v 100 100 0\nv 101 100 0\nv 100 101 0\nf 1 2 3\n", "outside the view"),
    "small": ("v 0 0 0\nv 1e-4 0 0\nv 0 1e-4 0\nf 1 2 3\n", "span only"),
    # far enough that the file's near and far (0.1, 100) cut it away once the eye is fitted
    "far-and-huge": ("v -1000 -1000 -5000\nv 1000 -1000 -5000\nv 0 1000 -5000\nf 1 2 3\n",
                     "beyond the far plane"),
}


def _render(tmp_path, capsys, name, mesh, *extra, config="stereo"):
    out = tmp_path / name
    rc = main(["render", U.config(config), "--out", str(out), "--set", f"scene.mesh={mesh}",
               *U.sets(*SMALL), *extra])
    cap = capsys.readouterr()
    assert rc == 0, cap.err
    stats = json.loads((out / "stats.json").read_text())
    return stats, cap.err


@pytest.mark.parametrize("case", list(CASES))
@pytest.mark.parametrize("config", ["stereo", "mono"])
def test_following_the_camera_advice_draws_the_scene(tmp_path, capsys, case, config):
    text, why = CASES[case]
    mesh = tmp_path / f"{case}.obj"
    mesh.write_text(text)
    stats, err = _render(tmp_path, capsys, "as-given", mesh, config=config)
    assert stats["warnings"], err
    assert all(why in w for w in stats["warnings"]), stats["warnings"]
    advice = re.search(r"--set (camera\.fit=auto)", stats["warnings"][0])
    assert advice, stats["warnings"][0]
    # follow it: nothing else changed
    stats2, err2 = _render(tmp_path, capsys, "advised", mesh, "--set", advice.group(1), config=config)
    assert stats2["warnings"] == [] and "warning" not in err2, err2
    assert stats2["pixels_written"] > 0.02 * 96 * 80 * len(stats2["channels"])
    assert stats["pixels_written"] < stats2["pixels_written"]


def test_near_and_far_given_by_set_stay_pinned(tmp_path):
    """--set camera.near / camera.far are kept under camera.fit = auto (the
    note names them); the file's own are replaced by the fit's."""
    mesh = tmp_path / "far.obj"
    mesh.write_text(CASES["far-and-huge"][0])
    notes: list = []
    cfg = load_config(U.config("stereo"), [f"scene.mesh={mesh}", "camera.fit=auto"], notes)
    assert cfg["camera"]["near"] != 0.1 and cfg["camera"]["far"] > 5000
    notes = []
    cfg = load_config(U.config("stereo"), [f"scene.mesh={mesh}", "camera.fit=auto", "camera.near=0.5",
                                           "stereo.eye_separation=2"], notes)
    assert cfg["camera"]["near"] == 0.5 and cfg["camera"]["far"] > 5000
    assert cfg["stereo"]["eye_separation"] == 2.0
    assert any("camera.near and stereo.eye_separation as --set gives" in n for n in notes), notes
