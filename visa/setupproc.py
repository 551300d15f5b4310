"""The dedicated setup processor (system.setup = "dedicated"): the unit
sec. 7 says is needed to feed VISA faster than MANNA's link allows.  It
sits in front of a VISA, takes the batches of vertex and triangle records
the network delivers and turns them into parameter sets at
setup.sets_per_s.

Timing: one server per VISA, first come first served in delivery order;
a batch's parameter sets go to the VISA's input FIFO when the whole batch
is set up (store and forward: one batch of latency, no effect on a
frame's throughput).  Reflectance-map blocks bypass it (they go to the RM
memories).  Times are integer picoseconds, so they are exact.

Input: indexed batches.  The processor keeps a vertex table per MANNA
node, filled anew each frame: a vertex record travels once per frame,
with the first batch whose triangles use it, and triangle records index
the table.  The record format (visa.fixedpoint VREC_*, TREC_*, SETUP_*)
sets what a batch costs on the link: vertex_bytes() per new vertex,
triangle_bytes() per triangle, an attribute header per run of one
object's triangles and a batch header.
"""
from __future__ import annotations

import numpy as np

from simtime import TICKS_PER_S

from . import fixedpoint as fx
from .shading import METHODS


def vertex_bytes(shading: str, coloured: bool) -> int:
    """Bytes of one vertex record: x, y, z and the values the method's RGB
    pipeline interpolates (visa.shading `interpolates`)."""
    what = METHODS[shading].interpolates
    n = {"normal": 3, "polar-angles": 2, "lightness": 3 if coloured else 1}[what]
    return 2 * fx.VREC_XY_BYTES + fx.VREC_Z_BYTES + n * fx.VREC_VALUE_BYTES


def triangle_bytes(table: int) -> int:
    """Bytes of one triangle record: three indices into a vertex table of
    `table` entries (1, 2 or 3 bytes each) and the control byte."""
    width = 1 if table <= 1 << 8 else 2 if table <= 1 << 16 else 3
    return 3 * width + fx.TREC_CTRL_BYTES


def batch_bytes(vertices, triangles, runs, vbytes: int, ext_bytes: int, table: int) -> np.ndarray:
    """Link bytes of batches carrying `vertices` new vertex records of
    vbytes each, `triangles` triangle records indexing a vertex table of
    `table` entries and `runs` object runs (arrays), each triangle followed
    by an extension record of ext_bytes (modes 3, 4: computed by MANNA as
    before)."""
    return (fx.SETUP_BATCH_BYTES + np.asarray(runs, np.int64) * fx.SETUP_ATTR_BYTES
            + np.asarray(vertices, np.int64) * vbytes
            + np.asarray(triangles, np.int64) * (triangle_bytes(table) + ext_bytes))


def ps_per_set(sets_per_s: float) -> int:
    """The processor's time per parameter set, integer ps."""
    return max(int(round(TICKS_PER_S / float(sets_per_s))), 1)


def schedule(arrival_ps: np.ndarray, counts: np.ndarray, t_set_ps: int):
    """Batches arriving at arrival_ps (in delivery order, non-decreasing)
    with counts[i] triangles: (start, end) ps of each batch's setup; end is
    when its parameter sets enter the VISA's FIFO.  A FIFO server in closed
    form: end_i = max over j <= i of arrival_j + t * (counts_j + ... +
    counts_i), exact in int64 (reference_schedule: the same, batch by batch)."""
    cnt = np.asarray(counts, np.int64)
    c = np.cumsum(cnt) * np.int64(t_set_ps)
    before = c - cnt * np.int64(t_set_ps)
    end = np.maximum.accumulate(np.asarray(arrival_ps, np.int64) - before) + c if len(c) else c
    return end - cnt * np.int64(t_set_ps), end


def reference_schedule(arrival_ps, counts, t_set_ps):
    """The server batch by batch, scalar (tests hold schedule against it):
    each batch starts when it has arrived and the one before is set up."""
    n = len(arrival_ps)
    start, end = np.zeros(n, np.int64), np.zeros(n, np.int64)
    free = 0
    for i in range(n):
        s = max(int(arrival_ps[i]), free)
        free = s + int(counts[i]) * int(t_set_ps)
        start[i], end[i] = s, free
    return start, end
