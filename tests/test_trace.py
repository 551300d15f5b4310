"""--trace: DIR/trace.json in the Chrome Trace Event format, held to the
format's rules and to the models' own figures (stats.json), the same
bytes for any process count; --trace-frames; the intervals the models
expose for it (network grants, the VISA kernel's gate times)."""
from __future__ import annotations

import json
from decimal import Decimal
from pathlib import Path

import numpy as np
import pytest

import runutil as U
from mannavisa import cli
from mannavisa.config import load_config
from mannavisa.system.run import run
from mannavisa.system.trace import Trace, parse_frames
from mannavisa.errors import UserError
from network.host.transport import InprocTransport
from network.model.links import NetworkModel
from network.model.topology import Topology
from visa.node import TL_FCM_INIT, TL_RM_LOAD, TL_TRIANGLES, TL_WAIT
from simtime import S_PER_TICK as PS

needs_mpiexec = pytest.mark.skipif(not U.mpiexec().exists(), reason="bundled mpiexec not installed")

STEREO = (*U.MEDIUM, "scene.spin_deg_per_frame=7", "system.rm_every_frame=true")
FRAMES = 3
PH = set("XBEiIC") | {"M"}
US = Decimal(10) ** 6          # ps per microsecond


def check_format(data: bytes) -> dict:
    """The Trace Event format's rules: a JSON object with traceEvents;
    every event has name, ph, ts, pid and tid; complete events have a
    duration that is not negative; every track with events is named by
    metadata events; the slices of one track nest properly."""
    d = json.loads(data, parse_float=Decimal)
    assert isinstance(d, dict) and isinstance(d["traceEvents"], list)
    procs, threads, slices = {}, {}, {}
    for e in d["traceEvents"]:
        for k in ("name", "ph", "ts", "pid", "tid"):
            assert k in e, (k, e)
        assert isinstance(e["name"], str) and e["ph"] in PH, e
        assert isinstance(e["pid"], int) and isinstance(e["tid"], int), e
        assert e["ts"] >= 0, e
        if e["ph"] == "M":
            assert e["name"] in ("process_name", "thread_name", "process_sort_index", "thread_sort_index"), e
            if e["name"] == "process_name":
                procs[e["pid"]] = e["args"]["name"]
            elif e["name"] == "thread_name":
                threads[e["pid"], e["tid"]] = e["args"]["name"]
        elif e["ph"] == "X":
            assert e["dur"] >= 0, e
            slices.setdefault((e["pid"], e["tid"]), []).append(e)
        elif e["ph"] == "C":
            assert e["args"] and all(isinstance(v, (int, Decimal)) for v in e["args"].values()), e
        elif e["ph"] == "i":
            assert e.get("s") in ("g", "p", "t"), e
    for e in d["traceEvents"]:
        if e["ph"] != "M":
            assert e["pid"] in procs, f"process of {e} is not named"
        if e["ph"] in "Xi":
            assert (e["pid"], e["tid"]) in threads, f"track of {e} is not named"
    for key, es in slices.items():
        stack = []
        for e in sorted(es, key=lambda e: (e["ts"], -e["dur"])):
            a, b = e["ts"], e["ts"] + e["dur"]
            while stack and stack[-1] <= a:
                stack.pop()
            assert not stack or b <= stack[-1], f"{threads[key]}: {e} overlaps its neighbour"
            stack.append(b)
    return {"doc": d, "procs": procs, "threads": threads, "slices": slices}


def track(t: dict, proc: str, thread: str) -> list[dict]:
    pid = next(p for p, n in t["procs"].items() if n == proc)
    tid = next(tt for (p, tt), n in t["threads"].items() if p == pid and n == thread)
    return sorted(t["slices"][pid, tid], key=lambda e: (e["ts"], -e["dur"]))


def ps(x: Decimal) -> int:
    v = x * US
    assert v == int(v), x
    return int(v)


def thread_names(t, proc):
    pid = next(p for p, n in t["procs"].items() if n == proc)
    return {n for (p, _), n in t["threads"].items() if p == pid}


