"""mannavisa.studies (paper, bandwidth): the paper table (every figure measured by running the
models; calibrations held within 5 % of the paper, predictions within their
bands) and the throughput sweep (physics, failed points, CSV columns, chart)."""
from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest

import runutil as U
from mannavisa import cli, study_commands
from mannavisa.studies import bandwidth as BW
from mannavisa.studies import paper as PT
from mannavisa.studies import paper_table as PTT
from mannavisa.cli import main
from mannavisa.config import load_config
from mannavisa.errors import UserError

CONFIGS = Path(__file__).resolve().parents[1] / "configs"
MONO = str(CONFIGS / "mono.toml")
SMALL = ["display.width=160", "display.height=128"]
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


# --- the paper table -----------------------------------------------------------

@pytest.fixture(scope="module")
def paper():
    """All rows, measured once by the same function `study paper` uses
    (~40 s: the two prediction bands take 14 VISA frames and 8 runs)."""
    return {r["name"]: r for r in PTT.paper_rows()}




def test_machine_counts_are_reported(paper):
    """Both readings of sec. 2's machine: the 100-node one has the paper's
    10 clusters and 16 crossbars and 100 nodes; the 160-node one has 160
    computation units, 16 clusters and 22 crossbars, no joining port free."""
    assert paper["100-node reading: cluster crossbars"]["emulator"] == 10
    assert paper["100-node reading: crossbars in all"]["emulator"] == 16
    assert paper["100-node reading: computation units (nodes + VISAs on cluster ports)"]["emulator"] == 100
    assert paper["160-node reading: computation units (nodes + VISAs on cluster ports)"]["emulator"] == 160
    assert paper["160-node reading: cluster crossbars"]["emulator"] == 16
    assert "0 free ports" in paper["160-node reading: crossbars in all"]["note"]


#: the rows with a paper value: the figures the paper states, and their role
CALIBRATIONS = [
    "overall throughput, 8 MANNA nodes -> 1 VISA at 50 MB/s",
    "frame-buffer writes, even/odd interleave, large polygons",
    "Z-filter init per frame, 8-bit FCM, 1280x1024",
    "RM speed-up S = Np/NE, 0.3 M shaded pixels",
    "RM speed-up S = Np/NE, ~4 M shaded pixels",
    "100-node reading: cluster crossbars",
    "100-node reading: computation units per cluster",
    "100-node reading: joining crossbars",
    "160-node reading: computation units (nodes + VISAs on cluster ports)",
    "160-node reading: computation units per cluster",
    "160-node reading: joining crossbars",
]
PREDICTIONS = [
    "VISA maximum, 15-pixel polygons",
    "VISA 15-pixel polygons: more than 2 M (abstract)",
    "VISA pixel rate at the same 15-pixel polygons (abstract)",
    "one node's RM update / frame time (sec. 4: 'in real time')",
]
#: figures that follow from a calibration by arithmetic; the machine's
#: broken words show as a ratio != 1 (100 nodes for 160, 16 clusters for 10)
CONSISTENCY = {
    "parameter sets MANNA transfers per second": None,      # 50 MB/s / 96 B
    "image bus traffic at that write rate": None,              # the 40 M x 4 bytes
    "100-node reading: computation units (nodes + VISAs on cluster ports)": 100 / 160,
    "100-node reading: crossbars in all": 1.0,
    "160-node reading: cluster crossbars": 16 / 10,
    "160-node reading: crossbars in all": 22 / 16,
}
PAPER_ROWS = CALIBRATIONS + PREDICTIONS + list(CONSISTENCY)


@pytest.mark.parametrize("name", CALIBRATIONS)
def test_calibration_rows_within_5_percent(paper, name):
    """A calibration agrees by construction (a constant was set from the
    figure): it must, within 5 %, and it names the constant."""
    r = paper[name]
    assert r["role"] == "calibration" and r["calibrated"]
    assert r["ratio"] == pytest.approx(r["emulator"] / r["paper"])
    assert abs(r["ratio"] - 1.0) <= 0.05, f"{name}: emulator {r['emulator']:.6g} vs paper {r['paper']:.6g}"
    assert "band_lo" not in r


