"""The system model timed as the VISA alone (SystemModel timing
``VISA_ALONE``, what ``mannavisa render`` runs): the same frame, role by
role, with MANNA's compute, the network's transfers, the dedicated setup
processors and depth compositing taking no virtual time.

* MANNA: the nodes make the frame's parameter sets as in a run, but their
  work is not timed, so it is not spread over system.manna_nodes: one
  node holds the whole scene, in the scene's send order (manna.objects);
  under system.decomposition = depth, one node per share of a view's
  VISAs holds the faces of the run's nodes that feed that share.
* Network and setup processors: every batch reaches its VISA unit at the
  unit's frame start (system.setup = dedicated changes only the bytes on
  the links, which are not modeled here; the parameter sets are the same).
* VISA units: each renders its deliveries on visa.node.VisaNode, as in a
  run.  Reflectance maps are not link messages here: the loads a frame
  needs before it starts (double-buffered, or frame 0's) are made at its
  start and not charged (the VISA wrote them while the previous frame was
  shown); loads between material phases, and a phased frame's first
  loads, are charged in VISA time, one RM word per clock.  visa.rm_lazy:
  each frame's maps hold only the cells its triangles can address.
* Collect: the views assembled from their units (tiles, depth), with no
  compositing time; the frame's time is its slowest unit's.

The units' clocks run on from frame to frame (the trace's time axis).
"""
from __future__ import annotations

import time

import numpy as np

from manna.node import BLOCK, MannaNode, node_share
from manna.reflectance import lazy_entries, reflectance_maps
from simtime import to_seconds

from ..stats import TRIANGLE_KEYS
from .records import FrameRecord, UnitResult, stream_of
from .units import assemble, depth_part

#: geometry stats every channel record of a render starts with, in this order
STAT_KEYS = ("triangles_in", "culled", "outside", "clipped", "nonfinite", "degenerate", "empty",
             "saturated", "parameter_sets")
#: what visa.node.VisaNode.frame_arrays adds that a render's channel record
#: reports otherwise (the RM counts) or not at all (a run's end and busy times)
_RUN_KEYS = ("end_s", "busy_s", "rm_loads", "rm_reloads", "rm_phases")


