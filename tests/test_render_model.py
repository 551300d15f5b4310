"""`mannavisa render` is the system model timed as the VISA alone
(mannavisa.system.model.VISA_ALONE, system/alone.py): the same frame as
`mannavisa run`, with MANNA, the network, the setup processors and
compositing taking no time.

* With the default setup (system.setup = manna, decomposition = channels)
  every figure render writes is pinned: stats.json (all but wall times
  and provenance), the images' pixels and trace.json, as recorded with the
  render of its own frame loop (system.driver.FrameDriver) before the
  change (tests/data/render_pins.json).
* It honours system.setup and system.decomposition: its images are
  `run --embedded`'s, its VISAs are the run's units, each drawing the
  run's parameter sets."""
from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest

import runutil as U
from mannavisa import cli
from mannavisa.config import load_config
from mannavisa.system.driver import render
from mannavisa.system.model import TIMINGS, VISA_ALONE, SystemModel
from mannavisa.system.run import run
from network.host.transport import InprocTransport

PINS = Path(__file__).parent / "data" / "render_pins.json"

#: name -> render arguments (config, --frames, --set ...), small displays
PIN_CASES = {
    "default": ["--frames", "3", *U.sets(*U.SMALL, "scene.spin_deg_per_frame=7")],
    "stereo": [U.config("stereo"), "--frames", "2",
               *U.sets(*U.SMALL, "scene.spin_deg_per_frame=5", "system.rm_every_frame=true")],
    "look-around": [U.config("look-around"), "--frames", "2", *U.sets(*U.SMALL)],
    "nine-materials": [U.config("nine-materials"), "--frames", "3", *U.sets(*U.SMALL)],
    "textured": [U.config("textured"), "--frames", "2", *U.sets(*U.SMALL)],
    "lazy": ["--frames", "2", *U.sets(*U.SMALL, "scene.spin_deg_per_frame=7", "visa.rm_lazy=true")],
}

#: stats.json keys that differ from run to run
_VOLATILE = ("wall_time_s", "wall_s", "provenance")


def _strip(x):
    if isinstance(x, dict):
        return {k: _strip(v) for k, v in x.items() if k not in _VOLATILE}
    if isinstance(x, list):
        return [_strip(v) for v in x]
    return x


def figures(out: Path) -> dict:
    """What a render in `out` wrote, less what varies between runs: its
    stats, each image's decoded pixels (hashed) and trace.json (hashed)."""
    st = _strip(json.loads((out / "stats.json").read_text()))
    px = {n: hashlib.sha256(a.tobytes()).hexdigest() for n, a in U.read_pngs(out).items()}
    tr = hashlib.sha256((out / "trace.json").read_bytes()).hexdigest()
    return {"stats": st, "images": px, "trace": tr}


@pytest.mark.parametrize("name", sorted(PIN_CASES))
def test_render_figures_pinned(tmp_path, name):
    want = json.loads(PINS.read_text())[name]
    out = tmp_path / name
    assert cli.main(["render", *PIN_CASES[name], "--out", str(out), "--trace"]) == 0
    got = figures(out)
    assert got["images"] == want["images"]
    for f, (a, b) in enumerate(zip(got["stats"]["per_frame"], want["stats"]["per_frame"])):
        assert a == b, f"frame {f}"
    assert got["stats"] == want["stats"]
    assert got["trace"] == want["trace"]


def test_timing_declared():
    assert set(TIMINGS) == {"system", "visa"} and all(TIMINGS.values())
    with pytest.raises(ValueError):
        SystemModel(load_config(None, list(U.SMALL)), timing="fast")


#: config, --set: the system options render honours
HONOURED = {
    "tiles": ("tiles-4", ()),
    "depth": ("tiles-4", ("system.decomposition=depth",)),
    "stereo": ("stereo", ("scene.spin_deg_per_frame=5",)),
    "dedicated": ("dedicated", ()),
    "stereo-dedicated-tiles": ("stereo", ("system.setup=dedicated", "system.decomposition=tiles",
                                          "system.channels=4")),
}