@pytest.mark.parametrize("name", PREDICTIONS)
def test_prediction_rows_have_their_band(paper, name):
    """A prediction is what the model gives (whatever it is): its band (5-95
    % of the joint samples of the priors) holds it and is no point; the
    corner envelope holds the band."""
    r = paper[name]
    assert r["role"] == "prediction" and "calibrated" not in r
    assert r["ratio"] == pytest.approx(r["emulator"] / r["paper"])
    assert r["band_lo"] <= r["emulator"] <= r["band_hi"]
    assert r["band_lo"] < r["band_hi"] and r["samples"] >= 100
    assert r["envelope_lo"] <= r["band_lo"] and r["band_hi"] <= r["envelope_hi"]


@pytest.mark.parametrize("name", list(CONSISTENCY))
def test_consistency_rows_follow_from_a_calibration(paper, name):
    """A consistency check has no band and names the calibration it follows
    from; its ratio is the arithmetic's."""
    r = paper[name]
    assert r["role"] == "consistency" and r["follows"] and "band_lo" not in r
    if name.startswith("parameter sets"):
        assert r["emulator"] == pytest.approx(50e6 / 96)
    elif name.startswith("image bus"):
        fb = paper["frame-buffer writes, even/odd interleave, large polygons"]
        assert r["emulator"] == pytest.approx(fb["emulator"] * 4 / 1e6)
    else:
        assert r["ratio"] == pytest.approx(CONSISTENCY[name])


def test_bounds_carry_their_share(paper):
    """The abstract's 'more than 2 M' and sec. 4's 'in real time' are bounds:
    the share of samples in which they hold, with its Wilson interval."""
    for name in ("VISA 15-pixel polygons: more than 2 M (abstract)",
                 "one node's RM update / frame time (sec. 4: 'in real time')"):
        r = paper[name]
        lo, hi = r["holds_ci"]
        assert 0 <= lo <= r["holds_share"] <= hi <= 1 and r["holds"] == round(r["holds_share"] * r["samples"])
    # the same measurement as the 2.4 M row
    assert (paper["VISA 15-pixel polygons: more than 2 M (abstract)"]["emulator"]
            == paper["VISA maximum, 15-pixel polygons"]["emulator"])


def test_the_predictions_come_out_of_the_models(paper):
    """The 15-pixel figure is the SI/FIFO/PCC model's: its band is wide
    (the unknown constants matter), the SI free gives more, a one-entry
    FIFO less and a deep FIFO more; the link figure is 50 MB/s / 96 B,
    which no assumed constant moves."""
    v = paper["VISA maximum, 15-pixel polygons"]
    assert v["band_hi"] > 1.2 * v["band_lo"]
    free = paper["VISA 15-px polygons, the SI free (si_clocks_per_scanline = 0)"]["emulator"]
    one = paper["VISA 15-px polygons, SI FIFO of 1 span"]["emulator"]
    deep = paper["VISA 15-px polygons, SI FIFO of 256 spans"]["emulator"]
    assert free > deep > v["emulator"] > one


def _names(params):
    return [p.values[0] if hasattr(p, "values") else p for p in params]


def test_every_paper_figure_is_checked(paper):
    """Only figures the paper states carry a paper value (the 2 and 4 VISA
    aggregates are not in the paper)."""
    with_paper = {n for n, r in paper.items() if r["paper"] is not None}
    assert with_paper == set(_names(PAPER_ROWS))
    for n, r in paper.items():
        assert ("role" in r) == (r["paper"] is not None), n
    for c in (2, 4):
        for reading in PT.READINGS:
            assert paper[f"{reading}-node reading -> {c} VISA ({PT.OUTPUTS[c]}) aggregate"]["paper"] is None
    stated = {(v, sec) for v, sec, _ in PT.PAPER_FIGURES.values()}
    for n, r in paper.items():
        if r["paper"] is not None:
            assert (r["paper"], r["paper_source"]) in stated, n