def alone_nodes(model) -> dict:
    """{node id: MannaNode} of a VISA-alone frame: the whole scene in send
    order (node 0), or under depth one node per share i of a view's VISAs
    with the faces of the run's nodes k (k mod shares == i), in face order."""
    objs = model.scene.objects
    per = max((u.share[1] for u in model.units if u.share is not None), default=0)
    if not per:
        parts = [(i, objs.objects[i].mesh) for i in objs.order]
        n = [pm.n_faces for _, pm in parts]
        share = (parts, [int(x) for x in np.cumsum([0] + n)[:-1]],
                 [np.zeros(-(-k // BLOCK)) for k in n])     # no transform cost: untimed
        return {0: MannaNode(0, np.arange(sum(n)), model.mesh, model.cfg, objs, share)}
    nodes = {}
    for i in range(per):
        own = [model.ranges[k] for k in range(model.n_nodes) if k % per == i]
        if own:
            faces = np.sort(np.concatenate(own))
            nodes[i] = MannaNode(i, faces, model.mesh, model.cfg, objs, node_share(model.mesh, faces, objs))
    return nodes


def frame(model, f: int, nodes: dict, visas: dict):
    """Frame f, VISA alone, every role in this process: -> (FrameRecord,
    {unit: UnitResult}).  The record's stats: {"channels": {unit name:
    render's channel record}, "triangles": {view: {TRIANGLE_KEYS: n}}};
    its images: every view, assembled from its units; each result's
    clock_ps: (start, render end, pipeline drained, frame end) on the unit's running clock."""
    t0 = time.perf_counter()
    fs = model.scene.state(f)
    tables = {k: nodes[k].frame_table(f, fs.chans, fs.models, (), model.units, timed=False)
              for k in sorted(nodes)}
    manna_s = (time.perf_counter() - t0) / max(len(visas), 1)
    results = {c: _unit(model, f, fs, c, visas[c], nodes, tables, manna_s) for c in sorted(visas)}
    tri = {v.name: dict.fromkeys(TRIANGLE_KEYS, 0) for v in model.views}
    for node in nodes.values():
        for v, st in enumerate(node.stats):
            for k in TRIANGLE_KEYS:
                tri[model.names[v]][k] += int(st.get(k, 0))
    chans = {model.unames[c]: results[c].stats for c in sorted(results)}
    t = max((st["visa_time_s"] for st in chans.values()), default=0.0)
    images = {}
    if model.shade:
        if model.decomposition == "channels":
            images = {model.unames[c]: visas[c].r.image().copy() for c in sorted(visas)}
        else:
            parts = {c: visas[c].r.image() for c in visas}
            depth = {c: results[c].depth for c in results if results[c].depth is not None}
            images = {name: assemble(model.decomposition, model.units, v, parts, depth)
                      for v, name in enumerate(model.names)}
    model.frames_done = f + 1
    return FrameRecord(f, t, {"channels": chans, "triangles": tri}, images), results


def _unit(model, f, fs, c, vn, nodes, tables, manna_s) -> UnitResult:
    t0 = time.perf_counter()
    u = model.units[c]
    ch, name = fs.chans[u.view], model.names[u.view]
    plan = fs.plans[name]
    k = u.share[0] if u.share is not None else 0
    node = nodes.get(k)
    r = vn.r
    if model.scene.objects.n_sets == 1:
        r.set_lighting(ch.lightings[0])        # follows the camera (path)
        regs = None
    else:
        regs = {}
        for sid, slot in ch.slot.items():
            regs.setdefault(ch.phase[sid], []).append((slot, ch.lightings[sid]))
    computed = 0
    lazy_maps = {}
    if model.lazy:
        # lazy maps: only the cells this frame's triangles of each set
        # can address (the normals of what was set up), every frame
        objs = model.scene.objects
        if node is not None:
            normals = node.view_outs[u.view].normals
            sid_of = np.repeat(np.array([objs.set_of[i] for i, _ in node.parts], np.int64),
                               node.view_counts[u.view])
        else:                                  # a depth share no node feeds
            normals, sid_of = np.zeros((0, 3, 3)), np.zeros(0, np.int64)
        for sid in ch.slot:
            mask = lazy_entries(normals[sid_of == sid], r.rm_size)
            lazy_maps[sid] = reflectance_maps(ch.lightings[sid], r.rm_size, entries=mask)
            computed += int(mask.sum()) * lazy_maps[sid].shape[0]

    def maps_of(ld):
        nonlocal computed
        if model.lazy:
            return lazy_maps[ld.set_id]
        maps, new = model.scene.maps(name, ld, f)
        computed += int(maps.size) if new else 0
        return maps

    early = 0
    inframe = []
    if model.load_maps:
        for ld in plan.early:                  # at the frame's start, not charged
            r.load_rm(ld.slot, maps_of(ld))
            early += ld.k
        inframe = [ld for p in range(plan.n_phases) for ld in plan.inframe if ld.phase == p]
    rm = [maps_of(ld) for ld in inframe]
    # the deliveries: the unit's batches, all at its frame start, then the RM
    # blocks of its phases (visa.node.VisaNode.frame_arrays loads them by phase)
    streams, bt, ph = [], np.zeros((0, 3), np.int64), np.zeros(0, np.int64)
    if node is not None and c in node.streams:
        t = tables[k]
        bt, ph = t.stream_batches(c), t.stream_phases(c)
        streams = [stream_of(node.streams[c], model.layout, bt)]
    nb, nr = len(bt), len(inframe)
    is_rm = np.concatenate([np.zeros(nb, bool), np.ones(nr, bool)])
    pad = np.zeros(nr, np.int64)
    st = vn.frame_arrays(np.zeros(nb + nr, np.int64), is_rm, np.zeros(nb + nr, np.int64),
                         np.concatenate([bt[:, 1], pad]), np.concatenate([bt[:, 2], pad]), streams,
                         {nb + j: m for j, m in enumerate(rm)}, phase=np.concatenate([ph, pad]),
                         rm_order={nb + j: j for j in range(nr)},
                         loads=[(ld.slot, ld.phase, ld.k) for ld in inframe], n_phases=ch.n_phases, regs=regs)
    geo = node.stats[u.view] if node is not None else {}
    cst = {x: geo.get(x, 0) for x in STAT_KEYS}
    cst.update({x: v for x, v in geo.items()
                if x not in cst and isinstance(v, (int, float)) and not isinstance(v, bool)})
    cst.update({x: v for x, v in st.items() if x not in _RUN_KEYS})
    cst["rm_entries_computed"] = computed
    cst["rm_loads"] = early + st["rm_loads"]
    cst["rm_reloads"] = st["rm_reloads"]
    cst["rm_phases"] = plan.n_phases
    cst["visa_time_s"] = to_seconds(r.t)
    cst["wall_s"] = time.perf_counter() - t0 + manna_s
    res = UnitResult(c, cst, vn.timeline, dict(vn.frame_ticks))
    if vn.capture_depth:
        res.depth = depth_part(vn, model.shade)
    # the unit's clock runs on from frame to frame
    a = model.alone_clock.get(c, 0)
    # the frame's last two intervals: the RGB pipeline's drain, the FCM init
    render_end, drained = (int(vn.timeline[-2, 1]), int(vn.timeline[-2, 2])) if len(vn.timeline) >= 2 \
        else (r.t, r.t)
    res.clock_ps = (a, a + render_end, a + drained, a + r.t)
    model.alone_clock[c] = a + r.t
    return res
