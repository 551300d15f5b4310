"""Distributed emulation: MANNA nodes and 1-4 VISA renderers over the
modeled crossbar, in virtual time, on any number of OS processes.

Synchronisation (why the virtual times are exact and deterministic):
within a frame, causality runs one way only, MANNA -> network -> VISA
(the VISA input FIFO absorbs a frame, so nothing flows back), and frames
are separated by end-of-frame barriers (buffer swap).  Each frame is one
conservative window: (1) every MANNA node computes its messages and their
ready times from the cost model, independently of placement; (2) rank 0
runs the network model (a sequential DES keyed by time, priority and
sequence) over all of the frame's messages, which are complete, so no
event can arrive late; (3) each VISA consumes its deliveries in arrival
order.  No step depends on which process hosts a role or on wall-clock
order, so images and times are identical for any process count and for
--embedded.
"""
from __future__ import annotations

import math
import os
import signal
import time
import weakref
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

from manna.node import MannaNode, Unit, node_share, split_faces
from network.errors import WireError
from network.host.wire import (MAX_ENVELOPE_BYTES, decode_envelope, encode_envelope, pack_array,
                               unpack_array)
from network.model.links import HORIZON_TICKS, TICK, NetworkModel
from network.model.topology import Topology
from visa import paramset, setupproc
from visa import fixedpoint as fx
from visa.node import TIMELINE_COLUMNS, TL_DRAIN, VisaNode
from visa.state import copy_into

from ..config import TILE_GRID, decomposition_layout
from ..errors import ConfigError
from ..output import write_png
from ..progress import FrameProgress
from ..stats import CHANNEL_KEYS, TRIANGLE_KEYS, bottleneck
from . import protocol as proto
from .frames import RunScene, composite, composite_planes, image_name
from .trace import RunFrame, to_ps, trace_end


def _fault_hook(rank: int, frame: int):
    """Test hook for fault injection: MANNAVISA_FAULT=raise@RANK@FRAME or
    kill@RANK@FRAME makes that rank fail at the start of that frame."""
    spec = os.environ.get("MANNAVISA_FAULT")
    if not spec:
        return
    how, r, f = spec.split("@")
    if int(r) == rank and int(f) == frame:
        if how == "kill":
            os.kill(os.getpid(), signal.SIGKILL)
        raise RuntimeError(f"injected fault at frame {frame}")


def _bad(sender: str, what: str):
    return WireError(f"frame from {sender}: {what}")


def _check_descriptors(r, rows, ready, manna, view_sets, n_nodes, n_chan, n_views):
    """A rank's message table (and its nodes' finish times and parameter
    sets per view), checked before the network model uses it."""
    who = f"rank {r}"
    if rows.dtype != np.int64 or rows.ndim != 2 or rows.shape[1] != 7:
        raise _bad(who, f"descriptor table of shape {rows.shape}, expected (N, 7)")
    if ready.dtype != np.float64 or ready.shape != (len(rows),):
        raise _bad(who, "descriptor ready times do not match the table")
    if len(rows) and ((rows[:, 0] < 0).any() or (rows[:, 0] >= n_nodes).any() or (rows[:, 1] < 0).any()
                      or (rows[:, 1] >= (1 << 24)).any() or (rows[:, 2] < 0).any()
                      or (rows[:, 2] >= n_chan).any() or (rows[:, 3:7] < 0).any()
                      or (rows[:, [3, 6]] > MAX_ENVELOPE_BYTES).any()
                      or not np.isin(rows[:, 5], (0, 1)).all()
                      or not (np.isfinite(ready).all() and (ready >= 0).all()
                              and (ready < HORIZON_TICKS * TICK).all())):
        raise _bad(who, "descriptor with a node, channel, size or time out of range")
    if not all(isinstance(m, list) and len(m) == 2 and type(m[0]) is int and 0 <= m[0] < n_nodes
               and isinstance(m[1], (int, float)) and not isinstance(m[1], bool)
               and math.isfinite(m[1]) and m[1] >= 0 for m in manna):
        raise _bad(who, "bad MANNA node finish times")
    if not (isinstance(view_sets, list) and all(
            isinstance(x, list) and len(x) == 3 and type(x[0]) is int and 0 <= x[0] < n_nodes
            and isinstance(x[1], list) and len(x[1]) == n_views
            and all(type(n) is int and 0 <= n < (1 << 40) for n in x[1])
            and isinstance(x[2], list) and len(x[2]) == n_views
            and all(isinstance(c, list) and len(c) == len(TRIANGLE_KEYS)
                    and all(type(n) is int and 0 <= n < (1 << 40) for n in c) for c in x[2])
            for x in view_sets)):
        raise _bad(who, "bad parameter-set counts per view")


def _check_schedule(sched, n_chan):
    who = "rank 0"
    ch, links = sched["channels"], sched["links"]
    if not (isinstance(ch, list) and len(ch) == n_chan and all(isinstance(c, list) and len(c) == 2 for c in ch)):
        raise _bad(who, f"schedule for {len(ch) if isinstance(ch, list) else '?'} channels, expected {n_chan}")
    for c in ch:
        ids, arr = unpack_array(c[0], who), unpack_array(c[1], who)
        if ids.dtype != np.int64 or arr.dtype != np.float64 or ids.shape != arr.shape or ids.ndim != 1:
            raise _bad(who, "schedule ids and arrival times do not match")
        if not (np.isfinite(arr).all() and (arr >= 0).all() and (arr < HORIZON_TICKS * TICK).all()):
            raise _bad(who, "schedule arrival time out of range")
    net_end = sched["net_end"]
    if not (isinstance(net_end, (int, float)) and not isinstance(net_end, bool)
            and math.isfinite(net_end) and net_end >= 0):
        raise _bad(who, "bad network end time")
    # a link is busy within the frame's network time (a frame's per-frame
    # bottleneck reads these; rounding slack of the summed transfer times)
    if not all(isinstance(l, list) and len(l) == 3 and type(l[0]) is str and type(l[1]) is int
               and l[1] >= 0 and isinstance(l[2], (int, float)) and not isinstance(l[2], bool)
               and math.isfinite(l[2]) and 0 <= l[2] <= net_end * (1 + 1e-9) + 1e-15 for l in links):
        raise _bad(who, "bad link statistics in the schedule")