def test_the_paper_column_takes_only_stated_figures():
    """A row names its paper figure from PAPER_FIGURES; a number (like the
    1.04 M for 2 VISA the paper never states) is refused, so are a paper
    row without a role, a calibration that names no constant, a prediction
    without its band and a role on a row without a paper value."""
    r = PTT._row("x", 2.0e6, "visa_max", "polygons/s", role="prediction", band=(1e6, 3e6))
    assert r["paper"] == 2.4e6 and r["paper_source"] == "sec. 2, sec. 7" and r["band_lo"] == 1e6
    for kw in ({"paper": 1.04e6, "role": "prediction", "band": (1, 2)},
               {"paper": 2.4e6, "role": "prediction", "band": (1, 2)},
               {"paper": "visa_2x", "role": "prediction", "band": (1, 2)},
               {"paper": "visa_max"},
               {"paper": "visa_max", "role": "calibration"},
               {"paper": "visa_max", "role": "prediction"},
               {"paper": "visa_max", "role": "prediction", "band": (3, 2)},
               {"paper": None, "role": "prediction", "band": (1, 2)}):
        kw = dict(kw)
        with pytest.raises(ValueError):
            PTT._row("x", 1.0, kw.pop("paper"), "polygons/s", **kw)


def test_paper_figures_are_what_docs_paper_states():
    """Each figure a row compares with is in docs/paper.md, worded as the
    registry says, in a row of that section."""
    lines = (U.ROOT / "docs" / "paper.md").read_text().splitlines()
    for name, (value, sec, words) in PT.PAPER_FIGURES.items():
        hits = [ln for ln in lines if words in ln]
        assert hits, (name, words)
        assert any(part.strip() in ln for ln in hits for part in sec.split(",")), (name, sec)


def test_paper_rows_shape_and_extra_rows(paper):
    for r in paper.values():
        assert set(r) >= {"name", "emulator", "paper", "ratio", "unit"}
        if r["paper"] is None:
            assert r["ratio"] is None
        json.dumps(r, allow_nan=False)
    # the plain A..H sequence costs stall cycles on the 15-pixel workload
    assert paper["15-px sphere extra stall cycles, plain vs even/odd"]["emulator"] > 0
    assert (paper["15-px sphere pixel rate, plain A..H"]["emulator"]
            < paper["15-px sphere pixel rate, even/odd"]["emulator"])
    # preloading the whole z-memory takes 255 x the FCM segment
    assert paper["z-memory preload / FCM init"]["emulator"] == pytest.approx(255, rel=0.01)
    # model only what the scene needs
    for c in (1, 4):
        assert paper[f"100-node reading -> {c} VISA: switches simulated"]["emulator"] < 16
    assert paper["mono run: triangles that never cross a link"]["emulator"] > 0
    # a lazy RM computes fewer entries than the full map, so S grows
    for what in ("0.3 M", "~4 M"):
        ne = paper[f"lazy RM: entries the frame addresses, {what} px"]["emulator"]
        assert 0 < ne < PT.PAPER_RM_ENTRIES
        assert (paper[f"lazy RM: S = Np/NE_addressed, {what} px"]["emulator"]
                > paper[f"RM speed-up S = Np/NE, {what} shaded pixels"]["emulator"])
    # up to four VISA on the paper's machine: each on its own link
    for reading in PT.READINGS:
        agg = [paper[f"{reading}-node reading -> {c} VISA ({PT.OUTPUTS[c]}) aggregate"]["emulator"]
               for c in (1, 2, 4)]
        assert agg[0] < agg[1] < agg[2], reading


