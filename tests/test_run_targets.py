"""The issue's performance targets for the distributed emulation, and the
shape of its outputs (stats.json keys, per-channel image files).

Targets (paper sec. 2; docs/models.md):

* default mono (8 MANNA nodes, 1 VISA, 50 MB/s links) on a scene of small
  triangles is link-bound: the busiest link (into the VISA) is >= 95 %
  busy and polygons/s is within 5 % of link_bandwidth / parameter_set_bytes
  (50e6 / 96 = 520.8 K/s);
* ten times the link bandwidth moves the bottleneck to VISA or MANNA and
  raises polygons/s by more than 1.5x;
* stereo: each eye's VISA has its own link carrying its own channel, both
  busy, so the pair carries about twice the polygons/s of mono;
* look-around (4 channels) carries more polygons/s in total than mono on
  the same scene;
* the 160-node machine runs and reports its saturated links.

The default tests use the in-process API (or --embedded) at 320x256 with
triangles of a few pixels; the full-size versions are marked slow.
Scenes: the shipped built-in ones, plus generated ones (runutil.grid_obj,
arc_obj) whose triangles all face the camera, i.e. scenes where MANNA has
the headroom the targets presume.
"""
from __future__ import annotations

import functools
import json

import numpy as np
import pytest

import runutil as U

LINK_RATE = 50e6 / 96          # parameter sets per second one link carries
FAST = ("display.width=320", "display.height=256")


@pytest.fixture(scope="module")
def scenes(tmp_path_factory):
    d = tmp_path_factory.mktemp("scenes")
    return {
        # the shipped sphere at 3-pixel triangles: ~12 K parameter sets
        "sphere": ("scene.polygon_pixels=3",),
        # 7,200 front-facing triangles of ~6 pixels, faces shuffled over nodes
        "grid": (f"scene.mesh={U.grid_obj(d / 'grid.obj', 60)}",),
        # a 210-degree inside-out cylinder arc around the look-around eye
        "arc": (f"scene.mesh={U.arc_obj(d / 'arc.obj', 200, 40)}",),
    }


@functools.lru_cache(maxsize=None)
def _run(conf: str, *overrides: str, frames: int = 1) -> dict:
    from mannavisa.config import load_config
    from mannavisa.system.run import run
    from network.host.transport import InprocTransport
    cfg = load_config(U.config(conf), list(overrides))
    stats, _ = run(cfg, InprocTransport(), frames=frames)
    return json.loads(json.dumps(stats))


def _summary(st: dict) -> str:
    top = sorted(st["links"], key=lambda l: -l["utilization"])[:3]
    util = ", ".join("%s %.3f" % kv for kv in st["utilization"].items() if kv[1] is not None)
    busy = ", ".join("%s %.3f" % (l["name"], l["utilization"]) for l in top)
    return (f"{st['polygons_per_s'] / 1e3:.1f} K polygons/s, bottleneck {st['bottleneck']}, "
            f"utilisation {util}; busiest links {busy}")


# ------------------------------------------------------------------- mono
def check_link_bound(st):
    busiest = U.max_link(st)
    assert st["bottleneck"] == "link", _summary(st)
    assert busiest["name"] == "xbar0->visa0", _summary(st)
    assert busiest["utilization"] >= 0.95, _summary(st)
    assert abs(st["polygons_per_s"] / LINK_RATE - 1) <= 0.05, _summary(st)
    assert st["parameter_set_bytes"] == 96


@pytest.mark.parametrize("scene", ["sphere", "grid"])
def test_mono_link_bound(scenes, scene):
    st = _run("mono", *FAST, *scenes[scene])
    print(scene, _summary(st))
    assert st["parameter_sets"] >= 5000
    check_link_bound(st)


@pytest.mark.parametrize("scene", ["sphere", "grid"])
def test_tenfold_link_bandwidth(scenes, scene):
    base = _run("mono", *FAST, *scenes[scene])
    fast = _run("mono", *FAST, *scenes[scene], "system.link_bandwidth=5e8")
    print(scene, "50 MB/s:", _summary(base), "| 500 MB/s:", _summary(fast))
    assert fast["bottleneck"] in ("visa", "manna"), _summary(fast)
    assert U.max_link(fast)["utilization"] < 0.5
    assert fast["polygons_per_s"] > 1.5 * base["polygons_per_s"], (
        f"{scene}: x{fast['polygons_per_s'] / base['polygons_per_s']:.2f} "
        f"({base['polygons_per_s'] / 1e3:.1f} K -> {fast['polygons_per_s'] / 1e3:.1f} K polygons/s); "
        + _summary(fast))


