"""What the report says, checked against the run (issue 26): the
headline's gain is what a run at the suggested value gives; legends list
what the run has; the keys that differ from the defaults come first; a
table of the links where they are too many to label; each MANNA node's
load with the reason for an imbalance (the showroom's reflectance maps);
an empty run names no resource as busy and gives no frames/s (report and
summary); the dedicated setup's label says what it counts."""
from __future__ import annotations

import html
import json
import re

import pytest

import runutil as U
from mannavisa import cli
from mannavisa.report import (GAIN_FRAMES, LABEL_MAX, RunDir, build_html, chart_keys, changed_keys,
                              links_table, manna_load, measure_gain)


def _run(tmp_path, name, config, *sets, frames=2):
    out = tmp_path / name
    assert cli.main(["run", U.config(config), "--out", str(out), "--frames", str(frames), "--embedded",
                     *U.sets(*U.SMALL, *sets)]) == 0
    return out


@pytest.fixture(scope="module")
def stereo(tmp_path_factory):
    return _run(tmp_path_factory.mktemp("rc"), "stereo", "stereo", "scene.spin_deg_per_frame=7")


def test_headline_gain_is_what_a_run_at_the_suggested_value_gives(stereo, tmp_path, capsys):
    rd = RunDir(stereo)
    g = measure_gain(rd)
    assert rd.stats["bottleneck"] == "link" and g["key"] == "system.link_bandwidth"
    assert g["new"] == 2 * g["now"] and g["frames"] == min(rd.frames, GAIN_FRAMES) == 2
    # the timing-only run at the config as run is the run's own figure
    assert g["base_fps"] == pytest.approx(rd.stats["frames_per_s"], rel=1e-12)
    # ... and at the suggested value that of a real run with it
    other = _run(tmp_path, "2x", "stereo", "scene.spin_deg_per_frame=7", f"system.link_bandwidth={g['new']!r}")
    capsys.readouterr()
    assert g["new_fps"] == pytest.approx(json.loads((other / "stats.json").read_text())["frames_per_s"], rel=1e-12)
    assert g["new_fps"] > g["base_fps"]
    page = html.unescape(build_html(rd))
    head = re.search(r'id="bottleneck">(.*?)</p>', page, re.S).group(1)
    assert (f"2x link bandwidth (system.link_bandwidth 50 MB/s -> 100 MB/s): {g['base_fps']:.1f} -> "
            f"{g['new_fps']:.1f} frames/s") in head


def test_legends_and_changed_keys(stereo):
    rd = RunDir(stereo)
    keys = chart_keys(rd.stats)
    assert "setup" not in keys and "compositing" not in keys and "link" in keys
    for k in keys:
        assert any(fr["time_by_resource_s"][k] for fr in rd.stats["per_frame"])
    changed = dict((k, v) for k, v, _ in changed_keys(rd.cfg))
    assert changed["system.output"] == "stereo" and changed["display.width"] == 160
    assert "visa.shading" not in changed            # at its default
    page = build_html(rd)
    assert page.index("Keys that differ from the defaults") < page.index("[scene]")
    assert page.index("system.output") < page.index("[scene]")


def test_links_table_where_too_many_to_label():
    few = {"links": [{"name": f"a{i}->b", "bytes": 1, "utilization": 0.1} for i in range(LABEL_MAX - 1)]}
    assert links_table(few) == ""
    many = {"links": [{"name": f"a{i}->b", "bytes": 10 + i, "utilization": i / 100} for i in range(LABEL_MAX)]
            + [{"name": "idle->b", "bytes": 0, "utilization": 0.0}]}
    t = links_table(many)
    rows = re.findall(r"<tr>(.*?)</tr>", t)
    assert len(rows) == LABEL_MAX + 1                 # header + every link with traffic
    assert f"a{LABEL_MAX - 1}-&gt;b" in rows[1] and "idle" not in t      # busiest first


def test_showroom_manna_load_names_the_reflectance_maps(tmp_path, capsys):
    """The issue's showroom: nodes 0-6 ~84 %, 7-13 ~28 %.  The triangles
    are dealt evenly; nodes 0-6 compute the frame's 7 distinct maps."""
    out = _run(tmp_path, "show", "showroom", frames=3)
    capsys.readouterr()
    rd = RunDir(out)
    rows, why = manna_load(rd)
    hi = [x for x in rows if x["node"] <= 6]
    lo = [x for x in rows if x["node"] >= 7]
    assert min(x["busy"] for x in hi) > max(x["busy"] for x in lo) + 0.1
    assert all(x["rm"] > 0 for x in hi) and all(x["rm"] == 0 for x in lo)
    assert "reflectance maps" in why and "nodes 0-6 compute them" in why and "nodes 7-13 compute none" in why
    # without the maps the loads are even: busy minus the maps' share
    rest = [x["busy"] - x["rm"] for x in rows]
    assert max(rest) - min(rest) < 0.05, rest
    assert html.escape(why) in build_html(rd)


def test_empty_run_names_nothing_busy(tmp_path, capsys):
    mesh = tmp_path / "behind.obj"
    mesh.write_text("v -1 -1 10\nv 1 -1 10\nv 0 1 10\nf 1 2 3\n")      # behind the eye
    out = _run(tmp_path, "empty", "stereo", f"scene.mesh={mesh}", frames=1)
    summary = capsys.readouterr().out
    assert "frames/s" not in summary and "utilisation" not in summary and "busiest links" not in summary
    assert "bottleneck      none" in summary
    page = html.unescape(build_html(RunDir(out)))
    assert "frames/s</td><td>- (nothing rendered)" in page
    assert "no resource did work" in page and "Nothing limits this run" in page


def test_dedicated_label_says_link_bytes_per_triangle(tmp_path, capsys):
    _run(tmp_path, "ded", "dedicated", frames=1)
    out = capsys.readouterr().out
    st = json.loads((tmp_path / "ded" / "stats.json").read_text())
    per = st["architecture"]["link_bytes_per_triangle"]
    assert f"link bytes/triangle  {per:.1f}" in out and "parameter set " not in out
