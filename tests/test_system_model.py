"""The system model apart from its executor (mannavisa/system/model.py,
run.py): one model, whatever runs it, and every byte of a frame on the
modeled links.

* `SystemModel.frame(f)` with every role in this process gives the same
  frame records and images as the executor (`Run`) over a transport;
* the model knows no processes: it imports no MPI, transport or wire;
* depth compositing crosses the crossbar model: its bytes are on the
  senders' own links and the receiver's input link in stats.json, a lone
  transfer lasts the network model's 2 hops (2 x latency + bytes /
  bandwidth), and it waits for the frame's geometry on shared links.
"""
from __future__ import annotations

import ast
import json
from pathlib import Path

import numpy as np
import pytest

import runutil as U
from mannavisa.config import load_config
from mannavisa.system.model import SystemModel
from mannavisa.system.run import run
from mannavisa.system.trace import Trace
from network.host.transport import InprocTransport

ROOT = Path(__file__).resolve().parents[1]
SMALL = ("display.width=96", "display.height=80", "scene.polygon_pixels=15")


def _cfg(name, *extra):
    return load_config(U.config(name), [*SMALL, *extra])


@pytest.mark.parametrize("name,extra", [
    ("mono", ()),
    ("stereo", ("scene.spin_deg_per_frame=9",)),
    ("mono", ("system.decomposition=depth", "system.channels=3", "system.manna_nodes=6")),
    ("mono", ("system.decomposition=tiles", "system.channels=2", "system.setup=dedicated")),
    ("showroom", ()),
])
def test_the_model_in_one_process_equals_the_executor(name, extra):
    """frame(f) composes the same role steps the executor distributes: the
    per-frame records (times, bytes, bottleneck, split by resource) and
    the images are the executor's, frame after frame."""
    cfg = _cfg(name, *extra)
    frames = 3
    _, r = run(cfg, InprocTransport(), frames=frames)
    m = SystemModel(cfg, frames=frames)
    nodes = {k: m.make_node(k) for k in range(m.n_nodes)}
    visas = {c: m.make_visa(c) for c in range(len(m.units))}
    for f in range(frames):
        rec, res = m.frame(f, nodes, visas)
        assert rec.frame == f and rec.virtual_time_s == r.frame_times[f]
        assert U.drop_wall(rec.stats) == U.drop_wall(r.per_frame[f])
    assert m.frames_done == frames
    images = dict(rec.images)
    if m.decomposition == "channels":
        images = {m.names[c]: visas[c].r.image() for c in visas}
    assert set(images) == set(r.images)
    for k in images:
        assert np.array_equal(images[k], r.images[k]), k
    a, b = m.stats(), r.stats()
    a.pop("wire_bytes"), b.pop("wire_bytes")       # host-side envelope bytes: the executor's measure
    assert U.drop_wall(a) == U.drop_wall(b)


def test_the_model_imports_no_process_code():
    """The model's modules import no MPI, transport or wire: the executor
    (system/run.py) and the schema (system/protocol.py) do."""
    for mod in ("model.py", "records.py", "units.py"):
        tree = ast.parse((ROOT / "mannavisa" / "system" / mod).read_text())
        names = set()
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                names |= {a.name for a in node.names}
            elif isinstance(node, ast.ImportFrom):
                names.add(("." * node.level) + (node.module or ""))
        bad = {n for n in names if "mpi4py" in n or "network.host" in n or n in (".run", ".protocol")}
        assert not bad, (mod, bad)


def _depth_run(*extra, trace=False, frames=1):
    cfg = _cfg("mono", "system.decomposition=depth", *extra)
    tr = Trace(range(frames)) if trace else None
    st, r = run(cfg, InprocTransport(), frames=frames, trace=tr)
    return cfg, st, r, tr