@pytest.fixture(scope="module")
def stereo_runs(tmp_path_factory):
    """The same traced stereo run, in one process and on 2 and 3."""
    base = tmp_path_factory.mktemp("trace")
    outs = {}
    for how in ("embedded", 2, 3):
        out = base / str(how)
        r = U.run_job("stereo", out, *STEREO, frames=FRAMES, embedded=how == "embedded",
                      np_=None if how == "embedded" else how, extra=["--trace"], timeout=240)
        assert r.returncode == 0, r
        outs[how] = out
    return outs


@pytest.mark.slow      # three traced stereo runs; the default run traces in one process and on 2
@pytest.mark.mpi
@needs_mpiexec
def test_trace_is_the_same_bytes_for_any_process_count(stereo_runs):
    data = {k: (v / "trace.json").read_bytes() for k, v in stereo_runs.items()}
    assert data["embedded"] == data[2] == data[3]
    check_format(data["embedded"])


@pytest.mark.slow      # shares the three runs above
@pytest.mark.mpi
@needs_mpiexec
def test_trace_holds_the_models_figures(stereo_runs):
    out = stereo_runs[2]
    st = U.load_stats(out)
    t = check_format((out / "trace.json").read_bytes())
    total = sum(st["virtual_time_s"])
    # frames: one slice each, back to back, as long as the frame's virtual time
    fr = track(t, "frames", "frames")
    assert [e["name"] for e in fr] == [f"frame {f}" for f in range(FRAMES)]
    t0 = 0
    for e, pf in zip(fr, st["per_frame"]):
        assert ps(e["ts"]) == t0
        assert ps(e["dur"]) == round(pf["virtual_time_s"] / PS)
        assert sum(pf["time_by_resource_s"].values()) == pytest.approx(pf["virtual_time_s"], rel=1e-12)
        t0 += ps(e["dur"])
    # links: a track for each link that carries traffic; busy time and bytes are the model's
    carried = {l["name"] for l in st["links"] if l["bytes"]}
    assert thread_names(t, "network links") == carried
    for l in st["links"]:
        if not l["bytes"]:
            continue
        busy = track(t, "network links", l["name"])
        assert sum(e["args"]["bytes"] for e in busy) == l["bytes"]
        assert sum(ps(e["dur"]) for e in busy) * PS == pytest.approx(l["utilization"] * total, rel=1e-9)
        starts = [ps(e["ts"]) for e in busy]
        ends = [ps(e["ts"] + e["dur"]) for e in busy]
        assert all(a > b for a, b in zip(starts[1:], ends)), "back-to-back grants are one busy period"
    counters = [e for e in t["doc"]["traceEvents"] if e["ph"] == "C"]
    assert len(counters) == len(carried) * (FRAMES + 1)
    # MANNA: each node's frame slices hold its compute (stats busy), cut at its sends
    for m in st["manna"]:
        sl = track(t, "MANNA nodes", f"manna{m['node']}")
        frames = [e for e in sl if e["name"].startswith("frame ")]
        assert len(frames) == FRAMES
        assert sum(ps(e["dur"]) for e in frames) * PS == pytest.approx(m["busy"] * total, rel=1e-9)
        assert sum(e.get("args", {}).get("parameter_sets", 0) for e in sl) > 0
    sent = sum(e.get("args", {}).get("parameter_sets", 0) for m in st["manna"]
               for e in track(t, "MANNA nodes", f"manna{m['node']}"))
    assert sent == st["parameter_sets"]
    # VISA: per frame, the busy slices are the frame's busy_s, the batches its parameter sets
    assert thread_names(t, "VISA") == {"visa0 (left)", "visa1 (right)"}
    for c, name in enumerate(("left", "right")):
        sl = track(t, "VISA", f"visa{c} ({name})")
        parents = [e for e in sl if e["name"].startswith("frame ")]
        assert len(parents) == FRAMES
        for f, (p, pf) in enumerate(zip(parents, st["per_frame"])):
            cs = pf["channels"][name]
            kids = [e for e in sl if not e["name"].startswith("frame ")
                    and p["ts"] <= e["ts"] and e["ts"] + e["dur"] <= p["ts"] + p["dur"]]
            assert ps(p["dur"]) == round(cs["end_s"] / PS)
            busy = sum(ps(e["dur"]) for e in kids if e["name"] != "wait for data")
            assert busy == round(cs["busy_s"] / PS)
            assert sum(ps(e["dur"]) for e in kids) == ps(p["dur"]), "the timeline has no gaps"
            assert sum(e["args"]["parameter_sets"] for e in kids if e["name"] == "triangles") \
                == cs["parameter_sets"]
            init = [e for e in kids if e["name"] == "Z-filter init"]
            assert len(init) == 1 and init[0]["args"]["entries"] == cs["fcm_init_entries"]
            assert ps(init[0]["dur"]) == round(cs["fcm_init_s"] / PS)
            drain = [e for e in kids if e["name"] == "RGB pipeline drain"]
            assert len(drain) == 1 and ps(drain[0]["dur"]) == round(cs["pipeline_drain_s"] / PS)
            assert ps(drain[0]["ts"] + drain[0]["dur"]) == ps(init[0]["ts"]), "the drain ends where the init starts"
            rm = [e for e in kids if e["name"] == "RM load"]
            assert len(rm) == (1 if f + 1 < FRAMES else 0)     # the next frame's maps