# ----------------------------------------------------------------- stereo
@pytest.mark.parametrize("scene", ["sphere", "grid"])
def test_stereo_each_eye_on_its_own_link(scenes, scene):
    mono = _run("mono", *FAST, *scenes[scene])
    st = _run("stereo", *FAST, *scenes[scene])
    print(scene, "mono:", _summary(mono), "| stereo:", _summary(st))
    chans = st["per_frame"][0]["channels"]
    for c, name in enumerate(("left", "right")):
        into = U.link(st, f"xbar0->visa{c}")
        # the link into VISA c carries exactly channel c's parameter sets
        assert into["bytes"] == chans[name]["parameter_sets"] * 96
        assert into["utilization"] >= 0.9, _summary(st)
        assert U.link(st, f"visa{c}->xbar0")["bytes"] == 0
    assert st["bottleneck"] == "link", _summary(st)
    r = st["polygons_per_s"] / mono["polygons_per_s"]
    assert 1.8 <= r <= 2.1, f"stereo/mono polygons/s = {r:.2f}"


# ------------------------------------------------------------ look-around
def _la_and_mono(scene_sets, mono_nodes):
    la = _run("look-around", *FAST, *scene_sets)
    mono = _run("look-around", *FAST, *scene_sets, "system.output=mono", "system.channels=1",
                f"system.manna_nodes={mono_nodes}")
    return la, mono


@pytest.mark.parametrize("scene,mono_nodes", [
    ("shipped", 8),      # look-around.toml's own scene; mono on the default mono machine
    ("arc", 8),
    ("arc", 12),         # the same 12-node machine driving one VISA
])
def test_look_around_carries_more_than_mono(scenes, scene, mono_nodes):
    sets = ("scene.polygon_pixels=4",) if scene == "shipped" else scenes[scene]
    la, mono = _la_and_mono(sets, mono_nodes)
    print(scene, f"mono ({mono_nodes} nodes):", _summary(mono), "| look-around:", _summary(la))
    chans = la["per_frame"][0]["channels"]
    assert sorted(chans) == ["ch0", "ch1", "ch2", "ch3"]
    for c in range(4):
        assert U.link_into(la, f"visa{c}")["bytes"] == chans[f"ch{c}"]["parameter_sets"] * 96
        if scene == "arc":
            assert chans[f"ch{c}"]["parameter_sets"] > 0
    assert la["polygons_per_s"] > mono["polygons_per_s"], (
        f"look-around {la['polygons_per_s'] / 1e3:.1f} K <= mono {mono['polygons_per_s'] / 1e3:.1f} K")


def test_look_around_shipped_scene_fills_every_channel():
    """configs/look-around.toml: the viewer inside a torus, whose inner wall
    spans the four adjacent frusta: every channel must get parameter sets."""
    st = _run("look-around", *FAST)
    got = {k: v["parameter_sets"] for k, v in st["per_frame"][0]["channels"].items()}
    assert all(n > 0 for n in got.values()), f"parameter sets per channel: {got}"


# ----------------------------------- manna-paper-160 (was manna-160)
def test_manna160_reports_saturated_links(tmp_path):
    out = tmp_path / "out"
    res = U.run_job("manna-paper-160", out, *FAST, embedded=True, here=True)
    assert res.returncode == 0, res
    st = U.load_stats(out)
    print(_summary(st))
    from network.model.topology import Topology
    topo = Topology.build("clustered", 156, 4, grow=False, visa_ports="cluster")
    assert [l["name"] for l in st["links"]] == topo.links()
    sat = [l for l in st["links"] if l["utilization"] >= 0.9]
    assert sat, _summary(st)
    assert all(l["name"].split("->")[1].startswith("visa") for l in sat), sat
    assert st["bottleneck"] == "link"
    assert st["switches"]["total"] == len(topo.switches)
    # the CLI's table names the busiest (saturated) links
    row = next(ln for ln in res.stdout.splitlines() if "busiest links" in ln)
    for l in sat:
        assert l["name"] in row, row


# ------------------------------------------------------ stats.json, files
MODES = {
    "mono": (["frame0000-mono.png"], 1),
    "stereo": (["frame0000-anaglyph.png", "frame0000-left.png", "frame0000-right.png"], 2),
    "look-around": (["frame0000-ch0.png", "frame0000-ch1.png", "frame0000-ch2.png",
                     "frame0000-ch3.png", "frame0000-panorama.png"], 4),
}


