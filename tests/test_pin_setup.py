"""The dedicated setup processor (system.setup = "dedicated", sec. 7's
what-if) and MANNA's cost with and without it, pinned exactly (issue 27).

* visa.setupproc's FIFO server against hand-computed starts and ends:
  a batch arriving exactly when the previous one is set up, an empty
  batch, an idle gap; the time per set rounded to whole picoseconds;
* hand-placed scenes of one triangle and of a 34-triangle strip (two
  32-face blocks) through `mannavisa run --embedded`: each MANNA node's
  compute is the cost model's cycles (read from the run's own config)
  over the node's clock, to the picosecond; the vertex and triangle
  records' link bytes are counted by hand; the setup processor starts
  when the batch is delivered (2 hops of latency plus the bytes at the
  link's rate after MANNA sent it) and lasts sets x its time per set;
  the VISA starts the batch when it is set up, not earlier;
* a queueing run (a slow setup processor): every set-up slice of the
  trace lasts its sets' time, the server takes one batch at a time, and
  every batch's VISA work starts no earlier than its setup ends.
"""
from __future__ import annotations

import numpy as np
import pytest

import pinutil as P
from visa import setupproc

LAT_PS = 1_000_000          # system.link_latency default: 1 us per hop
BW = 50e6                   # system.link_bandwidth default, bytes/s
# record sizes (visa.fixedpoint): a vertex is x, y in 3 bytes each (22
# bits), z in 4 and the RM method's three normal components in 2 each
VERTEX_BYTES = 3 + 3 + 4 + 3 * 2
TRI_BYTES_SMALL = 3 * 1 + 1      # three 1-byte indices (table <= 256) + ctrl
BATCH_HEADER, ATTR_HEADER = 4, 8


# -- the server alone ---------------------------------------------------------------

@pytest.mark.parametrize("impl", [setupproc.schedule, setupproc.reference_schedule])
def test_schedule_by_hand(impl):
    t = 7
    arrival = np.array([0, 0, 10, 35, 1000, 1000], np.int64)
    counts = np.array([2, 0, 3, 1, 1, 4], np.int64)
    s, e = impl(arrival, counts, t)
    # 0: idle server, 2 sets -> 0..14; 1: empty, taken at 14; 2: waits
    # for 1, 3 sets -> 14..35; 3: arrives exactly as 2 ends -> 35..42;
    # 4: an idle gap, 1000..1007; 5: queued behind 4 -> 1007..1035
    assert s.tolist() == [0, 14, 14, 35, 1000, 1007]
    assert e.tolist() == [14, 14, 35, 42, 1007, 1035]


def test_schedule_of_nothing():
    s, e = setupproc.schedule(np.zeros(0, np.int64), np.zeros(0, np.int64), 5)
    assert s.tolist() == [] and e.tolist() == []


def test_time_per_set_is_whole_picoseconds():
    assert setupproc.ps_per_set(2.4e6) == 416_667          # 416,666.67 ps
    assert setupproc.ps_per_set(2e6) == 500_000
    assert setupproc.ps_per_set(3e11) == 3                  # 3.33 ps
    assert setupproc.ps_per_set(1.6e12) == 1                # 0.625 -> 1
    assert setupproc.ps_per_set(3e12) == 1                  # never 0


def test_index_width_at_the_table_boundaries():
    assert setupproc.triangle_bytes(1) == 4
    assert setupproc.triangle_bytes(65536) == 3 * 2 + 1
    assert setupproc.triangle_bytes(65537) == 3 * 3 + 1


# -- hand-placed scenes through the run ------------------------------------------

def cycles(stats):
    return stats["provenance"]["config"]["manna"]


def clock(stats):
    m = cycles(stats)
    return m["clock_hz"] * m["cpus_per_node"]


def ps(cyc, stats):
    return int(round(cyc / clock(stats) * P.PS))


def one_triangle(tmp_path, *sets):
    obj = P.write_obj(tmp_path / "one.obj", [P.pixel_tri(10, 10, 30, 30)])
    return P.run(tmp_path / "out", *P.DISPLAY, *P.CAMERA, f"scene.mesh='{obj}'", "system.manna_nodes=1",
                 *sets)


@pytest.mark.parametrize("arch", ["manna", "dedicated", "tiles"])
def test_one_triangle_costs_the_cost_model_exactly(tmp_path, arch):
    """One whole triangle, one MANNA node: cull, clip test, 3 vertices
    and (manna) setup or (dedicated) the vertex and triangle records, or
    (tiles) setup and the region sort; sent when computed."""
    sets = {"manna": (), "dedicated": ("system.setup=dedicated",),
            "tiles": ("system.decomposition=tiles", "system.channels=4")}[arch]
    o = one_triangle(tmp_path, *sets)
    st, m = o.stats, cycles(o.stats)
    per_set = m["cycles_triangle_record"] if arch == "dedicated" else m["cycles_setup"]
    per_vertex = m["cycles_transform"] + (m["cycles_vertex_record"] if arch == "dedicated" else 0)
    sort = m["cycles_sort"] if arch == "tiles" else 0
    want = ps(m["cycles_cull"] + m["cycles_clip"] + per_set + sort + 3 * per_vertex, st)
    assert want == {"manna": 5_320_000, "dedicated": 3_440_000, "tiles": 5_480_000}[arch]   # the defaults
    (node,) = o.slices("MANNA nodes", "manna0", "frame 0")
    assert node["t1"] == want
    (send,) = [e for e in o.slices("MANNA nodes", "manna0") if e["name"] != "frame 0"]
    assert send["t1"] == want and send["args"]["messages"] == (2 if arch == "tiles" else 1)
    assert st["per_frame"][0]["time_by_resource_s"]["manna"] == want / P.PS


