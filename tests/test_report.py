"""mannavisa report DIR: a self-contained DIR/report.html (checked in
headless Chromium: it loads without console errors, fetches nothing but
itself, and shows the images), and one line with exit 2 for a directory
that holds no run or half of one."""
from __future__ import annotations

import base64
import html
import json
import re
import shutil

import pytest

import runutil as U
from chromium import find_chromium, inspect_page
from mannavisa import cli
from mannavisa.config import load_config
from mannavisa.errors import UserError
from mannavisa.report import bottleneck_sentence, topology_svg
from mannavisa.rundir import prepare_out
from network.model.topology import Topology

PNG = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def stereo_report(tmp_path_factory):
    out = tmp_path_factory.mktemp("report") / "stereo"
    r = U.run_job("stereo", out, *U.SMALL, "scene.spin_deg_per_frame=7", frames=2, embedded=True, here=True)
    assert r.returncode == 0, r
    r = U.run_here(["report", str(out)])
    assert r.returncode == 0, r
    assert r.stdout.strip() == f"-> {out / 'report.html'}"
    return out


def test_report_is_self_contained(stereo_report):
    page = (stereo_report / "report.html").read_text()
    assert "<script" not in page and "<link" not in page
    refs = re.findall(r'(?:src|href)="([^"]*)"', page)
    assert refs and all(r.startswith("data:image/png;base64,") for r in refs), refs[:3]
    for r in refs:
        assert base64.b64decode(r.split(",", 1)[1]).startswith(PNG)
    # the last frame's images, byte for byte: both eyes and the anaglyph
    for name in ("left", "right", "anaglyph"):
        data = (stereo_report / f"frame0001-{name}.png").read_bytes()
        assert base64.b64encode(data).decode() in page
    st = U.load_stats(stereo_report)
    assert html.escape(bottleneck_sentence(st, load_config(str(stereo_report / "config.toml")))) in page
    assert "system.link_bandwidth" in page and st["bottleneck"] == "link"
    assert page.count("<svg") == 2                      # the legend and the topology
    assert (stereo_report / "config.toml").read_text().splitlines()[1] in page


@pytest.mark.slow          # headless Chromium's start-up: the default run checks the page's text
def test_report_opens_in_chromium(stereo_report):
    exe, why = find_chromium()
    if exe is None:
        pytest.skip(why)
    r = inspect_page(exe, (stereo_report / "report.html").as_uri())
    assert r["errors"] == []
    fetched = [u for u in r["requests"] if not u.startswith("data:")]
    assert fetched == [(stereo_report / "report.html").as_uri()], fetched
    imgs = r["images"]
    assert len(imgs) == 5                               # 2 eyes, anaglyph, 2 charts
    assert all(done and w > 0 and h > 0 for done, w, h, _ in imgs), imgs
    assert [(w, h) for _, w, h, _ in imgs[:3]] == [(160, 128)] * 3
    assert [a for *_, a in imgs[:3]] == ["left, frame 1", "right, frame 1", "anaglyph, frame 1"]
    assert r["svgs"] == 2
    assert "The links limit this run" in r["text"] and "system.link_bandwidth" in r["text"]
    # the stereo pair side by side, each half the row; the anaglyph below them
    (lx, ly, lw, lh), (rx, ry, rw, rh), (ax, ay, aw, ah) = r["rects"][:3]
    assert ly == ry and rx >= lx + lw and lw == rw and lw > 0
    assert ay >= ly + lh and ax == lx
    assert "2x link bandwidth" in r["text"] and "MANNA load per node" in r["text"]


def test_topology_draws_every_crossbar_and_link():
    topo = Topology.build("clustered", 160, 4)
    links = topo.links()
    stats = {"manna": [{"node": k, "busy": 0.5} for k in range(160)],
             "visa": [{"channel": f"ch{c}", "busy": 0.2, "fb_stall": 0.0} for c in range(4)],
             "links": [{"name": n, "bytes": 1, "utilization": (i % 11) / 10} for i, n in enumerate(links)]}
    cfg = load_config(None, ["system.topology=clustered"])
    svg = topology_svg(stats, cfg)
    assert svg.count("<rect") == len(topo.switches)
    assert svg.count("<circle") == 164
    assert svg.count("<line") == len(links)
    for n in links[:20]:
        assert f"<title>{n.replace('>', '&gt;')}:" in svg