def test_compositing_bytes_are_on_the_modeled_links():
    """Each sending VISA's written pixels leave on its own crossbar link
    and enter the view's first VISA on that VISA's input link, which also
    carries its geometry: stats.json's links count them, and the
    compositing links are real links of the topology."""
    cfg, st, r, _ = _depth_run("system.channels=4", "system.manna_nodes=8")
    links = {l["name"]: l for l in st["links"]}
    comp = {l["name"]: l for l in st["architecture"]["compositing_links"]}
    assert set(comp) <= set(links)
    sent = {}
    for c in (1, 2, 3):
        out = U.link_out_of(st, f"visa{c}")
        sent[c] = out["bytes"]
        assert out["bytes"] > 0 and comp[out["name"]]["bytes"] == out["bytes"]
    into = U.link_into(st, "visa0")
    geometry = sum(int(fr["channels"]["mono.0"]["parameter_sets"]) for fr in st["per_frame"]) * 96
    assert geometry > 0
    assert comp[into["name"]]["bytes"] == sum(sent.values())
    assert into["bytes"] >= sum(sent.values()) + geometry          # geometry and compositing share it
    for c in (1, 2, 3):
        assert U.link_into(st, f"visa{c}")["bytes"] > 0                 # their geometry only
        assert U.link_into(st, f"visa{c}")["name"] not in comp


def test_a_lone_compositing_transfer_takes_two_hops():
    """One sender (2 VISA on one crossbar): the transfer starts when both
    VISAs have finished and lasts 2 x link latency + bytes / bandwidth,
    the network model's time of a lone message over two hops."""
    cfg, st, r, tr = _depth_run("system.channels=2", "system.manna_nodes=6", trace=True)
    ev = json.loads(tr.to_bytes())["traceEvents"]
    sends = [e for e in ev if e.get("ph") == "X" and e.get("name") == "pixels"]
    assert len(sends) == 1
    s = sends[0]
    nb = s["args"]["bytes"]
    lat, bw = float(cfg["system"]["link_latency"]), float(cfg["system"]["link_bandwidth"])
    want_us = (2 * lat + nb / bw) * 1e6
    assert abs(float(s["dur"]) - want_us) < 2e-6
    ch = st["per_frame"][0]["channels"]
    start_us = max(ch["mono.0"]["end_s"], ch["mono.1"]["end_s"]) * 1e6
    assert abs(float(s["ts"]) - start_us) < 2e-6
    # the frame ends a pixel after the last byte arrives
    t_pix = float(cfg["visa"]["t_pixel"])
    assert st["per_frame"][0]["virtual_time_s"] == pytest.approx(
        (float(s["ts"]) + float(s["dur"])) * 1e-6 + t_pix, abs=1e-11)


def test_compositing_waits_for_the_frames_geometry_on_its_links():
    """On the receiver's input link the compositing grants start after
    the last geometry grant of the frame (the geometry goes first)."""
    cfg, st, r, tr = _depth_run("system.channels=3", "system.manna_nodes=6", trace=True)
    ev = json.loads(tr.to_bytes())["traceEvents"]
    into = U.link_into(st, "visa0")["name"]
    tid = {(e["pid"], e["tid"]) for e in ev if e.get("ph") == "M" and e.get("args", {}).get("name") == into}
    assert len(tid) == 1
    mine = [e for e in ev if e.get("ph") == "X" and (e["pid"], e["tid"]) in tid]
    geo = [e for e in mine if e["name"] == "busy"]
    comp = [e for e in mine if e["name"] == "compositing"]
    assert geo and comp
    assert min(float(e["ts"]) for e in comp) >= max(float(e["ts"]) + float(e["dur"]) for e in geo) - 1e-6
    # every byte the senders wrote crosses it, after the geometry's
    assert sum(e["args"]["bytes"] for e in comp) == U.link_into(st, "visa0")["bytes"] - sum(
        e["args"]["bytes"] for e in geo)


@pytest.mark.timeout(120)
def test_srun_tasks_that_mpi_did_not_join_are_refused(tmp_path):
    """Under Slurm's srun with several tasks but without MPI's process
    manager every task would be an MPI world of one and run the whole job
    alone: the worker refuses in one line, before writing anything."""
    out = tmp_path / "out"
    env = U.child_env(SLURM_STEP_ID="0", SLURM_NTASKS="4", SLURM_STEP_NUM_TASKS="4")
    import subprocess
    import sys
    p = subprocess.run([sys.executable, "-m", "mannavisa.worker", U.config("mono"), "--out", str(out),
                        *U.sets("display.width=64", "display.height=48")],
                       capture_output=True, text=True, env=env, timeout=110)
    assert p.returncode == 2, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "srun started 4 tasks but MPI sees 1 process" in lines[0], p.stderr
    assert not out.exists()