def test_trace_frames_limits_what_is_traced(tmp_path):
    out = tmp_path / "o"
    r = U.run_job("mono", out, *U.SMALL, "scene.spin_deg_per_frame=7", frames=3, embedded=True,
                  extra=["--trace-frames", "1:2"], here=True)
    assert r.returncode == 0, r
    st = U.load_stats(out)
    t = check_format((out / "trace.json").read_bytes())
    fr = track(t, "frames", "frames")
    assert [e["name"] for e in fr] == ["frame 1"]
    assert ps(fr[0]["ts"]) == round(st["virtual_time_s"][0] / PS)
    names = {e["name"] for es in t["slices"].values() for e in es if e["name"].startswith("frame ")}
    assert names == {"frame 1"}
    assert t["doc"]["otherData"]["frames"] == [1, 2]


@pytest.mark.parametrize("spec", ["3:5", "2:1", "0:4", "-1:2", "x", "1", "2:2"])
def test_trace_frames_out_of_range_is_one_line(tmp_path, capsys, spec):
    for cmd in ("run", "render"):
        args = [cmd, U.config("mono"), "--out", str(tmp_path / cmd), "--frames", "3",
                f"--trace-frames={spec}", *U.sets(*U.SMALL)]
        if cmd == "run":
            args.append("--embedded")
        rc = cli.main(args)
        err = capsys.readouterr().err
        lines = err.strip().splitlines()
        assert rc == 2 and len(lines) == 1 and "--trace-frames" in lines[0] and spec in lines[0], err
        assert not (tmp_path / cmd).exists()


def test_parse_frames():
    assert parse_frames(None, 4) == range(4)
    assert parse_frames("1:3", 4) == range(1, 3)
    assert parse_frames(":2", 4) == range(0, 2)
    assert parse_frames("2:", 4) == range(2, 4)
    for bad in ("4:5", "3:3", "a:b", "5"):
        with pytest.raises(UserError):
            parse_frames(bad, 4)


def test_render_trace(tmp_path):
    out = tmp_path / "r"
    r = U.run_here(["render", U.config("stereo"), "--out", str(out), "--frames", "2", "--trace",
                    *U.sets(*U.SMALL, "scene.spin_deg_per_frame=5")])
    assert r.returncode == 0, r
    st = json.loads((out / "stats.json").read_text())
    t = check_format((out / "trace.json").read_bytes())
    for c, name in enumerate(("left", "right")):
        sl = track(t, "VISA", f"visa{c} ({name})")
        tri = [e for e in sl if e["name"] == "triangles"]
        assert [e["args"]["parameter_sets"] for e in tri] == [pf["channels"][name]["parameter_sets"]
                                                                for pf in st["per_frame"]]
        # each frame's slice is the VISA's time for it; its clock runs on
        frames = [e for e in sl if e["name"].startswith("frame ")]
        assert [ps(e["dur"]) for e in frames] == [round(pf["channels"][name]["visa_time_s"] / PS)
                                                  for pf in st["per_frame"]]
        assert ps(frames[1]["ts"]) == ps(frames[0]["ts"] + frames[0]["dur"])
    assert len(track(t, "frames", "frames")) == 2