@pytest.mark.parametrize("bott,key", [("link", "system.link_bandwidth"), ("manna", "system.manna_nodes"),
                                      ("visa", "visa.t_pixel"), ("frame-buffer", "visa.bank_fifo")])
def test_bottleneck_sentence_names_the_key(bott, key):
    st = {"bottleneck": bott, "links": [{"name": "xbar0->visa0", "utilization": 0.97}],
          "manna": [{"node": 3, "busy": 0.9}], "visa": [{"channel": "mono", "busy": 0.8, "fb_stall": 0.6}]}
    s = bottleneck_sentence(st, load_config(None, []))
    assert key in s and s.count(".") >= 1 and "\n" not in s
    assert "camera.fit" in bottleneck_sentence({**st, "bottleneck": "none"}, load_config(None, []))


# ---------------------------------------------------------------- bad input
@pytest.fixture(scope="module")
def mono_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("report") / "mono"
    r = U.run_job("mono", out, *U.SMALL, "scene.spin_deg_per_frame=7", frames=2, embedded=True, here=True)
    assert r.returncode == 0, r
    return out


def _damaged(mono_run, tmp_path, how):
    d = tmp_path / "d"
    shutil.copytree(mono_run, d)
    if how == "no stats":
        (d / "stats.json").unlink()
    elif how == "no config":
        (d / "config.toml").unlink()
    elif how == "image missing":
        (d / "frame0001-mono.png").unlink()
    elif how == "temporary":
        (d / ".frame0001-mono.png.x1y2.tmp").write_bytes(b"")
    elif how == "bad json":
        (d / "stats.json").write_text('{"frames": 2, ')
    elif how == "not a run":
        (d / "stats.json").write_text(json.dumps({"frames": 2}))
    elif how == "frames":
        st = json.loads((d / "stats.json").read_text())
        st["frames"] = 3
        (d / "stats.json").write_text(json.dumps(st))
    return d


@pytest.mark.parametrize("how,needle", [
    ("no stats", "half-written run: no stats.json"), ("no config", "half-written run: no config.toml"),
    ("image missing", "half-written run: frame0001-mono.png missing"),
    ("temporary", "half-written run: .frame0001-mono.png.x1y2.tmp"),
    ("bad json", "stats.json: not valid JSON"), ("not a run", "stats.json: not the statistics of a run"),
    ("frames", "stats.json: frames does not match")])
def test_report_on_a_half_written_run(mono_run, tmp_path, capsys, how, needle):
    d = _damaged(mono_run, tmp_path, how)
    rc = cli.main(["report", str(d)])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and needle in err and str(d) in err, err
    assert not (d / "report.html").exists()


def test_report_on_no_run(tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    for d, needle in ((tmp_path / "empty", "holds no run"), (tmp_path / "nowhere", "no such directory")):
        rc = cli.main(["report", str(d)])
        err = capsys.readouterr().err
        assert rc == 2 and err.count("\n") == 1 and needle in err and str(d) in err, err


def test_report_on_a_render_directory(tmp_path, capsys):
    out = tmp_path / "r"
    assert cli.main(["render", U.config("mono"), "--out", str(out), *U.sets(*U.SMALL)]) == 0
    capsys.readouterr()
    rc = cli.main(["report", str(out)])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and "mannavisa render" in err, err


def test_force_clears_an_earlier_report(tmp_path, capsys):
    """A report belongs to its run: --force on the directory removes it."""
    d = tmp_path / "d"
    d.mkdir()
    (d / "report.html").write_text("<html></html>")
    with pytest.raises(UserError):
        prepare_out(d)
    prepare_out(d, force=True)
    assert not (d / "report.html").exists()