def test_one_triangle_dedicated_setup_closed_form(tmp_path):
    """The batch: header, one object run, 3 new vertex records, one
    triangle record: 64 bytes; delivered 2 latencies + 64 bytes at 50
    MB/s after it was sent; set up in one set's time; drawn from then."""
    o = one_triangle(tmp_path, "system.setup=dedicated")
    st = o.stats
    nb = BATCH_HEADER + ATTR_HEADER + 3 * VERTEX_BYTES + TRI_BYTES_SMALL
    assert nb == 64
    links = {l["name"]: l["bytes"] for l in st["links"]}
    assert links["manna0->xbar0"] == links["xbar0->visa0"] == nb
    assert st["architecture"]["link_bytes_per_triangle"] == nb
    sent = 3_440_000
    delivered = sent + 2 * LAT_PS + int(round(nb / BW * P.PS))
    t_set = setupproc.ps_per_set(st["provenance"]["config"]["setup"]["sets_per_s"])
    (su,) = o.slices("setup processors")
    assert (su["t0"], su["t1"]) == (delivered, delivered + t_set)
    assert su["args"] == {"manna_node": 0, "message": 0, "parameter_sets": 1}
    (tri,) = o.slices("VISA", name="triangles")
    (wait,) = o.slices("VISA", name="wait for data")
    assert wait["t0"] == 0 and wait["t1"] == tri["t0"] == su["t1"]
    split = st["per_frame"][0]["time_by_resource_s"]
    assert split["manna"] == sent / P.PS
    assert split["link"] == (delivered - sent) / P.PS
    assert split["setup"] == t_set / P.PS
    assert st["architecture"]["setup_busy"][0] == pytest.approx(t_set / P.PS / st["virtual_time_s"][0], rel=1e-12)


@pytest.mark.parametrize("dedicated", [False, True])
def test_strip_over_two_blocks(tmp_path, dedicated):
    """A strip of 17 quads: 34 triangles on 36 shared vertices, faces
    0..31 the first block (34 of the vertices), 32, 33 the second (4,
    two of them shared with the first).  MANNA transforms (and, dedicated,
    writes the record of) each vertex once per block: 38; the records
    cross the link once per frame: 36, in one batch (no timeout)."""
    verts, faces = P.strip(17)
    mesh = P.write_mesh(tmp_path / "strip.obj", verts, faces)
    sets = ("system.setup=dedicated",) if dedicated else ()
    o = P.run(tmp_path / "out", *P.DISPLAY, *P.CAMERA, f"scene.mesh='{mesh}'", "system.manna_nodes=1",
              "system.batch_timeout=1", *sets)
    st, m = o.stats, cycles(o.stats)
    assert st["parameter_sets"] == 34
    per_set = m["cycles_triangle_record"] if dedicated else m["cycles_setup"]
    per_vertex = m["cycles_transform"] + (m["cycles_vertex_record"] if dedicated else 0)
    want = ps(34 * (m["cycles_cull"] + m["cycles_clip"] + per_set) + 38 * per_vertex, st)
    (node,) = o.slices("MANNA nodes", "manna0", "frame 0")
    assert node["t1"] == want
    links = {l["name"]: l["bytes"] for l in st["links"]}
    nb = (BATCH_HEADER + ATTR_HEADER + 36 * VERTEX_BYTES + 34 * TRI_BYTES_SMALL) if dedicated else 34 * 96
    assert links["manna0->xbar0"] == nb
    (busy,) = o.slices("network links", "xbar0->visa0")
    assert busy["args"] == {"bytes": nb, "messages": 1, "parameter_sets": 34}
    assert busy["t0"] == want + LAT_PS and busy["t1"] == want + LAT_PS + int(round(nb / BW * P.PS))


def test_queued_setup_never_feeds_the_visa_early(tmp_path):
    """A slow setup processor (200,000 sets/s) behind 8 nodes: batches
    queue.  Each set-up lasts its sets' time, one batch at a time in
    order; each batch's triangles start no earlier than its set-up ends."""
    o = P.run(tmp_path / "out", "display.width=64", "display.height=48", "system.setup=dedicated",
              "setup.sets_per_s=2e5", frames=2)
    t_set = setupproc.ps_per_set(2e5)
    su = o.slices("setup processors")
    assert len(su) >= 8
    done = {}
    for f in range(2):
        (fr,) = o.slices("frames", name=f"frame {f}")
        mine = [e for e in su if fr["t0"] <= e["t0"] < fr["t1"]]
        for a, b in zip(mine, mine[1:]):
            assert b["t0"] >= a["t1"]
        queued = 0
        for e in mine:
            assert e["t1"] - e["t0"] == e["args"]["parameter_sets"] * t_set
            done[f, e["args"]["manna_node"], e["args"]["message"]] = e["t1"]
        for prev, e in zip(mine, mine[1:]):
            queued += e["t0"] == prev["t1"]
        assert queued > 0          # the case meant to queue does
        tris = [e for e in o.slices("VISA", name="triangles") if fr["t0"] <= e["t0"] < fr["t1"]]
        assert sum(e["args"]["parameter_sets"] for e in tris) == o.stats["per_frame"][f]["parameter_sets"]
        for e in tris:
            assert e["t0"] >= done[f, e["args"]["manna_node"], e["args"]["message"]]
    busy = sum(e["t1"] - e["t0"] for e in su) / P.PS
    assert o.stats["architecture"]["setup_busy"][0] == pytest.approx(busy / sum(o.stats["virtual_time_s"]),
                                                                      rel=1e-9)