def test_format_table_aligned(paper):
    text = PTT.format_table(list(paper.values()))
    lines = text.splitlines()
    assert lines[0].startswith("figure") and set(lines[1]) <= {"-", " "}
    assert any("520 K" in line for line in lines)
    assert any("calibration" in line for line in lines) and any("prediction" in line for line in lines)
    assert "calibrates visa.t_pixel" in text


def test_cli_study_paper_json(monkeypatch, capsys, paper):
    monkeypatch.setattr(study_commands, "paper_rows", lambda progress=False: list(paper.values()))
    assert main(["study", "paper", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert isinstance(rows, list) and len(rows) == len(paper)
    for r in rows:
        assert {"name", "emulator", "paper", "ratio", "unit"} <= set(r)
        if r["paper"] is not None:
            assert r["role"] in ("calibration", "prediction", "consistency")
            assert (r["role"] == "prediction") == ("band_lo" in r and "band_hi" in r)


# --- lazy RM: the kernel's addressed cells against the scalar reference ------------

@pytest.mark.parametrize("sets", [
    [],
    ["scene.mesh=spheres", "camera.eye=[0.3,0.2,2.5]"],
    ["scene.mesh=torus", "camera.eye=[0,1.5,2.5]"],
])
def test_rm_cells_addressed_matches_reference(sets):
    cfg = load_config(None, ["display.width=96", "display.height=80", *sets])
    st, fields, _, _ = PT.render_once(cfg)
    cells, shaded = PT.rm_cells_reference(fields, cfg)
    assert shaded == st["pixels_written"]
    assert PT.lazy_rm_entries(st) == len(cells)
    assert 0 < len(cells) < 180 * 180


# --- sweeps ------------------------------------------------------------------------

def test_parse_sweep():
    assert BW.parse_sweep("system.link_bandwidth=12.5e6, 25e6,50e6") == (
        "system.link_bandwidth", ["12.5e6", "25e6", "50e6"])
    assert BW.parse_sweep("camera.eye=[0,0,3],[0,0,4]") == ("camera.eye", ["[0,0,3]", "[0,0,4]"])
    for bad in ("system.link_bandwidth", "system.link_bandwith=1e6", "system.channels=1,,2", "nokey=1"):
        with pytest.raises(UserError):
            BW.parse_sweep(bad)
    with pytest.raises(UserError):
        BW.sweep_points([("a.b", ["1"])] * 3)


def _read_csv(path):
    with open(path, newline="") as f:
        rd = csv.DictReader(f)
        return rd.fieldnames, list(rd)


def _valid_png(path):
    data = Path(path).read_bytes()
    assert data[:8] == PNG_MAGIC
    from PIL import Image
    with Image.open(path) as im:
        im.verify()
    with Image.open(path) as im:
        assert im.size[0] > 400 and im.size[1] > 300


def test_bandwidth_sweep_monotone_and_outputs(tmp_path):
    bws = ["12.5e6", "25e6", "50e6", "100e6", "400e6"]
    rows = BW.bandwidth_study(MONO, tmp_path, ["system.link_bandwidth=" + ",".join(bws)], SMALL,
                             frames=1, jobs=1)
    assert [r["system.link_bandwidth"] for r in rows] == bws
    assert not any(r["error"] for r in rows)
    y = [r["polygons_per_s"] for r in rows]
    assert all(b >= a for a, b in zip(y, y[1:])), y       # more bandwidth never lowers throughput
    assert rows[0]["bottleneck"] == "link" and rows[-1]["bottleneck"] != "link"
    # the link bound holds everywhere
    for r in rows:
        assert r["polygons_per_s"] <= r["link_bound_polygons_per_s"] * 1.0001
    cols, data = _read_csv(tmp_path / "results.csv")
    assert cols[0] == "system.link_bandwidth"
    assert cols[1:7] == ["polygons_per_s", "bottleneck", "utilization_link", "utilization_visa",
                         "utilization_manna", "utilization_frame_buffer"]
    assert cols[-1] == "error"
    assert cols == BW.csv_columns(["system.link_bandwidth"])
    assert len(data) == len(bws)
    assert float(data[2]["polygons_per_s"]) == pytest.approx(rows[2]["polygons_per_s"])
    _valid_png(tmp_path / "throughput.png")
    assert BW.knee(rows, ["system.link_bandwidth"])


def test_bad_sweep_value_stops_before_any_point(tmp_path, monkeypatch):
    """Every value is checked against the schema first: a bad one is a user
    error naming it, and no point runs."""
    ran = []
    monkeypatch.setattr(BW, "run_points", lambda *a, **k: ran.append(1) or [])
    for sweep, needle in (("system.manna_nodes=0,4,x", "value '0': system.manna_nodes: must be between 1"),
                          ("system.manna_nodes=4,x", "value 'x': system.manna_nodes: expected an integer")):
        with pytest.raises(UserError) as ei:
            BW.bandwidth_study(MONO, tmp_path / "o", [sweep], SMALL, frames=1, jobs=1)
        assert str(ei.value).startswith("--sweep system.manna_nodes=...: " + needle), str(ei.value)
    # a pair of values that cannot go together is named as the pair
    with pytest.raises(UserError) as ei:
        BW.bandwidth_study(MONO, tmp_path / "o", ["system.output=mono,stereo", "system.channels=2"],
                           SMALL, frames=1, jobs=1)
    assert str(ei.value).startswith("--sweep: point system.output=mono, system.channels=2: system.channels:")
    assert not ran and not (tmp_path / "o").exists()
    # through the CLI: exit 2, one line naming the value
    assert cli.main(["study", "bandwidth", MONO, "--out", str(tmp_path / "c"),
                     "--sweep", "system.manna_nodes=0,4,x"]) == 2
    assert not (tmp_path / "c").exists()


def test_failed_point_does_not_stop_the_study(tmp_path, capsys):
    """A point that fails while it runs (a malformed mesh: mono.toml gives
    an eye, so the file is read only when the point runs) keeps its row;
    the others run; the CLI exits 1."""
    good = U.grid_obj(tmp_path / "good.obj", 4)
    bad, line = U.bad_ply(tmp_path / "bad.ply")
    sweep = f"scene.mesh={good},{bad}"
    # through the process pool, as the CLI runs it
    rows = BW.bandwidth_study(MONO, tmp_path / "a", [sweep], SMALL, frames=1, jobs=2)
    by = {Path(r["scene.mesh"]).name: r for r in rows}
    assert by["bad.ply"]["error"] == line
    assert by["good.obj"]["error"] == "" and by["good.obj"]["polygons_per_s"] > 0
    cols, data = _read_csv(tmp_path / "a" / "results.csv")
    assert [Path(d["scene.mesh"]).name for d in data] == ["good.obj", "bad.ply"]
    assert data[1]["error"] == line and data[1]["polygons_per_s"] == ""
    assert data[0]["error"] == "" and float(data[0]["polygons_per_s"]) > 0
    _valid_png(tmp_path / "a" / "throughput.png")
    capsys.readouterr()
    rc = cli.main(["study", "bandwidth", MONO, "--out", str(tmp_path / "b"), "--sweep", sweep,
                   "--set", SMALL[0], "--set", SMALL[1], "--frames", "1", "--jobs", "1"])
    assert rc == 1
    out = capsys.readouterr().out
    assert "2 point(s), 1 failed" in out and line in out


def test_bad_mesh_point_has_the_users_error_line(tmp_path):
    """A point whose mesh does not load reports manna's MeshError as the
    CLI prints it (mannavisa.errors.user_message), not as a traceback name."""
    path, line = U.bad_ply(tmp_path / "bad.ply")
    row = BW.run_point(MONO, SMALL, [("scene.mesh", str(path))], 1)
    assert row["error"] == line, row


def test_two_keys_and_categories(tmp_path):
    rows = BW.bandwidth_study(MONO, tmp_path, ["visa.paramset_layout=default,compact,wide",
                                              "system.rm_every_frame=false,true"], SMALL, frames=2, jobs=1)
    assert len(rows) == 6 and not any(r["error"] for r in rows)
    cols, data = _read_csv(tmp_path / "results.csv")
    assert cols[:2] == ["visa.paramset_layout", "system.rm_every_frame"]
    assert {d["parameter_set_bytes"] for d in data} == {"72", "96", "128"}
    # recomputing the map every frame costs MANNA time and link traffic
    by = {(r["visa.paramset_layout"], r["system.rm_every_frame"]): r for r in rows}
    assert by[("default", "true")]["polygons_per_s"] < by[("default", "false")]["polygons_per_s"]
    _valid_png(tmp_path / "throughput.png")


def test_cli_study_bandwidth(tmp_path, capsys):
    out = tmp_path / "bw"
    rc = main(["study", "bandwidth", MONO, "--out", str(out), "--sweep", "system.topology=single,clustered",
               "--set", SMALL[0], "--set", SMALL[1], "--frames", "1", "--jobs", "1"])
    assert rc == 0
    text = capsys.readouterr().out
    assert "single" in text and "clustered" in text
    assert (out / "results.csv").exists()
    _valid_png(out / "throughput.png")
    # a second study into the same directory needs --force
    assert main(["study", "bandwidth", MONO, "--out", str(out), "--sweep", "system.topology=single",
                 "--set", SMALL[0], "--set", SMALL[1], "--frames", "1", "--jobs", "1"]) == 2
    # a bad sweep key is a user error before anything runs
    assert main(["study", "bandwidth", MONO, "--out", str(tmp_path / "x"),
                 "--sweep", "system.nokey=1,2"]) == 2


@pytest.mark.slow
def test_mono_bandwidth_knee_full_size(tmp_path):
    """The issue's sweep: 12.5..400 MB/s on configs/mono.toml at 1280x1024."""
    rows = BW.bandwidth_study(MONO, tmp_path, ["system.link_bandwidth=12.5e6,25e6,50e6,100e6,200e6,400e6"],
                             frames=1, jobs=2)
    b = [r["bottleneck"] for r in rows]
    assert b[:3] == ["link"] * 3 and all(x != "link" for x in b[3:])
    assert rows[2]["polygons_per_s"] == pytest.approx(PT.PAPER_POLYGONS_PER_S, rel=0.05)
    assert all(math.isfinite(r["polygons_per_s"]) for r in rows)
    assert np.all(np.diff([r["polygons_per_s"] for r in rows]) >= 0)


# --- charts that tell the truth ----------------------------------------------------

def _row(k1, v, pps, bott, topo="single", nch=1, **extra):
    return {k1: v, "polygons_per_s": pps, "frames_per_s": pps / 5000, "bottleneck": bott,
            "link_bound_polygons_per_s": nch * 50e6 / 96, "channels": nch, "topology": topo, "error": "",
            **extra}


def test_knees_and_topology_changes_for_any_key():
    from mannavisa.studies import charts as CH
    k = "system.manna_nodes"
    rows = [_row(k, "4", 4e5, "manna"), _row(k, "8", 8e5, "manna"), _row(k, "14", 1e6, "link"),
            _row(k, "16", 1e6, "link", "clustered")]
    assert [(a[k], b[k]) for _, a, b in CH.knees(rows, [k])] == [("8", "14")]
    assert [(a[k], b[k]) for _, a, b in CH.topology_changes(rows, [k])] == [("14", "16")]
    lines = BW.knee(rows, [k])
    assert lines[0].startswith("knee: the bottleneck moves from manna to link between system.manna_nodes=8")
    assert lines[1].startswith("network: the runs switch from single to clustered crossbars between "
                               "system.manna_nodes=14 and system.manna_nodes=16")


def test_readable_values_and_a_subtitle_without_the_swept_key():
    from mannavisa.studies import charts as CH
    assert CH.fmt_value("system.link_bandwidth", "50e6") == "50 MB/s"
    assert CH.fmt_value("system.link_latency", "1e-6") == "1 \u00b5s"
    assert CH.fmt_value("visa.t_fb_write", "25e-9") == "25 ns"
    assert CH.fmt_value("system.output", "stereo") == "stereo"
    base = load_config(MONO)
    sub = CH._describe_base(base, MONO, ["system.manna_nodes"])
    assert "MANNA nodes" not in sub and "50 MB/s" in sub
    sub = CH._describe_base(base, MONO, ["system.link_bandwidth"])
    assert "8 MANNA nodes" in sub and "MB/s" not in sub


def test_limits_are_drawn_per_channel_count(tmp_path, monkeypatch):
    """The VISA maximum and the paper's 520 K mark scale with the channels
    of the points (y is their total), for one count and for several."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from mannavisa.studies import charts as CH
    k = "system.link_bandwidth"
    seen = {}
    real_close = plt.close

    def keep(fig):              # read the figure's artists before it is closed
        ax = fig.axes[0]
        seen["hlines"] = sorted({round(l.get_ydata()[0]) for l in ax.get_lines()
                                 if len(set(l.get_ydata())) == 1 and l.get_linestyle() in ("--", "-.")})
        seen["stars"] = sorted(round(float(y)) for c in ax.collections for y in c.get_offsets()[:, 1]
                               if c.get_sizes()[0] > 300)
        seen["steps"] = [list(l.get_ydata()) for l in ax.get_lines() if l.get_drawstyle() == "steps-mid"]
        seen["legend"] = [t.get_text() for leg in fig.legends for t in leg.get_texts()]
        real_close(fig)
    monkeypatch.setattr(plt, "close", keep)
    stereo = load_config(U.config("stereo"))
    rows = [_row(k, v, p, "link", nch=2) for v, p in (("25e6", 5e5), ("50e6", 1e6), ("100e6", 1.5e6))]
    CH.plot_sweep(tmp_path / "a.png", [k], rows, stereo, U.config("stereo"))
    assert seen["hlines"] == [round(2 * 2.4e6)] and seen["stars"] == [round(2 * 520e3)]
    assert any("\u00d7 2 VISA = 4.8 M" in t for t in seen["legend"])
    assert any("\u00d7 2 links = 1.04 M" in t for t in seen["legend"])
    # two series of different channel counts: a limit line and a mark each
    rows = [_row(k, v, p * n, "link", nch=n, **{"system.output": o})
            for o, n in (("mono", 1), ("stereo", 2)) for v, p in (("25e6", 2.5e5), ("50e6", 5e5))]
    CH.plot_sweep(tmp_path / "b.png", [k, "system.output"], rows, stereo, U.config("stereo"))
    assert sorted(s[0] for s in seen["steps"]) == [2.4e6, 4.8e6]
    assert seen["stars"] == [round(520e3), round(1040e3)]
    assert "mono" in seen["legend"] and "stereo" in seen["legend"]
    _valid_png(tmp_path / "b.png")


def test_each_reading_says_what_it_honours_and_breaks():
    """configs/manna-paper-100.toml and -160.toml and docs/models.md say
    which of the paper's words each reading honours and which it breaks."""
    models = (U.ROOT / "docs" / "models.md").read_text()
    for n in ("100", "160"):
        text = (U.ROOT / "configs" / f"manna-paper-{n}.toml").read_text()
        assert "Honours" in text and "breaks" in text
        at = models.index(f"`configs/manna-paper-{n}.toml`")
        assert "honours" in models[at:at + 600] and "breaks" in models[at:at + 600]
