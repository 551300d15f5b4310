"""Depth compositing (system.decomposition = "depth", sort-last), pinned
at the screen's edges and corners (issue 27).

Hand-placed layers, each one 32-face block so that MANNA node k owns
layer k and feeds VISA k (node k % n): a full-screen layer far away, a
near layer in two corner rectangles (the top-left one's runs start at
column 0, the bottom-right one's end at the last column and row), a
middle layer in the centre.  Every count is by hand: the pixels whose
centres lie inside each rectangle, one run per covered row.

* the composed image equals one VISA's, byte for byte, with the near
  layer in the corners;
* each sender's compositing bytes are its pixels x (RGB + 24-bit z) plus
  a header per run, exactly;
* each compositing transfer crosses the modeled crossbar (issue 22): out
  of its sender's own link, into the compositing VISA's input link;
  read from trace.json, it starts when both its sender and the
  compositing VISA are done, and, by the network model's cut-through
  rule, enters the receiver's link a latency later or when the previous
  transfer has left it, and arrives a latency after its last byte: a
  lone transfer lasts 2 link latencies + bytes / bandwidth; the frame
  ends a pixel clock after the last arrival; time_by_resource_s gives
  the tail to compositing.
"""
from __future__ import annotations

import numpy as np
import pytest

import pinutil as P

LAT_PS, BW, T_PIX_PS = 1_000_000, 50e6, 20_000      # the defaults: 1 us/hop, 50 MB/s, 20 ns
PIXEL_BYTES = 3 + 3          # 8-bit R, G, B and the 24-bit z
RUN_BYTES = 4

FULL = (-16, -12, 80, 60)                # beyond every edge of the 64 x 48 screen
TOP_LEFT = (-16, -12, 24, 10)            # pixels x 0..23, rows 0..9: 240, 10 runs from column 0
BOTTOM_RIGHT = (40, 30, 80, 60)          # x 40..63, rows 30..47: 432, 18 runs to the last column
CENTRE = (20, 14, 44, 34)                # x 20..43, rows 14..33: 480, 20 runs
TILT = (0.4, 0.3, 0.866)                 # a normal of another colour


def layer(rects, z, normal):
    tris = []
    for r in rects:
        tris += P.rect_tris(*r, z, nx=4, ny=4 // len(rects))
    assert len(tris) == 32                 # one block of faces: one MANNA node
    return tris, [normal] * len(tris)


FAR = ((FULL,), 0.0, (0.0, 0.0, 1.0))
NEAR = ((TOP_LEFT, BOTTOM_RIGHT), 0.5, TILT)
MIDDLE = ((CENTRE,), 0.25, (-0.3, 0.2, 0.93))
COUNT = {FAR: (64 * 48, 48), NEAR: (240 + 432, 10 + 18), MIDDLE: (480, 20)}


def scene(tmp_path, layers):
    tris, nrm = [], []
    for spec in layers:
        t, n = layer(*spec)
        tris += t
        nrm += n
    return P.write_obj(tmp_path / "layers.obj", tris, nrm)


def both(tmp_path, layers):
    obj = scene(tmp_path, layers)
    base = (*P.DISPLAY, *P.CAMERA, f"scene.mesh='{obj}'", f"system.manna_nodes={len(layers)}")
    one = P.run(tmp_path / "one", *base)
    dep = P.run(tmp_path / "depth", *base, "system.decomposition=depth", f"system.channels={len(layers)}")
    return one, dep


@pytest.mark.parametrize("layers", [(FAR, NEAR), (NEAR, FAR), (FAR, NEAR, MIDDLE)],
                         ids=["far-near", "near-far", "three"])
def test_layers_to_the_edges_compose_exactly(tmp_path, layers):
    one, dep = both(tmp_path, layers)
    # the image: as one VISA draws it, the near layer in both corners
    a, b = one.pixels()["frame0000-mono.png"], dep.pixels()["frame0000-mono.png"]
    assert np.array_equal(a, b)
    for y, x in ((0, 0), (9, 23), (30, 40), (47, 63)):
        assert (b[y, x] == b[0, 0]).all() and not (b[y, x] == b[20, 30]).all(), (x, y)
    assert not (b[10, 0] == b[0, 0]).all() and not (b[0, 24] == b[0, 0]).all()
    # each VISA wrote its own layer's pixels
    ch = dep.stats["per_frame"][0]["channels"]
    for i, spec in enumerate(layers):
        assert ch[f"mono.{i}"]["pixels_written"] == COUNT[spec][0], i
    # the traffic: every other VISA's pixels and runs, to mono.0
    senders = list(range(1, len(layers)))
    nb = {i: COUNT[layers[i]][0] * PIXEL_BYTES + COUNT[layers[i]][1] * RUN_BYTES for i in senders}
    links = {l["name"]: l["bytes"] for l in dep.stats["architecture"]["compositing_links"]}
    assert links == {**{f"visa{i}->xbar0": nb[i] for i in senders}, "xbar0->visa0": sum(nb.values())}
    # each transfer: once its sender and the compositing VISA are done, over
    # the sender's link (a latency to the switch), then the receiver's link
    # when free, arriving a latency after its last byte
    end = {int(e["track"].split()[0][4:]): e["t1"] for e in dep.slices("VISA") if e["name"] == "frame 0"}
    comp = sorted(dep.slices("depth compositing"), key=lambda e: (e["t0"], e["track"]))
    order = sorted(senders, key=lambda i: (max(end[i], end[0]), i))
    assert [e["track"] for e in comp] == [f"visa{i}->visa0" for i in order]
    free = 0
    for e in comp:
        i = int(e["track"].split("->")[0][4:])
        assert e["args"] == {"bytes": nb[i], "pixels": COUNT[layers[i]][0]}
        assert e["t0"] == max(end[i], end[0])
        dur = int(round(nb[i] / BW * P.PS))
        into = max(e["t0"] + LAT_PS, free)
        assert e["t1"] == into + dur + LAT_PS
        free = into + dur
    if len(comp) == 1:
        assert comp[0]["t1"] - comp[0]["t0"] == 2 * LAT_PS + int(round(nb[senders[0]] / BW * P.PS))
    (fr,) = dep.slices("frames")
    assert fr["t1"] == max(e["t1"] for e in comp) + T_PIX_PS
    split = dep.stats["per_frame"][0]["time_by_resource_s"]
    assert split["compositing"] == pytest.approx((fr["t1"] - max(end.values())) / P.PS, abs=1e-15)
    assert dep.stats["virtual_time_s"][0] == fr["t1"] / P.PS


def test_an_idle_sender_costs_no_transfer(tmp_path):
    """A VISA whose MANNA node drew nothing sends nothing: no bytes, no
    latency; the frame ends when the compositing VISA does."""
    obj = scene(tmp_path, [FAR])
    dep = P.run(tmp_path / "depth", *P.DISPLAY, *P.CAMERA, f"scene.mesh='{obj}'", "system.manna_nodes=2",
                "system.decomposition=depth", "system.channels=2")
    assert dep.stats["architecture"]["compositing_links"] == []
    assert dep.slices("depth compositing") == []
    assert dep.stats["per_frame"][0]["time_by_resource_s"]["compositing"] == 0.0