#: a VISA rank's statistics of one frame: the stats.json channel keys the
#: run writes (mannavisa/stats.py), times (``_s``) float seconds, counts ints
_STAT_KEYS = {k for k, (by, _) in CHANNEL_KEYS.items() if by in ("both", "run")}
STAT_TIMES = tuple(sorted(k for k in _STAT_KEYS if k.endswith("_s")))
STAT_COUNTS = tuple(sorted(_STAT_KEYS - set(STAT_TIMES)))


def _check_result(r, body, n_chan, npix):
    who = f"rank {r}"
    for c in body["channels"]:
        if not (isinstance(c, dict) and {"channel", "stats", "image", "planes", "timeline"} <= set(c)
                and type(c["channel"]) is int and 0 <= c["channel"] < n_chan
                and isinstance(c["stats"], dict) and isinstance(c["planes"], list)):
            raise _bad(who, "malformed channel result")
        st = c["stats"]
        if set(st) != _STAT_KEYS:
            odd = sorted(map(str, set(st) ^ _STAT_KEYS))
            raise _bad(who, f"channel result with statistics {', '.join(odd)[:80]} "
                            f"{'missing or unexpected' if len(odd) > 1 else ('unexpected' if odd[0] in st else 'missing')}")
        for k in STAT_COUNTS:
            v = st[k]
            if not (type(v) is int and 0 <= v < (1 << 62)):
                raise _bad(who, f"channel result without a valid {k}")
        for k in STAT_TIMES:
            v = st[k]
            if not (type(v) is float and math.isfinite(v) and 0 <= v < HORIZON_TICKS * TICK):
                raise _bad(who, f"channel result without a valid {k}")
        if st["busy_s"] > st["end_s"]:
            raise _bad(who, "channel result busy for longer than its frame")
        pl = c["planes"]
        if not all(type(x) is int and 0 <= x < 3 for x in pl) or len(set(pl)) != len(pl):
            raise _bad(who, "bad image planes in a channel result")
        img = c["image"]
        if img is not None and not (isinstance(img, bytes) and len(img) == npix * len(pl)):
            raise _bad(who, "channel image of the wrong size")


def _check_timeline(r, tl, n_deliveries):
    """A VISA's timeline of the frame: time-ordered intervals of known
    kinds, each naming one of its deliveries (or none)."""
    who = f"rank {r}"
    if tl.dtype != np.int64 or tl.ndim != 2 or tl.shape[1] != TIMELINE_COLUMNS:
        raise _bad(who, f"VISA timeline of shape {tl.shape}, expected (N, {TIMELINE_COLUMNS})")
    if len(tl) and ((tl[:, 0] < 0).any() or (tl[:, 0] > TL_DRAIN).any() or (tl[:, 1] < 0).any()
                    or (tl[:, 2] < tl[:, 1]).any() or (tl[:, 2] >= HORIZON_TICKS).any()
                    or (tl[1:, 1] < tl[:-1, 2]).any() or (tl[:, 3] < 0).any()
                    or (tl[:, 4] < -1).any() or (tl[:, 4] >= n_deliveries).any()):
        raise _bad(who, "VISA timeline with an interval out of order or out of range")