@pytest.mark.parametrize("mode", sorted(MODES))
def test_stats_json_and_files(tmp_path, mode):
    files, n_chan = MODES[mode]
    out = tmp_path / "out"
    res = U.run_job(mode, out, *U.SMALL, embedded=True, here=True)
    assert res.returncode == 0, res
    st = U.load_stats(out)
    for key in ("virtual_time_s", "polygons_per_s", "parameter_set_bytes", "links", "visa",
                "manna", "bottleneck", "wire_bytes"):
        assert key in st, f"stats.json lacks {key!r}"
    assert isinstance(st["virtual_time_s"], list) and len(st["virtual_time_s"]) == 1
    assert all(isinstance(t, float) and t > 0 for t in st["virtual_time_s"])
    assert isinstance(st["polygons_per_s"], float) and st["polygons_per_s"] > 0
    assert st["parameter_set_bytes"] == 96
    assert st["bottleneck"] in ("link", "visa", "manna", "frame-buffer")
    assert isinstance(st["wire_bytes"], int) and st["wire_bytes"] > st["parameter_sets"] * 96
    # every link of the topology, each node's own link in both directions
    from mannavisa.config import load_config
    from network.model.topology import Topology
    cfg = load_config(U.config(mode), list(U.SMALL))
    n = int(cfg["system"]["manna_nodes"])
    topo = Topology.build(cfg["system"]["topology"], n, n_chan)
    names = [l["name"] for l in st["links"]]
    assert names == topo.links()
    for k in range(n):
        assert U.link_out_of(st, f"manna{k}")["name"] in names
        assert U.link_into(st, f"manna{k}")["name"] in names
    for l in st["links"]:
        assert set(l) >= {"name", "bytes", "utilization"}
        assert isinstance(l["bytes"], int) and l["bytes"] >= 0
        assert 0.0 <= l["utilization"] <= 1.0
    assert sum(U.link_out_of(st, f"manna{k}")["bytes"] for k in range(n)) == \
        sum(U.link_into(st, f"visa{c}")["bytes"] for c in range(n_chan))
    assert len(st["visa"]) == n_chan and len(st["manna"]) == n
    for v in st["visa"] + st["manna"]:
        assert 0.0 <= v["busy"] <= 1.0
    assert [v["channel"] for v in st["visa"]] == list(st["per_frame"][0]["channels"])
    # image files: exactly the per-channel ones (plus anaglyph / panorama)
    imgs = U.read_pngs(out)
    assert sorted(imgs) == files
    h, w = 128, 160
    if mode == "stereo":
        l, r, a = imgs["frame0000-left.png"], imgs["frame0000-right.png"], imgs["frame0000-anaglyph.png"]
        assert np.array_equal(a[..., 0], l[..., 0]) and np.array_equal(a[..., 1:], r[..., 1:])
    elif mode == "look-around":
        pan = imgs["frame0000-panorama.png"]
        assert pan.shape == (h, 4 * w, 3)
        assert np.array_equal(pan, np.concatenate([imgs[f"frame0000-ch{c}.png"] for c in range(4)], 1))
    for name, im in imgs.items():
        if "panorama" not in name:
            assert im.shape == (h, w, 3)
    assert (out / "config.toml").exists()


# --------------------------------------------------------------- full size
@pytest.mark.slow
def test_full_size_targets():
    """1280x1024, >= 100 K visible triangles of 5 pixels: mono link-bound,
    stereo twice mono, tenfold bandwidth > 1.5x."""
    mono = _run("mono", "scene.polygon_pixels=5")
    assert mono["parameter_sets"] >= 100_000
    check_link_bound(mono)
    st = _run("stereo", "scene.polygon_pixels=5")
    assert 1.8 <= st["polygons_per_s"] / mono["polygons_per_s"] <= 2.1, _summary(st)
    assert min(U.link(st, f"xbar0->visa{c}")["utilization"] for c in range(2)) >= 0.95
    fast = _run("mono", "scene.polygon_pixels=5", "system.link_bandwidth=5e8")
    assert fast["bottleneck"] in ("visa", "manna")
    assert fast["polygons_per_s"] > 1.5 * mono["polygons_per_s"], _summary(fast)


@pytest.mark.slow
def test_full_size_manna160():
    st = _run("manna-paper-160")
    print(_summary(st))
    assert st["bottleneck"] == "link"
    assert [l for l in st["links"] if l["utilization"] >= 0.9]
