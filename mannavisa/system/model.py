"""The system model: MANNA nodes -> crossbar network -> setup processors ->
VISA units -> compositing, frame by frame, in virtual time.  It knows no
processes: no MPI, no transport, no wire.  The executor (system/run.py)
places its roles (the MANNA nodes, the network, each VISA) on processes
and carries their records (system/records.py) between them; `frame(f)`
below runs one whole frame in this process.

Synchronisation (why the virtual times are exact and deterministic):
within a frame, causality runs one way only, MANNA -> network -> VISA
(the VISA input FIFO absorbs a frame, so nothing flows back), and frames
are separated by end-of-frame barriers (buffer swap).  Each frame is one
conservative window: (1) every MANNA node computes its messages and their
ready times from the cost model, independently of placement; (2) the
network role runs the network model (a sequential DES keyed by time,
priority and sequence) over all of the frame's messages, which are
complete, so no event can arrive late; (3) each VISA consumes its
deliveries in arrival order; (4) the frame is collected: compositing,
the views assembled, the frame's record.  No step depends on which
process hosts a role or on wall-clock order, so images and times are
identical for any process count and for --embedded.
"""
from __future__ import annotations

import weakref

import numpy as np

from simtime import TICKS_PER_S, to_seconds, to_ticks, to_ticks_array

from manna.node import MannaNode, node_share, split_faces
from network.errors import WireError
from network.model.links import NetworkModel
from network.model.topology import Topology
from visa import paramset, setupproc
from visa.node import VisaNode
from visa.shading import METHODS
from visa.state import copy_into

from ..errors import ConfigError
from ..stats import TRIANGLE_KEYS, bottleneck
from . import alone
from .frames import RunScene
from .records import (Delivery, FrameRecord, LinkMessages, NodeFinish, Schedule, UnitResult, local_items,
                      payload_table)
from .trace import RunFrame, trace_end
from .units import assemble, build_units, compositing_sends, depth_part

#: id(mesh) -> (the mesh, {(nodes, node): node_share}): the runs of a study
#: that share one mesh object (mesh=...) split it once; the entry goes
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


#: what the model times (SystemModel(timing=...)), each with its meaning
SYSTEM, VISA_ALONE = "system", "visa"
TIMINGS = {
    SYSTEM: "the whole machine in virtual time: the MANNA nodes' compute, the crossbar's transfers, "
            "the dedicated setup processors, the VISA units and depth compositing (`mannavisa run`)",
    VISA_ALONE: "the VISA units alone (`mannavisa render`): MANNA's compute, the network's transfers, "
                "the setup processors and compositing take no time, so each VISA unit has its "
                "frame's parameter sets at its frame start; reflectance maps are loaded at the "
                "frame's start, or charged before their material phase (system/alone.py)",
}


#: which reflectance maps the VISAs load (SystemModel(rm_maps=...))
RM_MAPS = {
    "always": "every view's maps, whatever the shading method (what render and run model)",
    "if-used": "only for a shading method whose kernel branch reads them (VISA_ALONE only: "
               "the accuracy study)",
}