@pytest.mark.parametrize("case", sorted(HONOURED))
def test_render_is_the_run_visa_alone(tmp_path, case):
    """render's images are run --embedded's, for each view and frame; its
    VISAs are the run's units, each drawing the same parameter sets (and
    so the same pixels generated); no note says an option is ignored."""
    name, sets = HONOURED[case]
    sets = (*U.SMALL, *sets)
    ro, qo = tmp_path / "render", tmp_path / "run"
    assert cli.main(["render", U.config(name), "--out", str(ro), "--frames", "2", *U.sets(*sets)]) == 0
    r = U.run_job(name, qo, *sets, embedded=True, frames=2)
    assert r.returncode == 0, r
    rst, qst = U.load_stats(ro), U.load_stats(qo)
    views = qst["architecture"]["views"]
    rimg, qimg = U.read_pngs(ro), U.read_pngs(qo)
    for f in range(2):
        for v in views:
            mine = f"frame{f:04d}.png" if len(views) == 1 else f"frame{f:04d}-{v}.png"
            assert np.array_equal(rimg[mine], qimg[f"frame{f:04d}-{v}.png"]), (f, v)
    assert rst["channels"] == qst["channels"]
    assert not any("ignored" in n for n in rst["notes"]), rst["notes"]
    for a, b in zip(rst["per_frame"], qst["per_frame"]):
        for u in qst["channels"]:
            for k in ("parameter_sets", "pixels_generated", "scanlines"):
                assert a["channels"][u][k] == b["channels"][u][k], (u, k)
    assert rst["triangles"] == qst["triangles"]


def test_setup_processor_takes_no_time_alone():
    """VISA alone, the dedicated setup processors are not timed: the same
    VISA times as system.setup = manna (a run's differ)."""
    base = [*U.SMALL, "scene.spin_deg_per_frame=5"]
    t = {}
    for setup in ("manna", "dedicated"):
        _, _, per = render(load_config(U.config("stereo"), [*base, f"system.setup={setup}"]), frames=2)
        t[setup] = [[st["visa_time_s"] for st in fr.values()] for fr in per]
    assert t["manna"] == t["dedicated"]


def test_visa_alone_model_frame():
    """The model's own frame under VISA_ALONE: every view's image, one
    result per unit with its running clock."""
    cfg = load_config(U.config("tiles-4"), [*U.SMALL, "system.decomposition=depth"])
    m = SystemModel(cfg, timing=VISA_ALONE, frames=2)
    nodes = m.make_nodes()
    assert sorted(nodes) == [0, 1, 2, 3]        # one untimed node per depth share
    visas = {c: m.make_visa(c) for c in range(len(m.units))}
    ends = {}
    for f in range(2):
        rec, res = m.frame(f, nodes, visas)
        assert set(rec.images) == {"mono"} and rec.images["mono"].shape == (128, 160, 3)
        assert sorted(res) == [0, 1, 2, 3]
        for c, u in res.items():
            a, b, d, e = u.clock_ps
            assert a == ends.get(c, 0) and a <= b <= d <= e      # the clock runs on
            assert e - a == round(u.stats["visa_time_s"] * 1e12) == u.ticks["end"]
            assert d - b == u.ticks["pipeline_drain"]
            ends[c] = e
        assert rec.virtual_time_s == max(u.stats["visa_time_s"] for u in res.values())


def test_phong_with_several_map_sets(tmp_path):
    """Phong with several map sets: the kernel draws each run of one RM
    slot with its lighting registers, and the batch timeline reads the
    gates of every run (before the fix, the last run's alone: an
    IndexError in run, and in render now that it is the same VISA)."""
    cfg = load_config(U.config("nine-materials"), [*U.SMALL, "visa.shading=phong"])
    stats, r = run(cfg, InprocTransport(), frames=1)
    _, images, per = render(cfg, frames=1)
    assert np.array_equal(images["mono"], r.images["mono"]) and images["mono"].any()
    assert per[0]["mono"]["parameter_sets"] == stats["per_frame"][0]["channels"]["mono"]["parameter_sets"]


def test_depth_share_without_a_node_and_lazy_maps():
    """Depth with fewer MANNA nodes than shares: the shares no node feeds
    draw nothing, as in a run, also with lazy maps (computed from no
    triangles); lazy maps give the images full maps give."""
    base = [*U.SMALL, "system.decomposition=depth", "system.manna_nodes=2", "scene.spin_deg_per_frame=5"]
    out = {}
    for lazy in ("false", "true"):
        _, images, per = render(load_config(U.config("tiles-4"), [*base, f"visa.rm_lazy={lazy}"]), frames=2)
        assert [fr["mono.2"]["parameter_sets"] for fr in per] == [0, 0]
        assert all(fr["mono.0"]["parameter_sets"] > 0 for fr in per)
        out[lazy] = images["mono"]
    assert np.array_equal(out["false"], out["true"]) and out["true"].any()