def placement(n_nodes: int, n_chan: int, size: int):
    """OS rank of each MANNA node and each VISA channel (deterministic;
    results do not depend on it).  The VISAs go to ranks 1.. (rank 0 runs
    the network model); with no more ranks than channels, rank 0 takes
    its share too, so the channels render in parallel."""
    node_rank = [(k * size) // n_nodes for k in range(n_nodes)]
    if size == 1:
        visa_rank = [0] * n_chan
    elif n_chan >= size:
        visa_rank = [(c + 1) % size for c in range(n_chan)]
    else:
        visa_rank = [1 + (c % (size - 1)) for c in range(n_chan)]
    return node_rank, visa_rank


def build_units(cfg: dict, views: list[str]):
    """The VISAs of a run ([manna.node.Unit]) and their names: one per view
    (system.decomposition = channels: named as the view), or each view's
    share of system.channels VISAs (tiles: the screen regions of a
    TILE_GRID, row by row; depth: node k feeds the view's VISA k mod n),
    named view.i."""
    nv, per = decomposition_layout(cfg)
    dec = cfg["system"]["decomposition"]
    if dec == "channels":
        return [Unit(v) for v in range(len(views))], list(views)
    w, h = int(cfg["display"]["width"]), int(cfg["display"]["height"])
    units, names = [], []
    for v, name in enumerate(views):
        for i in range(per):
            if dec == "tiles":
                cols, rws = TILE_GRID[per]
                cx, cy = i % cols, i // cols
                reg = (cx * w // cols, cy * h // rws, (cx + 1) * w // cols, (cy + 1) * h // rws)
                units.append(Unit(v, region=reg))
            else:
                units.append(Unit(v, share=(i, per)))
            names.append(f"{name}.{i}")
    return units, names


def _depth_result(vn, shade: bool) -> dict:
    """What a depth-compositing VISA sends rank 0: the pixels and scanline
    runs it wrote this frame (the compositing traffic), and for the image
    its written mask and z."""
    m = vn.written.reshape(vn.r.height, vn.r.width)
    runs = int(np.count_nonzero(m[:, 0])) + int(np.count_nonzero(m[:, 1:] & ~m[:, :-1]))
    out = {"pixels": int(np.count_nonzero(m)), "runs": runs, "z": None, "mask": None}
    if shade:
        out["z"] = pack_array(vn.zmem)
        out["mask"] = pack_array(vn.written)
    return out


def _check_depth(r, d, npix, shade):
    who = f"rank {r}"
    if not (isinstance(d, dict) and type(d.get("pixels")) is int and type(d.get("runs")) is int
            and 0 <= d["runs"] <= d["pixels"] <= npix):
        raise _bad(who, "depth-compositing result without valid pixel counts")
    out = {"pixels": d["pixels"], "runs": d["runs"]}
    if shade:
        z, m = unpack_array(d["z"], who), unpack_array(d["mask"], who)
        if z.dtype != np.uint32 or m.dtype != np.bool_ or z.shape != (npix,) or m.shape != (npix,):
            raise _bad(who, "depth-compositing z or mask of the wrong type or size")
        out["z"], out["written"] = z, m
    return out


IDLE_SLEEP_S = 0.0002       # polling interval of a rank waiting for the others

#: id(mesh) -> (the mesh, {(nodes, node): node_share}): the runs of a study
#: that share one mesh object (Run(mesh=...)) split it once; the entry goes
#: with the mesh.  The key is the scene's combined mesh: the single-mesh
#: form's own mesh, or a multi-object scene's concatenation, made afresh
#: for each manna.objects.Scene (so its shares never outlive their scene)
_SHARES: dict = {}


def _node_share(scene, n_nodes: int, k: int, faces):
    mesh = scene.mesh
    ent = _SHARES.get(id(mesh))
    if ent is None or ent[0]() is not mesh:
        ent = _SHARES[id(mesh)] = (weakref.ref(mesh), {})
        weakref.finalize(mesh, _SHARES.pop, id(mesh), None)
    per = ent[1]
    if (n_nodes, k) not in per:
        per[(n_nodes, k)] = node_share(mesh, faces, scene)
    return per[(n_nodes, k)]


class Run:
    """shade False: timing only (the VISAs compute no colour; studies that
    need no image).  mesh: the scene's mesh, if already loaded."""

    def __init__(self, cfg: dict, transport, shade: bool = True, mesh=None):
        if cfg["visa"]["rm_lazy"]:
            raise ConfigError("visa.rm_lazy: only `mannavisa render` computes lazy maps; a "
                              "distributed run computes each frame's map one frame ahead, "
                              "before the frame's triangles are known")
        self.cfg, self.tp = cfg, transport
        self.rank, self.size = transport.rank, transport.size
        self.scene = RunScene(cfg, mesh)
        self.mesh = self.scene.mesh
        self.chans = self.scene.chans           # the views (mono; left, right; ch0..3)
        self.names = self.scene.names
        self.lightings = self.scene.lightings
        sysc = cfg["system"]
        self.n_nodes = int(sysc["manna_nodes"])
        self.units, self.unames = build_units(cfg, self.names)
        self.decomposition = sysc["decomposition"]
        self.dedicated = sysc["setup"] == "dedicated"
        n_vis = len(self.units)
        self.node_rank, self.visa_rank = placement(self.n_nodes, n_vis, self.size)
        ranges = split_faces(len(self.mesh.faces), self.n_nodes)
        self.nodes = {k: MannaNode(k, ranges[k], self.mesh, cfg, self.scene.objects,
                                   _node_share(self.scene.objects, self.n_nodes, k, ranges[k])
                                   if mesh is not None else None)
                      for k in range(self.n_nodes) if self.node_rank[k] == self.rank}
        self.visas = {c: VisaNode(c, self.unames[c], cfg, self.lightings[self.names[u.view]], shade,
                                  region=u.region, capture_depth=u.share is not None)
                      for c, u in enumerate(self.units) if self.visa_rank[c] == self.rank}
        self.shade = shade
        self.topo = Topology.build(sysc["topology"], self.n_nodes, n_vis,
                                   nodes_per_cluster=int(sysc["nodes_per_cluster"]),
                                   grow=bool(sysc["grow_clusters"]))
        self.net = NetworkModel(self.topo, float(sysc["link_bandwidth"]), float(sysc["link_latency"]))
        self.layout = cfg["visa"]["paramset_layout"]
        self.rm_size = int(cfg["visa"]["rm_size"])
        # run totals (rank 0)
        self.frame_times = []
        self.link_bytes = {}
        self.link_busy = {}
        self.visa_busy = np.zeros(n_vis)
        self.visa_stall = np.zeros(n_vis)
        self.setup_busy = np.zeros(n_vis)         # dedicated setup processors
        self.t_set_ps = setupproc.ps_per_set(cfg["setup"]["sets_per_s"])
        self.compose_bytes = {}                   # depth compositing links: name -> bytes
        self.compose_busy = {}
        self.view_sets = 0                        # parameter sets MANNA made, each view once
        self.triangles = [[0] * len(TRIANGLE_KEYS) for _ in self.chans]   # per view: stats.TRIANGLE_KEYS
        self.manna_busy = np.zeros(self.n_nodes)
        self.per_frame = []
        self.wire_bytes = 0
        self.psets = 0
        self.pset_bytes = 0
        self.images = {}           # this rank's channels: the last frame's pictures
        self.routes_used = set()
        self._writer = None         # background PNG writer (thread), started on first use
        self._pending = []
        self.trace = None           # rank 0: a system.trace.Trace to fill, if tracing
        self._t_ps = 0              # virtual time at the start of the frame, ps
        self._links_seen = set()
        self.frames_done = 0        # frames finished (checkpoints: system/checkpoint.py)

    def _startup_rm(self):
        """Maps of frame 0 are computed and loaded before the first frame
        (start-up, not frame time): reported as startup_rm_entries, and as
        rm_loads of frame 0 (its first loads)."""
        self.startup_rm_entries = 0
        self.startup_loads = {ci: 0 for ci in range(len(self.units))}
        fs = self.scene.state(0)
        for ci, u in enumerate(self.units):
            ch = self.chans[u.view]
            for ld in fs.plans[ch.name].early:
                maps, computed = self.scene.maps(ch.name, ld, 0)
                self.startup_rm_entries += int(maps.size) if computed else 0
                self.startup_loads[ci] += ld.k
                if ci in self.visas:
                    self.visas[ci].r.load_rm(ld.slot, maps)
                    self.visas[ci].r.rm_entries_loaded = 0
            # the maps of frame 0's later phases too (kept, sent in frame 0)
            for ld in fs.plans[ch.name].inframe:
                maps, computed = self.scene.maps(ch.name, ld, 0)
                self.startup_rm_entries += int(maps.size) if computed else 0

    def _rm_jobs(self, f: int):
        """The maps the MANNA nodes send during frame f: each channel's
        phased loads of this frame and double-buffered loads of the next
        (manna.rmplan).  Each distinct map (one per set, or R, G, B of a
        set under coloured light) is computed by one node, the k-th
        distinct one of the frame by node k mod N, and sent from there to
        every channel that loads it.  Returns {node:
        jobs} and per channel the VISA's loads [(slot, phase, maps)]
        (phase -1: for the next frame) in the order the blocks are sent
        (by node, then in each node's send order)."""
        todo = [(f, "inframe")]
        if f + 1 < self.frames_total:
            todo.append((f + 1, "early"))
        jobs: dict[int, list] = {}
        loads = {ci: [] for ci in range(len(self.units))}
        owner: dict = {}
        for ci, u in enumerate(self.units):
            ch = self.chans[u.view]
            for g, which in todo:
                st = self.scene.state(g)
                lts = st.chan(ch.name).lightings
                for ld in getattr(st.plans[ch.name], which):
                    maps, computed = self.scene.maps(ch.name, ld, g)
                    lt = lts[ld.set_id]
                    for c in range(ld.k):        # R, G, B maps: one job each
                        key = (lt.key(), g, c)
                        k = owner.setdefault(key, len(owner) % self.n_nodes)
                        jobs.setdefault(k, []).append((ci, maps[c:c + 1], len(lt.dirs), key, computed))
                        loads[ci].append((k, len(jobs[k]), (ld.slot + c, ld.phase if which == "inframe"
                                                            else -1, 1)))
        for ci in loads:
            loads[ci] = [x[2] for x in sorted(loads[ci], key=lambda x: (x[0], x[1]))]
        return jobs, loads

    # ------------------------------------------------------------------
    def frame(self, f: int, out_dir=None):
        try:
            self._frame(f, out_dir)
        except BaseException:
            # images of earlier frames still being written are completed,
            # so --out holds whole frames only
            self._drain(raise_errors=False)
            raise
        self.frames_done = f + 1
        if f + 1 >= getattr(self, "frames_total", f + 1):
            self.flush()

    def flush(self):
        """Wait until every image handed to the writer is on disk."""
        self._drain(raise_errors=True)

    def _frame(self, f: int, out_dir=None):
        cfg = self.cfg
        _fault_hook(self.rank, f)
        if f == 0:
            self._startup_rm()
        fs = self.scene.state(f)
        # Maps: a frame whose maps fit in half the RM slots has them computed
        # (node 0) and sent during the previous frame into the VISA's other
        # bank, switched at the frame boundary; a frame with more is sent
        # its maps during itself, in material phases (manna.rmplan).  Same
        # decision on every rank.
        rm_jobs, rm_loads = self._rm_jobs(f)
        per_rank = [[] for _ in range(self.size)]
        rows = []
        ready = []
        manna_rows = []
        view_sets = []
        for k, node in sorted(self.nodes.items()):
            t = node.frame_table(f, fs.chans, fs.models, rm_jobs.get(k, ()), self.units)
            view_sets.append([k, [int(st["parameter_sets"]) for st in node.stats],
                              [[int(st.get(x, 0)) for x in TRIANGLE_KEYS] for st in node.stats]])
            # one envelope per RM block and per channel's parameter-set
            # stream; the link messages (batches) are listed inside it
            wire_len = np.zeros(len(t.seq), np.int64)
            for seq in sorted(t.rm_maps):
                ci = int(t.channel[seq])
                data = proto.encode_rm(f, ci, k, seq, t.rm_maps[seq])
                per_rank[self.visa_rank[ci]].append(data)
                wire_len[seq] = len(data)
            for ci in sorted(node.streams):
                out = node.streams[ci]
                bt = t.stream_batches(ci)
                phases = t.stream_phases(ci) if fs.chans[self.units[ci].view].n_phases > 1 else None
                data = proto.encode_psets(f, ci, k, int(bt[0, 0]), out.packed, self.layout, out.side, bt,
                                          phases)
                per_rank[self.visa_rank[ci]].append(data)
                wire_len[bt[0, 0]] = len(data)
            rows.append(np.stack([np.full(len(t.seq), k, np.int64), t.seq, t.channel, t.nbytes,
                                  t.count, t.is_rm.astype(np.int64), wire_len], 1))
            ready.append(t.ready)
            manna_rows.append([k, node.finish])
        bundles = [encode_envelope("bundle", self.rank, {"items": items}) for items in per_rank]
        self._idle()
        recv = self.tp.alltoall_bytes(bundles)
        desc = encode_envelope("descriptors", self.rank, {
            "rows": pack_array(np.concatenate(rows) if rows else np.zeros((0, 7), np.int64)),
            "ready": pack_array(np.concatenate(ready) if ready else np.zeros(0)),
            "manna": manna_rows, "view_sets": view_sets})
        gathered = self.tp.gather_bytes(desc, root=0)
        sched = plan = None
        # VISA side: decode everything first (all-or-nothing), then render
        if self.rank == 0:
            sched = self._network(f, gathered)
        elif self.visas:
            plan = self._decode_payloads(f, recv)
        self._idle()                      # every rank: a collective
        sched = decode_envelope(self.tp.bcast_bytes(sched, root=0), "schedule", "rank 0").body
        _check_schedule(sched, len(self.units))
        if self.visas and plan is None:
            plan = self._decode_payloads(f, recv)
        results = []
        if self.visas:
            deliveries = self._deliveries(f, sched, plan)
            need = composite_planes(cfg, self.names) if (out_dir is not None and self.rank != 0) else {}
            whole = self.decomposition != "channels"
            for c, vn in sorted(self.visas.items()):
                chs = fs.chans[self.units[c].view]
                if self.scene.objects.n_sets == 1:
                    vn.r.set_lighting(chs.lightings[0])       # follows the camera (path)
                    regs = None
                else:
                    regs = {}
                    for sid, slot in chs.slot.items():
                        regs.setdefault(chs.phase[sid], []).append((slot, chs.lightings[sid]))
                arr, is_rm, ref, start, count, streams, maps, phase, rm_order = deliveries[c]
                st = vn.frame_arrays(arr, is_rm, ref, start, count, streams, maps, phase=phase,
                                     rm_order=rm_order, loads=rm_loads[c], n_phases=chs.n_phases,
                                     regs=regs)
                if f == 0:
                    st["rm_loads"] += self.startup_loads[c]
                img = vn.r.image().copy()
                res = {"channel": c, "stats": st, "image": None, "planes": [],
                       "timeline": pack_array(vn.timeline)}
                if vn.capture_depth:
                    res["depth"] = _depth_result(vn, self.shade)
                if whole:
                    # a share of a view: rank 0 composes the view (_compose)
                    planes = [0, 1, 2] if self.shade else []
                else:
                    self.images[self.names[c]] = img
                    if out_dir is not None:
                        self._write(Path(out_dir) / image_name(f, self.names[c]), img)
                    planes = need.get(self.names[c], [])
                if planes:
                    res["image"] = np.ascontiguousarray(img[..., planes]).tobytes()
                    res["planes"] = list(planes)
                results.append(res)
        if self.rank != 0:
            # this rank's images of the frame are on disk before rank 0
            # hears the frame is done (complete frames only in --out)
            self._drain(raise_errors=True)
        self._idle()
        res = self.tp.gather_bytes(encode_envelope("result", self.rank, {"channels": results}), root=0)
        if self.rank == 0:
            self._collect(f, sched, res, out_dir)

    # -- run driver helpers ---------------------------------------------
    def _idle(self):
        """Wait for every rank without spinning: MPI's blocking collectives
        poll a core at full speed, which on a machine with fewer cores
        than ranks takes it from the rank doing the work."""
        comm = getattr(self.tp, "comm", None)
        if comm is None or self.size == 1 or not hasattr(comm, "Ibarrier"):
            return
        req = comm.Ibarrier()
        while not req.Test():
            time.sleep(IDLE_SLEEP_S)

    def _write(self, path: Path, img: np.ndarray):
        """Write a PNG in the background (zlib releases the GIL)."""
        if self._writer is None:
            self._writer = ThreadPoolExecutor(max_workers=1, thread_name_prefix="png")
        # keep only unfinished writes (a long run would otherwise hold every
        # frame's Future); a finished write's error surfaces here
        still = []
        for fut in self._pending:
            if not fut.done():
                still.append(fut)
            elif fut.exception() is not None:
                self._pending = still
                raise fut.exception()
        self._pending = still
        self._pending.append(self._writer.submit(write_png, path, img))

    def _drain(self, raise_errors: bool):
        err = None
        for fut in self._pending:
            try:
                fut.result()
            except BaseException as e:      # noqa: BLE001 - re-raised below
                err = err or e
        self._pending = []
        if err is not None and raise_errors:
            raise err

    def _decode_payloads(self, f, recv) -> dict:
        """Every ps_batch / rm_block this rank received, validated; a
        table of link messages (key = node << 24 | seq) -> stream, start,
        count or RM maps.  A later message with the same key replaces an
        earlier one."""
        streams, maps = [], []
        keys, kind, ref, start, count, phase = [], [], [], [], [], []
        for r, data in enumerate(recv):
            b = decode_envelope(data, "bundle", f"rank {r}").body
            for item in b["items"]:
                env = decode_envelope(item, sender_name=f"rank {r}")
                node = env.body["node"]
                what, body = proto.payload_of(env, f"manna node {node} (rank {r})",
                                              self.rm_size, self.layout)
                if not 0 <= node < (1 << 38):
                    continue            # cannot be any scheduled message
                if what == "rm":
                    key = (node << 24) | env.body["seq"]
                    if not 0 <= key < (1 << 63):
                        continue
                    keys.append(np.array([key], np.int64))
                    kind.append(np.ones(1, bool))
                    ref.append(np.array([len(maps)], np.int64))
                    start.append(np.zeros(1, np.int64))
                    count.append(np.zeros(1, np.int64))
                    phase.append(np.zeros(1, np.int64))
                    maps.append(body["maps"])
                else:
                    bt = body.batches
                    keys.append((node << 24) | bt[:, 0])
                    kind.append(np.zeros(len(bt), bool))
                    ref.append(np.full(len(bt), len(streams), np.int64))
                    start.append(bt[:, 1])
                    count.append(bt[:, 2])
                    phase.append(np.zeros(len(bt), np.int64) if body.phases is None else body.phases)
                    streams.append(body)
        cat = (lambda x, dt: np.concatenate(x) if x else np.zeros(0, dt))
        keys = cat(keys, np.int64)
        # last occurrence of each key
        uk, rev = np.unique(keys[::-1], return_index=True)
        last = len(keys) - 1 - rev
        return {"keys": uk, "entry": last, "is_rm": cat(kind, bool), "ref": cat(ref, np.int64),
                "start": cat(start, np.int64), "count": cat(count, np.int64),
                "phase": cat(phase, np.int64), "streams": streams, "maps": maps}

    def _deliveries(self, f, sched, plan) -> dict:
        """Per local channel: the scheduled messages in schedule order as
        (arrival, is_rm, stream, start, count) columns, the streams,
        {delivery index: RM maps}, each batch's RM phase and {delivery
        index: the RM block's place in its node's send order}; every
        channel is checked before any renders."""
        out = {}
        uk = plan["keys"]
        for c in sorted(self.visas):
            ids = unpack_array(sched["channels"][c][0], "rank 0")
            arr = unpack_array(sched["channels"][c][1], "rank 0")
            n = min(len(ids), len(arr))
            ids, arr = ids[:n], np.asarray(arr[:n], np.float64)
            pos = np.searchsorted(uk, ids)
            hit = pos < len(uk)
            hit[hit] = uk[pos[hit]] == ids[hit]
            if not hit.all():
                i = int(ids[np.argmin(hit)])
                raise WireError(f"frame {f}: no payload for message {i & 0xFFFFFF} of "
                                f"manna node {i >> 24} (channel {self.unames[c]}): "
                                f"descriptor and payload disagree")
            e = plan["entry"][pos]
            is_rm = plan["is_rm"][e]
            ref = plan["ref"][e]
            rm_i = np.nonzero(is_rm)[0]
            maps = {int(i): plan["maps"][int(ref[i])] for i in rm_i}
            rm_order = {int(i): k for k, i in enumerate(rm_i[np.argsort(ids[rm_i], kind="stable")])}
            out[c] = (arr, is_rm, ref, plan["start"][e], plan["count"][e], plan["streams"], maps,
                      plan["phase"][e], rm_order)
        return out

    def _network(self, f, gathered) -> bytes:
        rows, ready, manna = [], [], []
        view_sets = 0
        for r, data in enumerate(gathered):
            b = decode_envelope(data, "descriptors", f"rank {r}").body
            rw, rd = unpack_array(b["rows"], f"rank {r}"), unpack_array(b["ready"], f"rank {r}")
            _check_descriptors(r, rw, rd, b["manna"], b.get("view_sets"), self.n_nodes,
                               len(self.units), len(self.chans))
            view_sets += sum(sum(x[1]) for x in b["view_sets"])
            for x in b["view_sets"]:       # where each view's triangles went
                for v, c in enumerate(x[2]):
                    self.triangles[v] = [a + n for a, n in zip(self.triangles[v], c)]
            rows.append(rw)
            ready.append(rd)
            manna.extend(b["manna"])
        rows = np.concatenate(rows) if rows else np.zeros((0, 7), np.int64)
        ready = np.concatenate(ready) if ready else np.zeros(0)
        order = np.lexsort((rows[:, 1], rows[:, 0]))
        rows, ready = rows[order], ready[order]
        ids = (rows[:, 0] << 24) | rows[:, 1]
        node_names = np.array([f"manna{k}" for k in range(self.n_nodes)], object)
        visa_names = np.array([f"visa{c}" for c in range(len(self.units))], object)
        msgs = {"msg_id": ids, "src": node_names[rows[:, 0]].tolist(),
                "dst": visa_names[rows[:, 2]].tolist(), "nbytes": rows[:, 3],
                "ready_time": ready, "order_key": rows[:, :2], "src_id": rows[:, 0], "dst_id": rows[:, 2]}
        res = self.net.simulate(msgs) if len(rows) else None
        # the link's deliveries; with dedicated setup processors, the batches
        # reach the VISA when set up (RM blocks go past to the RM memories)
        arrive = np.asarray(res.delivery, np.float64) if res is not None else np.zeros(0)
        self._frame_setup = {}
        if self.dedicated and res is not None:
            arrive = arrive.copy()
            dl_ps = np.rint(arrive * 1e12).astype(np.int64)
            for c in range(len(self.units)):
                sel = np.nonzero((rows[:, 2] == c) & (rows[:, 5] == 0))[0]
                sel = sel[np.argsort(dl_ps[sel], kind="stable")]     # FIFO, ties in send order
                st_ps, en_ps = setupproc.schedule(dl_ps[sel], rows[sel, 4], self.t_set_ps)
                arrive[sel] = en_ps * 1e-12
                self._frame_setup[c] = (sel, st_ps, en_ps)
        chans = []
        for c in range(len(self.units)):
            if res is None:
                chans.append([pack_array(np.zeros(0, np.int64)), pack_array(np.zeros(0))])
                continue
            sel = rows[:, 2] == c
            chans.append([pack_array(ids[sel]), pack_array(arrive[sel])])
        links = []
        if res is not None:
            busy = res.link_busy
            for n in self.net.link_names:
                links.append([n, int(res.link_bytes[n]), float(busy[n])])
        self._frame_rows = rows
        self._frame_ready = ready
        self._frame_manna = manna
        self._frame_net = res
        self._frame_view_sets = view_sets
        net_end = float(res.end_time) if res else 0.0
        return encode_envelope("schedule", 0, {"channels": chans, "links": links, "net_end": net_end})

    def _collect(self, f, sched, res, out_dir):
        chst = {}
        parts = {}
        timelines = {}
        depth = {}
        d = self.cfg["display"]
        h, w = int(d["height"]), int(d["width"])
        rows = self._frame_rows
        n_vis = len(self.units)
        delivered = {c: np.nonzero(rows[:, 2] == c)[0] for c in range(n_vis)}
        for r, data in enumerate(res):
            body = decode_envelope(data, "result", f"rank {r}").body
            _check_result(r, body, n_vis, h * w)
            for c in body["channels"]:
                ci = c["channel"]
                tl = unpack_array(c["timeline"], f"rank {r}")
                _check_timeline(r, tl, len(delivered[ci]))
                timelines[ci] = tl
                chst[ci] = c["stats"]
                if c.get("image") is not None:
                    parts[ci] = (c["planes"], np.frombuffer(c["image"], np.uint8).reshape(
                        h, w, len(c["planes"])))
                if self.units[ci].share is not None:
                    depth[ci] = _check_depth(r, c.get("depth"), h * w, self.shade)
        comp = self._composite_timing(chst, depth)
        manna_end = max((m[1] for m in self._frame_manna), default=0.0)
        visa_end = max((s["end_s"] for s in chst.values()), default=0.0)
        comp_end = comp["end_ps"] / 1e12
        t = max(manna_end, visa_end, sched["net_end"], comp_end)
        self.frame_times.append(t)
        for k, fin in self._frame_manna:
            self.manna_busy[k] += fin
        for c, s in chst.items():
            self.visa_busy[c] += s["busy_s"]
            self.visa_stall[c] += s["fb_stall_s"]
        for name, b, busy in sched["links"]:
            self.link_bytes[name] = self.link_bytes.get(name, 0) + b
            self.link_busy[name] = self.link_busy.get(name, 0.0) + busy
        fr_setup = {}
        for c, (sel, st_ps, en_ps) in self._frame_setup.items():
            fr_setup[c] = float(int((en_ps - st_ps).sum()) / 1e12)
            self.setup_busy[c] += fr_setup[c]
        for name, (nb, busy_ps) in comp["links"].items():
            self.compose_bytes[name] = self.compose_bytes.get(name, 0) + nb
            self.compose_busy[name] = self.compose_busy.get(name, 0.0) + busy_ps / 1e12
        is_pset = rows[:, 5] == 0
        n_psets = int(rows[is_pset, 4].sum())
        self.psets += n_psets
        self.view_sets += self._frame_view_sets
        self.pset_bytes += int(rows[is_pset, 3].sum())
        self.wire_bytes += int(rows[:, 6].sum())
        # the frame's own utilisations and bottleneck (stats() gives the run's)
        fr_link = max((busy for _, _, busy in sched["links"]), default=0.0) / t if t > 0 else 0.0
        fr_visa = max((s["busy_s"] for s in chst.values()), default=0.0) / t if t > 0 else 0.0
        fr_manna = manna_end / t if t > 0 else 0.0
        fr_v = [{"busy": st["busy_s"] / t, "fb_stall": st["fb_stall_s"] / t} if t > 0 else
                {"busy": 0.0, "fb_stall": 0.0} for st in chst.values()]
        cand = {"link": fr_link, "visa": fr_visa, "manna": fr_manna,
                "setup": (max(fr_setup.values(), default=0.0) / t if t > 0 else 0.0)
                if self.dedicated else None,
                "compositing": (max((b for _, b in comp["links"].values()), default=0) / 1e12 / t
                                if t > 0 else 0.0) if self.decomposition == "depth" else None}
        # the frame's timeline: where its time went, and the trace
        link_dlv = self._frame_net.delivery if self._frame_net is not None else np.zeros(0)
        fr = RunFrame(rows, self._frame_ready, self._frame_manna, self._frame_net, timelines,
                      delivered, self.unames, link_dlv, self._frame_setup, comp)
        split = fr.split({c: to_ps(s["fb_stall_s"]) for c, s in chst.items()})
        if self.trace is not None and self.trace.traced(f):
            fr.trace(self.trace, f, self._t_ps, self._links_seen, split)
            if f + 1 == self.trace.frames.stop:
                trace_end(self.trace, self._t_ps + fr.end, self._links_seen)
        self._t_ps += fr.end
        self.per_frame.append({"frame": f, "virtual_time_s": t, "parameter_sets": n_psets,
                               "rm_entries": int(rows[~is_pset, 4].sum()),
                               "rm_loads": int(sum(s.get("rm_loads", 0) for s in chst.values())),
                               "link_bytes": int(rows[:, 3].sum()),
                               "bottleneck": bottleneck(cand, fr_v, n_psets > 0),
                               "time_by_resource_s": {k: v / 1e12 for k, v in split.items()},
                               "channels": {self.unames[c]: {k: v for k, v in s.items()}
                                            for c, s in sorted(chst.items())}})
        if self.decomposition != "channels" and self.shade:
            self._compose(f, parts, depth, out_dir)
        if out_dir is None:
            return
        # each channel's own image was written by the rank that renders it;
        # the composite from the planes it needs
        out = Path(out_dir)
        need = composite_planes(self.cfg, self.names)
        if not need:
            return
        planes = {}
        for c, name in enumerate(self.names):
            if name not in need:
                continue
            if name in self.images and (c in self.visas or self.decomposition != "channels"):
                planes[name] = {p: self.images[name][..., p] for p in need[name]}
            else:
                got, arr = parts[c]
                planes[name] = {p: arr[..., i] for i, p in enumerate(got)}
        kind, comp_img = composite(self.cfg, self.names, planes)
        self._write(out / image_name(f, kind), comp_img)

    def _composite_timing(self, chst, depth) -> dict:
        """Depth compositing (sort-last): every other VISA of a view sends
        the colour and z of the pixels it wrote (runs per scanline,
        visa.fixedpoint COMPOSE_*) over the crossbar to the view's first
        VISA, which merges them by z as they come.  That VISA's input link
        takes the senders one after the other, in the order they finish
        (ties: by VISA), once it has finished its own triangles; the merge
        (a z compare and write per pixel, t_pixel) keeps up with the link,
        so the view is done a pixel after the last byte arrives.  Returns
        {"end_ps", "links": {name: (bytes, busy ps)}, "sends": [(sender,
        receiver, start ps, end ps, bytes, pixels)]}; a link is named by
        its senders and receiver, e.g. visa1,visa2,visa3->visa0."""
        out = {"end_ps": 0, "links": {}, "sends": []}
        if self.decomposition != "depth":
            return out
        bw = float(self.cfg["system"]["link_bandwidth"])
        lat = to_ps(2 * float(self.cfg["system"]["link_latency"]))     # VISA -> crossbar -> VISA
        t_pix = to_ps(float(self.cfg["visa"]["t_pixel"]))
        for v in range(len(self.chans)):
            us = [c for c, u in enumerate(self.units) if u.view == v]
            c0, senders = us[0], us[1:]
            free = to_ps(chst[c0]["end_s"])
            order = sorted(senders, key=lambda c: (to_ps(chst[c]["end_s"]), c))
            end = free
            tot_b = busy = 0
            for c in order:
                px, runs = depth[c]["pixels"], depth[c]["runs"]
                nb = px * fx.COMPOSE_PIXEL_BYTES + runs * fx.COMPOSE_RUN_BYTES
                start = max(to_ps(chst[c]["end_s"]), free)
                free = start + (lat + int(round(nb / bw * 1e12)) if nb else 0)
                out["sends"].append((c, c0, start, free, nb, px))
                tot_b, busy = tot_b + nb, busy + (free - start)
                end = free + (t_pix if nb else 0)
            if senders:      # the compositing VISA's one input link carries them all
                out["links"][f"{','.join(f'visa{c}' for c in senders)}->visa{c0}"] = (tot_b, busy)
            out["end_ps"] = max(out["end_ps"], end if senders else 0)
        return out

    def _compose(self, f, parts, depth, out_dir):
        """One image per view from its VISAs' (rank 0): tiles put each
        region together; depth takes at each pixel the nearest of the VISAs
        that wrote it (equal z: the VISA of the lower share, i.e. the lower
        index, wins; a single VISA keeps the triangle drawn first); where
        none wrote, the background."""
        for v, name in enumerate(self.names):
            us = [c for c, u in enumerate(self.units) if u.view == v]
            imgs = [parts[c][1] for c in us]
            if self.decomposition == "tiles":
                img = np.empty_like(imgs[0])
                for c, im in zip(us, imgs):
                    x0, y0, x1, y1 = self.units[c].region
                    img[y0:y1, x0:x1] = im[y0:y1, x0:x1]
            else:
                hw = imgs[0].shape[:2]
                z = np.stack([np.where(depth[c]["written"], depth[c]["z"], np.uint32(0xFFFFFFFF))
                              .reshape(hw) for c in us])
                win = np.argmin(z, axis=0)           # first minimum: the lower index
                img = np.take_along_axis(np.stack(imgs), win[None, :, :, None], 0)[0]
            self.images[name] = img
            if out_dir is not None:
                self._write(Path(out_dir) / image_name(f, name), img)

    # -- checkpoints (system/checkpoint.py) --------------------------------
    def roles(self) -> dict:
        """This rank's stateful roles, {kind: {id: object}}; each has
        snapshot() / restore() and is saved by id, not by rank."""
        return {"manna": self.nodes, "visa": self.visas}

    def snapshot(self) -> dict:
        """The run's own state at a frame boundary: the frames done (the
        scene's RM plans and map memo are replayed from them on restore)
        and the totals rank 0 keeps for stats.json."""
        return {"frames_done": int(self.frames_done),
                "startup_rm_entries": int(self.startup_rm_entries),
                "startup_loads": [int(self.startup_loads[c]) for c in range(len(self.units))],
                "frame_times": list(self.frame_times), "link_bytes": dict(self.link_bytes),
                "link_busy": dict(self.link_busy), "visa_busy": self.visa_busy,
                "visa_stall": self.visa_stall, "manna_busy": self.manna_busy,
                "per_frame": self.per_frame, "wire_bytes": int(self.wire_bytes),
                "psets": int(self.psets), "pset_bytes": int(self.pset_bytes),
                "view_sets": int(self.view_sets), "triangles": self.triangles, "setup_busy": self.setup_busy,
                "compose_bytes": dict(self.compose_bytes), "compose_busy": dict(self.compose_busy)}

    def restore(self, s: dict) -> None:
        n = s["frames_done"]
        if type(n) is not int or not 0 < n <= self.frames_total:
            raise ValueError(f"frames done: saved {n!r}")
        # The scene's RM slot plans and map memo are what frames 0..n-1 made
        # of them: the same calls, in the same order, make them again
        # (manna.rmplan plans frames in order; the memo keeps what the
        # last two frames used).  The VISA's RM memories come with its role.
        self._startup_rm()
        for g in range(n):
            self.scene.state(g)
            self._rm_jobs(g)
        self.frames_done = n
        loads = s["startup_loads"]
        if len(loads) != len(self.units):
            raise ValueError("RM start-up loads: saved for another channel count")
        self.startup_loads = dict(enumerate(int(x) for x in loads))
        self.startup_rm_entries = s["startup_rm_entries"]
        for k in ("frame_times", "link_bytes", "link_busy", "per_frame", "wire_bytes", "psets",
                  "pset_bytes", "view_sets", "triangles", "compose_bytes", "compose_busy"):
            setattr(self, k, s[k])
        for k in ("visa_busy", "visa_stall", "manna_busy", "setup_busy"):
            copy_into(getattr(self, k), s[k], k)

    # ------------------------------------------------------------------
    def stats(self) -> dict:
        total = float(sum(self.frame_times))
        frac = (lambda x: float(x / total) if total > 0 else 0.0)
        # bytes charged per parameter set (with any extension record); with
        # the dedicated setup processor, per triangle's vertex and index records
        rs = (self.pset_bytes // self.psets) if self.psets else paramset.record_size(self.layout)
        links = []
        for n in self.net.link_names:
            b = self.link_bytes.get(n, 0)
            links.append({"name": n, "bytes": int(b), "utilization": frac(self.link_busy.get(n, 0.0))})
        visa = [{"channel": self.unames[c], "busy": frac(self.visa_busy[c]),
                 "fb_stall": frac(self.visa_stall[c])} for c in range(len(self.units))]
        manna = [{"node": k, "busy": frac(self.manna_busy[k])} for k in range(self.n_nodes)]
        u_link = max((l["utilization"] for l in links), default=0.0)
        u_visa = max((v["busy"] for v in visa), default=0.0)
        u_manna = max((m["busy"] for m in manna), default=0.0)
        compose = [{"name": n, "bytes": int(self.compose_bytes[n]),
                    "utilization": frac(self.compose_busy[n])} for n in sorted(self.compose_bytes)]
        cand = {"link": u_link, "visa": u_visa, "manna": u_manna,
                "setup": max((frac(b) for b in self.setup_busy), default=0.0) if self.dedicated else None,
                "compositing": max((c["utilization"] for c in compose), default=0.0)
                if self.decomposition == "depth" else None}
        bott = bottleneck(cand, visa, self.psets > 0)
        used = self.topo.used_switches([self.topo.route(f"manna{k}", f"visa{c}")
                                        for k in range(self.n_nodes) for c in range(len(self.units))])
        return {
            "frames": len(self.frame_times),
            "virtual_time_s": self.frame_times,
            "triangles": {ch.name: dict(zip(TRIANGLE_KEYS, (int(n) for n in self.triangles[v])))
                          for v, ch in enumerate(self.chans)},
            "polygons_per_s": self.view_sets / total if total > 0 else 0.0,
            "parameter_sets": int(self.psets),
            "parameter_set_bytes": rs,
            "bottleneck": bott,
            "utilization": cand,
            "links": links,
            "visa": visa,
            "manna": manna,
            "architecture": {
                "setup": "dedicated" if self.dedicated else "manna",
                "setup_sets_per_s": float(self.cfg["setup"]["sets_per_s"]) if self.dedicated else None,
                "setup_busy": [frac(b) for b in self.setup_busy] if self.dedicated else None,
                "link_bytes_per_triangle": (self.pset_bytes / self.psets) if self.psets else None,
                "decomposition": self.decomposition,
                "views": list(self.names),
                "visas_per_view": len(self.units) // len(self.chans),
                "polygons": int(self.view_sets),
                "overlap": (self.psets / self.view_sets) if self.view_sets else None,
                "compositing_links": compose,
            },
            "wire_bytes": int(self.wire_bytes),
            "switches": {"total": len(self.topo.switches),
                         "simulated": len(used), "topology": self.topo.kind},
            "startup_rm_entries": int(self.startup_rm_entries),
            "rm_entries_computed": int(sum(fr["rm_entries"] for fr in self.per_frame)),
            "per_frame": self.per_frame,
        }


def run(cfg: dict, transport, frames: int = 1, out_dir=None, progress=None, trace=None,
        shade: bool = True, mesh=None, checkpoints=None):
    """Run `frames` frames; returns (stats, Run) on rank 0, (None, Run) elsewhere.
    progress: rank 0 calls progress(frames done, virtual s, wall s) after
    each frame (True: a progress.FrameProgress bar); trace: a
    system.trace.Trace rank 0 fills with the traced frames; shade, mesh:
    as for Run; checkpoints: a system.checkpoint.Checkpointer (writes
    checkpoints, or resumes from one)."""
    t0 = time.perf_counter()
    r = Run(cfg, transport, shade, mesh)
    r.frames_total = frames
    first = checkpoints.start(r) if checkpoints is not None else 0
    bar = None
    if transport.rank != 0:
        progress = None
    elif progress is True:
        progress = bar = FrameProgress(frames)
    if transport.rank == 0:
        r.trace = trace
    try:
        for f in range(first, frames):
            r.frame(f, out_dir)
            if checkpoints is not None:
                checkpoints.after_frame(r, f)
            if progress:
                progress(f + 1, float(sum(r.frame_times)), time.perf_counter() - t0)
    finally:
        if bar is not None:
            bar.close()
    r.flush()
    if transport.rank == 0:
        return r.stats(), r
    return None, r
