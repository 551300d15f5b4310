"""The trace (trace.json) and the split of each frame's time by resource
(stats.json per_frame[].time_by_resource_s), checked item by item
(issue 27), not only as sums:

* closed forms on hand-placed scenes: one triangle (MANNA computes,
  the link carries it, the VISA draws it), and one where a MANNA node
  still computes culled faces after the VISA is done (the tail is
  MANNA's); one triangle over two tiles (two messages back to back on
  the node's link: one busy period of two messages);
* on rendered scenes (several nodes, stereo with maps every frame,
  tiles), each key of the split recomputed from the trace's own
  intervals (the waits of the VISA that finished last cut at the
  waited-for message's send time, its busy time, the tail), and each
  link's message and byte counts from the MANNA nodes' sends and the
  VISAs' deliveries, link by link; a link's busy periods never touch.
"""
from __future__ import annotations

from collections import defaultdict

import pytest

import pinutil as P

LAT_PS, BW = 1_000_000, 50e6
KEYS = ("manna", "link", "setup", "visa", "frame-buffer", "compositing")


def split_ps(stats, f):
    return {k: int(round(v * P.PS)) for k, v in stats["per_frame"][f]["time_by_resource_s"].items()}


def trace_split_ps(o, f):
    (fr,) = o.slices("frames", name=f"frame {f}")
    return {k: int(round(fr["args"][f"{k}_us"] * 10 ** 6)) for k in KEYS}


def visa_busy(o, track, t0, t1):
    return sum(e["t1"] - e["t0"] for e in o.slices("VISA", track) if t0 <= e["t0"] < t1 and e["t1"] <= t1
               and e["name"] not in ("wait for data",) and not e["name"].startswith("frame "))


def test_one_triangle_split_by_hand(tmp_path):
    obj = P.write_obj(tmp_path / "one.obj", [P.pixel_tri(10, 10, 30, 30)])
    o = P.run(tmp_path / "out", *P.DISPLAY, *P.CAMERA, f"scene.mesh='{obj}'", "system.manna_nodes=1")
    sent = 5_320_000                          # (20 + 40 + 280 + 3 x 64) cycles at 100 MHz
    link = 2 * LAT_PS + int(round(96 / BW * P.PS))
    (fr,) = o.slices("frames")
    busy = visa_busy(o, "visa0 (mono)", 0, fr["t1"])
    stall = int(round(o.stats["per_frame"][0]["channels"]["mono"]["fb_stall_s"] * P.PS))
    assert 0 < stall < busy
    want = {"manna": sent, "link": link, "setup": 0, "visa": busy - stall, "frame-buffer": stall,
            "compositing": 0}
    assert split_ps(o.stats, 0) == want == trace_split_ps(o, 0)
    assert fr["t1"] == sent + link + busy == int(round(o.stats["virtual_time_s"][0] * P.PS))