def test_trace_writer_rules():
    """Slices out of order, nested, and from tracks that appear late are
    written per track in time order with the enclosing slice first, and
    ids follow the tracks' names, not the order they appeared in."""
    tr = Trace(range(1))
    tr.slice("VISA", "visa1 (b)", "x", 5, 9)
    tr.slice("VISA", "visa0 (a)", "y", 0, 10)
    tr.slices("VISA", "visa0 (a)", ["c1", "c2"], [4, 0], [10, 4], {"n": [2, 1], "s": "z"})
    tr.counter("network links", "l utilisation", 0, {"value": 0.5})
    tr.slice("frames", "frames", "frame 0", 0, 1234567)
    with pytest.raises(ValueError):
        tr.slice("VISA", "visa0 (a)", "bad", 5, 4)
    t = check_format(tr.to_bytes())
    assert t["procs"] == {1: "frames", 2: "network links", 3: "VISA"}
    assert t["threads"][3, 1] == "visa0 (a)" and t["threads"][3, 2] == "visa1 (b)"
    ev = [e for e in t["doc"]["traceEvents"] if e["ph"] == "X" and e["pid"] == 3 and e["tid"] == 1]
    assert [e["name"] for e in ev] == ["y", "c2", "c1"]
    assert ev[1]["args"] == {"n": 1, "s": "z"}
    fr = next(e for e in t["doc"]["traceEvents"] if e["name"] == "frame 0")
    assert fr["dur"] == Decimal("1.234567")        # exact microseconds from picoseconds


# ---------------------------------------------------------------- what the models expose
def test_network_grants_name_their_messages():
    """Both solvers report the message of every grant, the same ones."""
    topo = Topology.build("single", 4, 2)
    net = NetworkModel(topo, 50e6, 1e-6)
    rng = np.random.default_rng(3)
    n = 300
    src = rng.integers(0, 4, n)
    dst = rng.integers(0, 2, n)
    msgs = [(i, f"manna{src[i]}", f"visa{dst[i]}", int(rng.integers(1, 5000)), float(rng.random() * 1e-3),
             (int(src[i]), i)) for i in range(n)]
    a, b = net.simulate(msgs, method="sweep"), net.simulate(msgs, method="events")
    nbytes = np.array([m[3] for m in msgs])
    for name in net.link_names:
        sa, ea, wa = a.link_grants(name)
        sb, eb, wb = b.link_grants(name)
        assert (sa == sb).all() and (ea == eb).all() and (wa == wb).all()
        assert int(nbytes[wa].sum()) == a.link_bytes[name]
        assert len(wa) == len(set(wa.tolist()))
        if name.endswith(("->visa0", "->visa1")):
            d = int(name[-1])
            assert sorted(wa.tolist()) == [i for i in range(n) if dst[i] == d]
            # the last hop's grant ends one latency before the message's delivery
            assert (ea + net.latency_ticks == a.delivery_ticks[wa]).all()


def test_visa_timeline_is_the_kernels_clock():
    """A VISA's frame timeline covers its clock from 0 to the frame's end
    without gaps; batches start when reached and arrived; waits are the
    kernel's idle time; every delivered batch is rendered once."""
    cfg = load_config(U.config("stereo"), [*U.SMALL, "scene.spin_deg_per_frame=7", "system.rm_every_frame=true"])
    tr = Trace(range(2))
    st, r = run(cfg, InprocTransport(), frames=2, trace=tr)
    assert st["frames"] == 2
    for c, vn in r.visas.items():
        tl = vn.timeline
        cs = st["per_frame"][-1]["channels"][vn.name]
        assert tl[0, 1] == 0 and (tl[1:, 1] == tl[:-1, 2]).all()
        assert tl[-1, 2] == round(cs["end_s"] / PS) and tl[-1, 0] == TL_FCM_INIT
        wait = tl[:, 0] == TL_WAIT
        assert (tl[wait, 2] > tl[wait, 1]).all()
        assert (tl[~wait, 2] - tl[~wait, 1]).sum() == round(cs["busy_s"] / PS)
        tri = tl[tl[:, 0] == TL_TRIANGLES]
        assert tri[:, 3].sum() == cs["parameter_sets"]
        assert len(set(tri[:, 4].tolist())) == len(tri)
        assert not (tl[:, 0] == TL_RM_LOAD).any()        # the last frame loads no next maps