class SystemModel:
    """The whole machine of a resolved config.  shade False: timing only
    (the VISAs compute no colour; studies that need no image).  mesh: the
    scene's mesh, if already loaded (its node shares are kept for the
    runs that share it).  timing: what is timed, one of TIMINGS; rm_maps:
    one of RM_MAPS; lazy: compute only the map cells a frame's triangles
    can address (None: visa.rm_lazy; VISA_ALONE only, for a method that
    reads the maps)."""

    def __init__(self, cfg: dict, shade: bool = True, mesh=None, frames: int = 1, timing: str = SYSTEM,
                 rm_maps: str = "always", lazy: bool | None = None):
        if timing not in TIMINGS:
            raise ValueError(f"timing: one of {', '.join(TIMINGS)}, got {timing!r}")
        if rm_maps not in RM_MAPS or (rm_maps != "always" and timing != VISA_ALONE):
            raise ValueError(f"rm_maps: {rm_maps!r} with timing {timing!r}")
        self.timing = timing
        uses_rm = METHODS[cfg["visa"]["shading"]].uses_rm
        self.load_maps = shade and (rm_maps == "always" or uses_rm)
        # a lazy map needs the frame's triangles first: the VISA alone only
        self.lazy = bool(cfg["visa"]["rm_lazy"] if lazy is None else lazy) and timing == VISA_ALONE \
            and shade and uses_rm
        if cfg["visa"]["rm_lazy"] and timing == SYSTEM:
            raise ConfigError("visa.rm_lazy: only `mannavisa render` computes lazy maps; a "
                              "distributed run computes each frame's map one frame ahead, "
                              "before the frame's triangles are known")
        self.cfg, self.shade, self.frames_total = cfg, shade, frames
        self._shared_mesh = mesh is not None
        # a lazy map is computed (and loaded) every frame
        self.scene = RunScene(cfg, mesh, every_frame=True if self.lazy else None)
        self.mesh = self.scene.mesh
        self.views = self.scene.chans           # the views (mono; left, right; ch0..3)
        self.names = self.scene.names
        sysc = cfg["system"]
        self.n_nodes = int(sysc["manna_nodes"])
        self.units, self.unames = build_units(cfg, self.names)
        self.decomposition = sysc["decomposition"]
        self.dedicated = sysc["setup"] == "dedicated"
        self.ranges = split_faces(len(self.mesh.faces), self.n_nodes)
        n_vis = len(self.units)
        self.topo = Topology.build(sysc["topology"], self.n_nodes, n_vis,
                                   nodes_per_cluster=int(sysc["nodes_per_cluster"]),
                                   grow=bool(sysc["grow_clusters"]), visa_ports=sysc["visa_ports"])
        self.net = NetworkModel(self.topo, float(sysc["link_bandwidth"]), float(sysc["link_latency"]))
        self.layout = cfg["visa"]["paramset_layout"]
        self.rm_size = int(cfg["visa"]["rm_size"])
        self.t_set_ps = setupproc.ps_per_set(cfg["setup"]["sets_per_s"])
        d = cfg["display"]
        self.shape = (int(d["height"]), int(d["width"]))
        # run totals (the collecting role)
        self.frame_times = []
        self.link_bytes, self.link_busy = {}, {}
        self.visa_busy, self.visa_stall = np.zeros(n_vis), np.zeros(n_vis)
        self.setup_busy = np.zeros(n_vis)         # dedicated setup processors
        self.compose_bytes, self.compose_busy = {}, {}   # depth compositing links: name -> bytes, s
        self.view_sets = 0                        # parameter sets MANNA made, each view once
        self.triangles = [[0] * len(TRIANGLE_KEYS) for _ in self.views]   # per view: stats.TRIANGLE_KEYS
        self.manna_busy = np.zeros(self.n_nodes)
        self.per_frame = []
        self.wire_bytes = self.psets = self.pset_bytes = 0
        self.trace = None           # a system.trace.Trace to fill, if tracing
        self._t_ps = 0              # virtual time at the start of the frame, ps
        self._links_seen = set()
        self.frames_done = 0        # frames finished (checkpoints: system/checkpoint.py)
        self.startup_rm_entries = 0
        self.startup_loads = {ci: 0 for ci in range(n_vis)}
        self.alone_clock = {}       # VISA_ALONE: each unit's running clock, ticks

    # -- roles -------------------------------------------------------------
    def make_node(self, k: int) -> MannaNode:
        share = _node_share(self.scene.objects, self.n_nodes, k, self.ranges[k]) if self._shared_mesh else None
        return MannaNode(k, self.ranges[k], self.mesh, self.cfg, self.scene.objects, share)

    def make_nodes(self) -> dict:
        """{node id: MannaNode}: every MANNA node of the frame (under
        VISA_ALONE, the untimed nodes of system/alone.py)."""
        if self.timing == VISA_ALONE:
            return alone.alone_nodes(self)
        return {k: self.make_node(k) for k in range(self.n_nodes)}

    def make_visa(self, c: int, capture: bool = False) -> VisaNode:
        """Unit c's VISA; capture: keep each frame's written pixels and z
        (visa.node.VisaNode.capture_depth) even where not composited."""
        u = self.units[c]
        return VisaNode(c, self.unames[c], self.cfg, self.scene.lightings[self.names[u.view]], self.shade,
                        region=u.region, capture_depth=capture or u.share is not None)

    # -- reflectance maps ----------------------------------------------------
    def startup_rm(self, visas: dict):
        """Maps of frame 0 are computed and loaded before the first frame
        (start-up, not frame time): reported as startup_rm_entries, and as
        rm_loads of frame 0 (its first loads).  visas: the VISAs of this
        process, {unit: VisaNode}, which load them."""
        self.startup_rm_entries = 0
        self.startup_loads = {ci: 0 for ci in range(len(self.units))}
        fs = self.scene.state(0)
        for ci, u in enumerate(self.units):
            ch = self.views[u.view]
            for ld in fs.plans[ch.name].early:
                maps, computed = self.scene.maps(ch.name, ld, 0)
                self.startup_rm_entries += int(maps.size) if computed else 0
                self.startup_loads[ci] += ld.k
                if ci in visas:
                    visas[ci].r.load_rm(ld.slot, maps)
                    visas[ci].r.rm_entries_loaded = 0
            # the maps of frame 0's later phases too (kept, sent in frame 0)
            for ld in fs.plans[ch.name].inframe:
                maps, computed = self.scene.maps(ch.name, ld, 0)
                self.startup_rm_entries += int(maps.size) if computed else 0

    def rm_jobs(self, f: int):
        """The maps the MANNA nodes send during frame f: each unit's
        phased loads of this frame and double-buffered loads of the next
        (manna.rmplan).  Each distinct map (one per set, or R, G, B of a
        set under coloured light) is computed by one node, the k-th
        distinct one of the frame by node k mod N, and sent from there to
        every unit that loads it.  Returns {node: jobs} and per unit the
        VISA's loads [(slot, phase, maps)] (phase -1: for the next frame)
        in the order the blocks are sent (by node, then in each node's
        send order).  The same on every process."""
        todo = [(f, "inframe")]
        if f + 1 < self.frames_total:
            todo.append((f + 1, "early"))
        jobs: dict[int, list] = {}
        loads = {ci: [] for ci in range(len(self.units))}
        owner: dict = {}
        for ci, u in enumerate(self.units):
            ch = self.views[u.view]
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

    # -- one frame, role by role -----------------------------------------------
    def manna_frame(self, f: int, node: MannaNode, rm_jobs: dict):
        """Node's frame: its message table (manna.node.MessageTable; the
        payloads are node.streams and the table's rm_maps) and NodeFinish."""
        fs = self.scene.state(f)
        t = node.frame_table(f, fs.chans, fs.models, rm_jobs.get(node.id, ()), self.units)
        return t, NodeFinish(node.id, node.finish, [int(st["parameter_sets"]) for st in node.stats],
                             [[int(st.get(x, 0)) for x in TRIANGLE_KEYS] for st in node.stats])

    def network_frame(self, f: int, msgs: LinkMessages, finish: list) -> Schedule:
        """The network role: every link message of the frame through the
        crossbar model (and, with dedicated setup processors, through each
        VISA's setup processor); remembers the frame for collect()."""
        msgs = msgs.sorted()
        ids = msgs.ids
        node_names = np.array([f"manna{k}" for k in range(self.n_nodes)], object)
        visa_names = np.array([f"visa{c}" for c in range(len(self.units))], object)
        net_in = {"msg_id": ids, "src": node_names[msgs.node].tolist(),
                  "dst": visa_names[msgs.unit].tolist(), "nbytes": msgs.nbytes,
                  "ready_ticks": msgs.ready_ticks, "order_key": np.stack([msgs.node, msgs.seq], 1),
                  "src_id": msgs.node, "dst_id": msgs.unit}
        res = self.net.simulate(net_in) if len(msgs) else None
        # the link's deliveries; with dedicated setup processors, the batches
        # reach the VISA when set up (RM blocks go past to the RM memories)
        dl_ps = np.asarray(res.delivery_ticks, np.int64) if res is not None else np.zeros(0, np.int64)
        arrive = dl_ps
        setup = {}
        if self.dedicated and res is not None:
            arrive = dl_ps.copy()
            for c in range(len(self.units)):
                sel = np.nonzero((msgs.unit == c) & ~msgs.is_rm)[0]
                sel = sel[np.argsort(dl_ps[sel], kind="stable")]     # FIFO, ties in send order
                st_ps, en_ps = setupproc.schedule(dl_ps[sel], msgs.count[sel], self.t_set_ps)
                arrive[sel] = en_ps
                setup[c] = (sel, st_ps, en_ps)
        arrivals = []
        for c in range(len(self.units)):
            if res is None:
                arrivals.append((np.zeros(0, np.int64), np.zeros(0, np.int64)))
                continue
            sel = msgs.unit == c
            arrivals.append((ids[sel], arrive[sel]))
        links = [(n, int(res.link_bytes[n]), int(res.link_busy_ticks[n])) for n in self.net.link_names] \
            if res is not None else []
        self._frame = {"msgs": msgs, "finish": finish, "net": res, "setup": setup}
        return Schedule(arrivals, links, int(res.end_ticks) if res else 0)

    def deliveries(self, f: int, sched: Schedule, units, payloads: dict) -> dict:
        """Per unit of `units`: the scheduled messages in schedule order as
        a Delivery.  payloads: the messages this process received,
        {"keys": sorted ids, "entry", "is_rm", "ref", "start", "count",
        "phase", "streams", "maps"} (system.protocol.payload_table); every
        unit is checked before any renders."""
        out = {}
        uk = payloads["keys"]
        for c in sorted(units):
            ids, arr = sched.arrivals[c]
            n = min(len(ids), len(arr))
            ids, arr = ids[:n], np.asarray(arr[:n], np.int64)
            pos = np.searchsorted(uk, ids)
            hit = pos < len(uk)
            hit[hit] = uk[pos[hit]] == ids[hit]
            if not hit.all():
                i = int(ids[np.argmin(hit)])
                raise WireError(f"frame {f}: no payload for message {i & 0xFFFFFF} of "
                                f"manna node {i >> 24} (channel {self.unames[c]}): "
                                f"descriptor and payload disagree")
            e = payloads["entry"][pos]
            is_rm = payloads["is_rm"][e]
            ref = payloads["ref"][e]
            rm_i = np.nonzero(is_rm)[0]
            maps = {int(i): payloads["maps"][int(ref[i])] for i in rm_i}
            rm_order = {int(i): k for k, i in enumerate(rm_i[np.argsort(ids[rm_i], kind="stable")])}
            out[c] = Delivery(arr, is_rm, ref, payloads["start"][e], payloads["count"][e],
                              payloads["streams"], maps, payloads["phase"][e], rm_order)
        return out

    def visa_frame(self, f: int, c: int, vn: VisaNode, d: Delivery, loads: list, planes=()) -> UnitResult:
        """Unit c's frame on its VisaNode: the deliveries in arrival order,
        the RM loads of the plan, the lighting registers of its view; the
        result reports the image planes asked for (whole units of a
        decomposed view report all three)."""
        chs = self.scene.state(f).chans[self.units[c].view]
        if self.scene.objects.n_sets == 1:
            vn.r.set_lighting(chs.lightings[0])       # follows the camera (path)
            regs = None
        else:
            regs = {}
            for sid, slot in chs.slot.items():
                regs.setdefault(chs.phase[sid], []).append((slot, chs.lightings[sid]))
        st = vn.frame_arrays(d.arrival, d.is_rm, d.stream, d.start, d.count, d.streams, d.maps,
                             phase=d.phase, rm_order=d.rm_order, loads=loads, n_phases=chs.n_phases,
                             regs=regs)
        if f == 0:
            st["rm_loads"] += self.startup_loads[c]
        res = UnitResult(c, st, vn.timeline, dict(vn.frame_ticks))
        if vn.capture_depth:
            res.depth = depth_part(vn, self.shade)
        if self.decomposition != "channels":
            planes = [0, 1, 2] if self.shade else []      # the collecting role assembles the view
        if planes:
            res.planes = list(planes)
            res.image = np.ascontiguousarray(vn.r.image()[..., list(planes)])
        return res

    def collect(self, f: int, sched: Schedule, results: dict) -> FrameRecord:
        """The frame's end (the role that ran network_frame): compositing,
        the run's totals, the frame's record (its time split by resource,
        its bottleneck), the trace, and the views assembled from their
        units (tiles, depth).  results: {unit: UnitResult}."""
        fr_in = self._frame
        msgs, finish, net, setup = fr_in["msgs"], fr_in["finish"], fr_in["net"], fr_in["setup"]
        chst = {c: results[c].stats for c in sorted(results)}
        depth = {c: results[c].depth for c in results if results[c].depth is not None}
        comp, comp_net = {"end_ps": 0, "sends": []}, None
        if self.decomposition == "depth":
            comp, comp_net = compositing_sends(self.units, {c: results[c].ticks["end"] for c in chst},
                                               depth, len(self.views), self.net, net,
                                               to_ticks(float(self.cfg["visa"]["t_pixel"])))
        # the compositing messages' share of each link it crossed: (bytes, busy s)
        comp_links = {n: (int(comp_net.link_bytes[n]), comp_net.link_busy[n]) for n in comp_net.link_names
                      if comp_net.link_bytes[n]} if comp_net is not None else {}
        manna_end = max((n.finish_s for n in finish), default=0.0)
        visa_end = max((s["end_s"] for s in chst.values()), default=0.0)
        t = max(manna_end, visa_end, to_seconds(sched.net_end_ticks), comp["end_ps"] / TICKS_PER_S)
        self.frame_times.append(t)
        for n in finish:
            self.manna_busy[n.node] += n.finish_s
        for c, s in chst.items():
            self.visa_busy[c] += s["busy_s"]
            self.visa_stall[c] += s["fb_stall_s"]
        links = [(name, b, to_seconds(busy)) for name, b, busy in sched.links]
        fr_busy = {name: busy for name, _, busy in links}
        for name, b, busy in links:
            self.link_bytes[name] = self.link_bytes.get(name, 0) + b
            self.link_busy[name] = self.link_busy.get(name, 0.0) + busy
        for name, (b, busy) in comp_links.items():
            # compositing on the same links as the geometry: in their totals
            self.link_bytes[name] = self.link_bytes.get(name, 0) + b
            self.link_busy[name] = self.link_busy.get(name, 0.0) + busy
            self.compose_bytes[name] = self.compose_bytes.get(name, 0) + b
            self.compose_busy[name] = self.compose_busy.get(name, 0.0) + busy
            fr_busy[name] = fr_busy.get(name, 0.0) + busy
        fr_setup = {}
        for c, (sel, st_ps, en_ps) in setup.items():
            fr_setup[c] = float(int((en_ps - st_ps).sum()) / TICKS_PER_S)
            self.setup_busy[c] += fr_setup[c]
        is_pset = ~msgs.is_rm
        n_psets = int(msgs.count[is_pset].sum())
        self.psets += n_psets
        self.view_sets += sum(sum(n.view_sets) for n in finish)
        for n in finish:                          # where each view's triangles went
            for v, c in enumerate(n.triangles):
                self.triangles[v] = [a + x for a, x in zip(self.triangles[v], c)]
        self.pset_bytes += int(msgs.nbytes[is_pset].sum())
        self.wire_bytes += int(msgs.wire_bytes.sum())
        # the frame's own utilisations and bottleneck (stats() gives the run's)
        fr_link = max(fr_busy.values(), default=0.0) / t if t > 0 else 0.0
        fr_visa = max((s["busy_s"] for s in chst.values()), default=0.0) / t if t > 0 else 0.0
        fr_manna = manna_end / t if t > 0 else 0.0
        fr_v = [{"busy": st["busy_s"] / t, "fb_stall": st["fb_stall_s"] / t,
                 "texture_stall": st["texture_stall_s"] / t} if t > 0 else
                {"busy": 0.0, "fb_stall": 0.0} for st in chst.values()]
        cand = {"link": fr_link, "visa": fr_visa, "manna": fr_manna,
                "setup": (max(fr_setup.values(), default=0.0) / t if t > 0 else 0.0)
                if self.dedicated else None,
                "compositing": (max((b for _, b in comp_links.values()), default=0.0) / t
                                if t > 0 else 0.0) if self.decomposition == "depth" else None}
        # the frame's timeline: where its time went, and the trace
        delivered = {c: msgs.to_unit(c) for c in range(len(self.units))}
        timelines = {c: results[c].timeline for c in sorted(results)}
        link_dlv = net.delivery_ticks if net is not None else np.zeros(0, np.int64)
        fr = RunFrame(msgs, [[n.node, n.finish_s] for n in finish], net, timelines, delivered,
                      self.unames, link_dlv, setup, comp, comp_net)
        split = fr.split({c: results[c].ticks["fb_stall"] for c in chst})
        if self.trace is not None and self.trace.traced(f):
            fr.trace(self.trace, f, self._t_ps, self._links_seen, split)
            if f + 1 == self.trace.frames.stop:
                trace_end(self.trace, self._t_ps + fr.end, self._links_seen)
        self._t_ps += fr.end
        rec = {"frame": f, "virtual_time_s": t, "parameter_sets": n_psets,
               "rm_entries": int(msgs.count[msgs.is_rm].sum()),
               "rm_loads": int(sum(s.get("rm_loads", 0) for s in chst.values())),
               "link_bytes": int(msgs.nbytes.sum()),
               "bottleneck": _shared_link(bottleneck(cand, fr_v, n_psets > 0), fr_busy,
                                          {n: busy for n, (_, busy) in comp_links.items()}),
               "time_by_resource_s": {k: v / TICKS_PER_S for k, v in split.items()},
               "channels": {self.unames[c]: {k: v for k, v in s.items()} for c, s in chst.items()}}
        self.per_frame.append(rec)
        images = {}
        if self.decomposition != "channels" and self.shade:
            parts = {c: results[c].image for c in results}
            for v, name in enumerate(self.names):
                images[name] = assemble(self.decomposition, self.units, v, parts, depth)
        return FrameRecord(f, t, rec, images)

    def deliveries_per_unit(self) -> dict:
        """{unit: messages the network delivers to it this frame}."""
        return {c: len(self._frame["msgs"].to_unit(c)) for c in range(len(self.units))}

    # -- the whole frame in this process ---------------------------------------
    def frame(self, f: int, nodes: dict, visas: dict) -> tuple[FrameRecord, dict]:
        """Frame f with every role here (nodes: {k: MannaNode}, visas:
        {unit: VisaNode}, all of them): -> (FrameRecord, {unit: UnitResult}).
        Under VISA_ALONE, system/alone.py's frame (nodes: make_nodes())."""
        if self.timing == VISA_ALONE:
            return alone.frame(self, f, nodes, visas)
        if f == 0:
            self.startup_rm(visas)
        jobs, loads = self.rm_jobs(f)
        tables, finish = [], []
        for k in sorted(nodes):
            t, fin = self.manna_frame(f, nodes[k], jobs)
            tables.append((nodes[k], t))
            finish.append(fin)
        msgs = LinkMessages.from_table(*message_rows(tables))
        sched = self.network_frame(f, msgs, finish)
        pay = payload_table(local_items(tables, lambda c: self.scene.state(f).chans[self.units[c].view].n_phases,
                                        self.layout))
        dl = self.deliveries(f, sched, visas, pay)
        results = {c: self.visa_frame(f, c, visas[c], dl[c], loads[c]) for c in sorted(visas)}
        rec = self.collect(f, sched, results)
        self.frames_done = f + 1
        return rec, results

    # -- the run's totals ------------------------------------------------------
    def snapshot(self) -> dict:
        """The model's own state at a frame boundary: the frames done (the
        scene's RM plans and map memo are replayed from them on restore)
        and the run's totals."""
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

    def restore(self, s: dict, visas: dict) -> None:
        n = s["frames_done"]
        if type(n) is not int or not 0 < n <= self.frames_total:
            raise ValueError(f"frames done: saved {n!r}")
        # The scene's RM slot plans and map memo are what frames 0..n-1 made
        # of them: the same calls, in the same order, make them again
        # (manna.rmplan plans frames in order; the memo keeps what the
        # last two frames used).  The VISA's RM memories come with its role.
        self.startup_rm(visas)
        for g in range(n):
            self.scene.state(g)
            self.rm_jobs(g)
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
        bott = _shared_link(bottleneck(cand, visa, self.psets > 0), self.link_busy, self.compose_busy)
        used = self.topo.used_switches([self.topo.route(f"manna{k}", f"visa{c}")
                                        for k in range(self.n_nodes) for c in range(len(self.units))])
        return {
            "frames": len(self.frame_times),
            "virtual_time_s": self.frame_times,
            "triangles": {ch.name: dict(zip(TRIANGLE_KEYS, (int(n) for n in self.triangles[v])))
                          for v, ch in enumerate(self.views)},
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
                "visas_per_view": len(self.units) // len(self.views),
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


def _shared_link(bott: str, busy: dict, compositing: dict) -> str:
    """A link-bound frame or run whose busiest link spends more than half
    its busy time on depth compositing is compositing-bound (the link is
    shared by geometry and compositing: system.units.compositing_sends)."""
    if bott != "link" or not compositing or not busy:
        return bott
    n = max(busy, key=lambda k: (busy[k], k))
    return "compositing" if compositing.get(n, 0.0) > 0.5 * busy[n] else bott


def message_rows(tables, wire_len: dict | None = None):
    """The (N, 7) link-message table and ready times (int64 ticks: MANNA's
    cost model times in seconds, rounded to ticks once, here) of nodes'
    MessageTables [(node, table)], in node order; wire_len: {node: envelope
    bytes per seq} (the executor's measure; none in this process)."""
    rows, ready = [], []
    for node, t in tables:
        wl = wire_len.get(node.id) if wire_len else None
        rows.append(np.stack([np.full(len(t.seq), node.id, np.int64), t.seq, t.channel, t.nbytes,
                              t.count, t.is_rm.astype(np.int64),
                              wl if wl is not None else np.zeros(len(t.seq), np.int64)], 1))
        ready.append(to_ticks_array(t.ready))
    if not rows:
        return np.zeros((0, 7), np.int64), np.zeros(0, np.int64)
    return np.concatenate(rows), np.concatenate(ready)