def test_manna_still_computing_takes_the_tail(tmp_path):
    """Node 0: one visible triangle and 31 back faces on its 3 vertices;
    node 1: a block of 32 back faces on 96 vertices, culled after each
    vertex is transformed: (32 x 20 + 96 x 64) cycles = 67.84 us, long
    after the VISA is done.  The frame's tail is MANNA's."""
    verts = [P.world(*xy, 0.0) for xy in ((10, 10), (30, 10), (10, 30))]
    faces = [(0, 1, 2)] * 32
    for i in range(32):
        x = 2 * (i % 16)
        verts += [P.world(*xy, 0.0) for xy in ((30 + x, 30 + i // 16), (31 + x, 30), (30 + x, 33))]
        faces.append((3 + 3 * i, 4 + 3 * i, 5 + 3 * i))
    obj = P.write_mesh(tmp_path / "tail.obj", verts, faces, back=range(1, 64))
    o = P.run(tmp_path / "out", *P.DISPLAY, *P.CAMERA, f"scene.mesh='{obj}'", "system.manna_nodes=2",
              "system.batch_timeout=1")
    (n1,) = o.slices("MANNA nodes", "manna1", "frame 0")
    assert n1["t1"] == 6_784_000 * 10
    (fr,) = o.slices("frames")
    (v,) = o.slices("VISA", name="frame 0")
    assert fr["t1"] == n1["t1"] > v["t1"]
    (w,) = o.slices("VISA", name="wait for data")
    sent = next(e for e in o.slices("MANNA nodes", "manna0") if e["name"] == "parameter sets")["t1"]
    got = split_ps(o.stats, 0)
    assert got == trace_split_ps(o, 0)
    assert got["manna"] == sent + (fr["t1"] - v["t1"])
    assert sent == 5_320_000
    assert got["link"] == w["t1"] - sent == 2 * LAT_PS + int(round(96 / BW * P.PS))
    assert got["visa"] + got["frame-buffer"] == visa_busy(o, "visa0 (mono)", 0, fr["t1"])
    assert sum(got.values()) == fr["t1"]


def test_messages_per_link_by_hand(tmp_path):
    """One triangle on the boundary of two tiles: the node sends two
    96-byte sets back to back; its link carries both in one busy period,
    each VISA's link one."""
    obj = P.write_obj(tmp_path / "one.obj", [P.pixel_tri(10, 10, 30, 30)])
    o = P.run(tmp_path / "out", *P.DISPLAY, *P.CAMERA, f"scene.mesh='{obj}'", "system.manna_nodes=1",
              "system.decomposition=tiles", "system.channels=4")
    got = {e["track"]: (e["args"]["messages"], e["args"]["bytes"], e["t1"] - e["t0"])
           for e in o.slices("network links")}
    one = int(round(96 / BW * P.PS))
    assert got == {"manna0->xbar0": (2, 192, 2 * one), "xbar0->visa0": (1, 96, one),
                   "xbar0->visa2": (1, 96, one)}
    links = {l["name"]: l["bytes"] for l in o.stats["links"]}
    assert {k: v for k, v in links.items() if v} == {k: v[1] for k, v in got.items()}


def recompute(o, f):
    """The split of frame f from the trace alone (no dedicated setup, no
    depth compositing), and the per-link message and byte counts the
    MANNA nodes' sends and the VISAs' deliveries imply."""
    (fr,) = o.slices("frames", name=f"frame {f}")
    t0, t1 = fr["t0"], fr["t1"]
    inside = (lambda e: t0 <= e["t0"] and e["t1"] <= t1)
    # send time of each (node, seq): the MANNA slices, each with the messages sent at its end
    ready, sent = {}, defaultdict(lambda: [0, 0])
    manna_end = 0
    for e in o.slices("MANNA nodes", name=f"frame {f}"):
        manna_end = max(manna_end, e["t1"] - t0)
    for k in sorted({int(e["track"][5:]) for e in o.slices("MANNA nodes")}):
        seq = 0
        for e in sorted((e for e in o.slices("MANNA nodes", f"manna{k}") if inside(e)
                         and e["name"] != f"frame {f}"), key=lambda e: e["t0"]):
            for _ in range(e["args"]["messages"]):
                ready[k, seq] = e["t1"] - t0
                seq += 1
            sent[f"manna{k}->xbar0"][0] += e["args"]["messages"]
            sent[f"manna{k}->xbar0"][1] += e["args"].get("bytes", 0)
    ends = {}
    got_by = defaultdict(set)
    for e in o.slices("VISA"):
        if not inside(e):
            continue
        c = int(e["track"].split()[0][4:])
        if e["name"] == f"frame {f}":
            ends[c] = e["t1"] - t0
        elif e["name"] in ("triangles", "RM load"):
            got_by[c].add((e["args"]["manna_node"], e["args"]["message"]))
    last = max(ends, key=lambda c: (ends[c], -c))
    track = next(e["track"] for e in o.slices("VISA") if e["track"].startswith(f"visa{last} "))
    out = dict.fromkeys(KEYS, 0)
    for w in o.slices("VISA", track, "wait for data"):
        if not inside(w):
            continue
        a, b = w["t0"] - t0, w["t1"] - t0
        r = min(max(ready[w["args"]["manna_node"], w["args"]["message"]], a), b)
        out["manna"] += r - a
        out["link"] += b - r
    name = track.split("(")[1][:-1]
    busy = visa_busy(o, track, t0, t1)
    stall = min(int(round(o.stats["per_frame"][f]["channels"][name]["fb_stall_s"] * P.PS)), busy)
    out["visa"], out["frame-buffer"] = busy - stall, stall
    tail = (t1 - t0) - ends[last]
    out["manna" if (t1 - t0) == manna_end else "link"] += tail
    for c, ids in got_by.items():
        sent[f"xbar0->visa{c}"][0] += len(ids)
    return out, {k: v for k, v in sent.items() if v[0]}, tail


@pytest.mark.parametrize("config,sets", [
    ("mono", ("system.manna_nodes=4",)),
    ("stereo", ("system.manna_nodes=3", "system.rm_every_frame=true", "scene.spin_deg_per_frame=9",
                "visa.rm_size=45")),
    ("mono", ("system.manna_nodes=5", "system.decomposition=tiles", "system.channels=4",
              "scene.spin_deg_per_frame=9")),
], ids=["mono", "stereo-maps", "tiles"])
def test_split_and_link_counts_from_the_trace(tmp_path, config, sets):
    o = P.run(tmp_path / "out", "display.width=64", "display.height=48", *sets, config=config, frames=2)
    total_msgs = defaultdict(int)
    for f in range(2):
        want, per_link, _ = recompute(o, f)
        assert split_ps(o.stats, f) == want, f
        assert trace_split_ps(o, f) == want, f
        assert want["manna"] > 0 and want["visa"] > 0
        (fr,) = o.slices("frames", name=f"frame {f}")
        busy = defaultdict(lambda: [0, 0])
        by_link = defaultdict(list)
        for e in o.slices("network links"):
            if fr["t0"] <= e["t0"] and e["t1"] <= fr["t1"]:
                busy[e["track"]][0] += e["args"]["messages"]
                busy[e["track"]][1] += e["args"]["bytes"]
                by_link[e["track"]].append((e["t0"], e["t1"]))
        for name, (m, b) in per_link.items():
            assert busy[name][0] == m, (f, name)
            if name.startswith("manna"):
                assert busy[name][1] == b, (f, name)
            total_msgs[name] += m
        assert set(busy) == set(per_link)
        for name, iv in by_link.items():      # merged: periods back to back are one
            iv.sort()
            assert all(b0 > a1 for (_, a1), (b0, _) in zip(iv, iv[1:])), name
    links = {l["name"]: l["bytes"] for l in o.stats["links"]}
    traced = defaultdict(int)
    for e in o.slices("network links"):
        traced[e["track"]] += e["args"]["bytes"]
    assert {k: v for k, v in links.items() if v} == dict(traced)
