"""An emulated MANNA node: owns a contiguous share of the scene's
triangles, runs geometry and setup for every channel, and emits messages
(parameter-set batches, reflectance maps) stamped with virtual ready times
from the cost model."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit


from visa import paramset, setupproc
from visa.state import as_float

from .costmodel import MannaCost
from .mesh.mesh import Mesh
from .objects import parts_frame, pset_phases

RM_WORD = 2          # bytes per RM entry on the link (12-bit lightness in 16)
RM_HEADER = 4


@dataclass
class Message:
    node: int
    seq: int
    channel: int
    kind: str             # "pset" (a batch of parameter sets) or "rm"
    nbytes: int           # charged on the link
    ready: float          # virtual seconds from frame start
    count: int            # parameter sets (ps) or entries (rm)
    payload: dict         # body fields for the wire frame


BLOCK = 32   # faces per ownership block


@dataclass(frozen=True)
class Unit:
    """A VISA the nodes feed: its view (index into the frame's channels),
    its screen region (tiles, sort-first: (x0, y0, x1, y1) px, half open;
    None: the whole screen) and its share of the nodes (depth, sort-last:
    (i, n): node k feeds it when k % n == i; None: every node)."""
    view: int
    region: tuple | None = None
    share: tuple | None = None

    def fed_by(self, node: int) -> bool:
        return self.share is None or node % self.share[1] == self.share[0]


def overlaps(win: np.ndarray, region: tuple) -> np.ndarray:
    """Parameter sets whose triangle (window coordinates win, (M, 3, 3))
    may cover a pixel of region: pixel (x, y) is drawn when its centre
    (x + 1/2, y + 1/2) is inside, so the bounding box tested grows by one
    pixel each way (conservative: a triangle sent to a region it misses
    draws nothing there, it only costs time)."""
    x0, y0, x1, y1 = region
    lo, hi = win[:, :, :2].min(axis=1), win[:, :, :2].max(axis=1)
    return ((hi[:, 0] >= x0 - 1) & (lo[:, 0] <= x1 + 1) & (hi[:, 1] >= y0 - 1) & (lo[:, 1] <= y1 + 1))


def split_faces(n_faces: int, n_nodes: int, block: int = BLOCK) -> list[np.ndarray]:
    """Disjoint face sets balanced by triangle count: blocks of `block`
    consecutive faces dealt round robin, each node's in van der Corput order.  Contiguous halves of a mesh differ
    wildly in how much of them faces the camera; dealt blocks even the
    visible load out while keeping vertex reuse within a block."""
    nb = -(-n_faces // block)
    owner = np.arange(nb) % n_nodes
    out = []
    for k in range(n_nodes):
        b = np.nonzero(owner == k)[0]
        # start each node elsewhere in its sequence, so that at any moment
        # the nodes together work on every part of the mesh (every channel)
        order = _van_der_corput_order(len(b))
        b = b[np.roll(order, -((k * len(b)) // n_nodes))]
        f = (b[:, None] * block + np.arange(block)[None, :]).reshape(-1)
        out.append(f[f < n_faces])
    return out


def _van_der_corput_order(n: int) -> np.ndarray:
    """Order 0..n-1 by bit-reversed index: a node works through its blocks
    sampling the whole mesh from the start, so its first parameter sets are
    ready early whatever the mesh's face order (a pole cap first, say)."""
    if n <= 1:
        return np.arange(n)
    bits = int(n - 1).bit_length()
    i = np.arange(n)
    r = np.zeros(n, np.int64)
    for b in range(bits):
        r |= ((i >> b) & 1) << (bits - 1 - b)
    return np.argsort(r, kind="stable")


def _distinct_per_block(faces: np.ndarray, nb: int, n_vertices: int) -> np.ndarray:
    """Distinct vertex indices in each block of BLOCK consecutive faces."""
    blk = np.repeat(np.arange(nb, dtype=np.int64), 3 * BLOCK)[:faces.size]
    key = np.unique(blk * max(n_vertices, 1) + faces.reshape(-1).astype(np.int64))
    return np.bincount(key // max(n_vertices, 1), minlength=nb).astype(np.float64)


def node_share(mesh, faces: np.ndarray, scene) -> tuple:
    """A node's own share of the faces of scene (a manna.objects.Scene;
    mesh: its combined mesh) as (parts, part_start, block_vertices): per
    object its faces as a mesh of just the vertices they use (the node's
    local memory holds no more than that), the part's first place in the
    node's face order, and its distinct vertices per block of BLOCK faces
    (the transform work)."""
    faces = np.asarray(faces, np.int64)
    if not scene.single:
        # triangles grouped by map set (send order), each object's in
        # the node's own order: an object's faces form one part
        faces = faces[np.argsort(scene.face_rank[faces], kind="stable")]
        obj = scene.face_object[faces]
        cut = np.concatenate([[0], np.nonzero(np.diff(obj))[0] + 1, [len(faces)]])
        groups = [(int(obj[a]), faces[a:b]) for a, b in zip(cut[:-1], cut[1:]) if b > a]
    else:
        groups = [(0, faces)]
    parts, part_start, block_vertices = [], [], []
    at = 0
    for oi, fs in groups:
        f = mesh.faces[fs]
        uniq, inv = np.unique(f, return_inverse=True)
        name = mesh.name if scene.single else scene.objects[oi].mesh.name
        parts.append((oi, Mesh(mesh.positions[uniq], mesh.normals[uniq],
                               inv.reshape(f.shape).astype(np.int32), name,
                               None if mesh.uv is None else mesh.uv[fs])))
        nb = -(-len(fs) // BLOCK)
        block_vertices.append(_distinct_per_block(inv.reshape(f.shape), nb, len(uniq)))
        part_start.append(at)
        at += len(fs)
    return parts, part_start, block_vertices


class MannaNode:
    """share: node_share(mesh, faces, scene), if already computed."""

    def __init__(self, node_id: int, faces: np.ndarray, mesh, cfg: dict, scene, share=None):
        """faces: the node's share of the scene's faces (indices into mesh,
        the combined mesh of scene, a manna.objects.Scene)."""
        self.id = node_id
        self.n_faces = len(faces)
        self.cfg = cfg
        self.scene = scene
        self.parts, self.part_start, self.block_vertices = (
            share if share is not None else node_share(mesh, faces, scene))
        self.cost = MannaCost(cfg)
        self.dedicated = cfg["system"]["setup"] == "dedicated"
        # node-local vertex ids of each face (dedicated setup: a vertex record
        # is sent once per frame) and the part (object) of each face, in the
        # node's face order
        off = np.cumsum([0] + [pm.n_vertices for _, pm in self.parts])
        self.face_verts = (np.concatenate([pm.faces.astype(np.int64) + o for (_, pm), o
                                           in zip(self.parts, off)])
                           if self.parts else np.zeros((0, 3), np.int64))
        self.face_part = np.repeat(np.arange(len(self.parts)), [pm.n_faces for _, pm in self.parts])
        self.n_verts = int(off[-1])
        self.batch = int(cfg["system"]["batch_size"])
        self.timeout = float(cfg["system"]["batch_timeout"])
        self.layout = cfg["visa"]["paramset_layout"]
        self.busy = 0.0          # virtual compute seconds, whole run
        self.finish = 0.0        # last frame's compute end

    def snapshot(self) -> dict:
        """What a node carries from frame to frame: its busy time (its
        triangles, batches and streams are made anew every frame)."""
        return {"busy": float(self.busy), "finish": float(self.finish)}

    def restore(self, s: dict) -> None:
        self.busy = as_float(s["busy"], "MANNA busy time")
        self.finish = as_float(s["finish"], "MANNA finish time")

    def frame(self, f: int, chans, models, rm_jobs=(), units=None) -> list[Message]:
        """rm_jobs: [(unit index, maps, lights, key, compute)] this node
        sends first (compute: it computes them, else they are in memory).
        The messages as objects (see frame_table for the same as arrays)."""
        t = self.frame_table(f, chans, models, rm_jobs, units)
        msgs = []
        for i in range(len(t.seq)):
            ci, cnt = int(t.channel[i]), int(t.count[i])
            if t.is_rm[i]:
                payload = {"maps": t.rm_maps[i]}
            else:
                out, a = self.streams[ci], int(t.start[i])
                payload = {"start": a, "count": cnt, "data": out.packed[a:a + cnt]}
                if out.side is not None:
                    payload["side"] = out.side[a:a + cnt]
            msgs.append(Message(self.id, i, ci, "rm" if t.is_rm[i] else "pset", int(t.nbytes[i]),
                                float(t.ready[i]), cnt, payload))
        return msgs

    def frame_table(self, f: int, chans, models, rm_jobs=(), units=None, timed: bool = True) -> "MessageTable":
        """One frame of this node: geometry and setup for every channel
        (view: manna.objects.ChannelScene), then its link messages to each
        VISA (units: [Unit], default one per view) as a table (numbered in
        send order; `channel` is the unit).  models: per object.  timed
        False: no cost model (every message ready at 0, one batch per RM
        phase of a stream, its link bytes the records'): the VISA alone."""
        if units is None:
            units = [Unit(v) for v in range(len(chans))]
        rm_ready, rm_ch, rm_n, rm_cnt, rm_maps = [], [], [], [], []
        t = 0.0
        done_keys = {}
        for job in rm_jobs:
            ci, maps, nlights, key = job[:4]
            compute = job[4] if len(job) > 4 else True
            if key not in done_keys:
                if compute:
                    t += self.cost.rm_seconds(int(maps.size), nlights)
                    done_keys[key] = t
            rm_ready.append(done_keys.get(key, t))
            rm_ch.append(ci)
            rm_n.append(int(maps.size) * RM_WORD + RM_HEADER)
            rm_cnt.append(int(maps.size))
            rm_maps.append(maps)
        n = self.n_faces
        nch = len(chans)
        cyc = np.zeros((n, nch))
        outs, phases, counts_v = [], [], []
        c = self.cost
        tiled = {u.view for u in units if u.region is not None}
        # the set-up work per parameter set: MANNA's own setup, or (dedicated)
        # the triangle's index record; its vertices' records once per vertex
        per_set = c.tri_record if self.dedicated else c.setup
        per_vertex = c.transform + (c.vertex_record if self.dedicated else 0.0)
        for ci, ch in enumerate(chans):
            out, counts = parts_frame(self.parts, self.scene, self.cfg, ch, models)
            outs.append(out)
            counts_v.append(counts)
            phases.append(pset_phases(self.parts, self.scene, ch, counts))
            if not timed:
                continue
            fate = out.stats["fate"]
            n_psets = np.bincount(out.stats["pset_source"], minlength=n) if n else np.zeros(0)
            cyc[:, ci] = (c.cull + (fate >= 2) * c.clip_test + (fate == 3) * c.clip
                          + n_psets * (per_set + (c.sort if ci in tiled else 0.0)))
            for (oi, pm), a, bv in zip(self.parts, self.part_start, self.block_vertices):
                if not ch.drawn[oi]:       # culled as a whole by its bounding sphere
                    cyc[a:a + pm.n_faces, ci] = 0.0
                elif pm.n_faces:
                    # each vertex is transformed once, before the triangles that use
                    # it: charged to the first triangle of each 32-face block
                    cyc[a:a + pm.n_faces:BLOCK, ci] += bv * per_vertex
        # triangle-major timeline: each triangle for every channel in turn
        ready = t + np.cumsum(cyc.reshape(-1)).reshape(n, nch) / c.rate if n and timed else np.zeros((n, nch))
        compute_end = t + (cyc.sum() / c.rate)
        self.streams = {}
        cols = [[np.asarray(rm_ready, np.float64)], [np.asarray(rm_ch, np.int64)],
                [np.asarray(rm_n, np.int64)], [np.asarray(rm_cnt, np.int64)],
                [np.zeros(len(rm_ready), np.int64)], [np.zeros(len(rm_ready), np.int64)]]
        for ui, u in enumerate(units):
            out = outs[u.view]
            if not len(out.packed) or not u.fed_by(self.id):
                continue
            sel = None
            if u.region is not None:
                sel = np.nonzero(overlaps(out.win, u.region))[0]
                if len(sel) == len(out.packed):
                    sel = None
                elif not len(sel):
                    continue
            src = out.stats["pset_source"]
            ph = phases[u.view]
            if sel is not None:
                out = _subset(out, sel)
                src, ph = src[sel], ph[sel]
            self.streams[ui] = out
            m = len(out.packed)
            rs = out.packed.shape[1]           # parameter set (+ extension record)
            r = ready[src, u.view]
            # a batch never spans two phases (the VISA reloads RM slots between)
            cut = np.concatenate([[0], np.nonzero(np.diff(ph))[0] + 1, [m]])
            cnts = []
            for a0, b0 in zip(cut[:-1], cut[1:]):
                sent, a, cnt = (batches(r[a0:b0], self.batch, self.timeout) if timed else
                                (np.zeros(1), np.zeros(1, np.int64), np.array([b0 - a0], np.int64)))
                cols[0].append(sent)
                cols[1].append(np.full(len(a), ui, np.int64))
                cols[2].append(cnt * rs)
                cols[3].append(cnt)
                cols[4].append(a + a0)
                cols[5].append(np.full(len(a), ph[a0], np.int64))
                cnts.append(cnt)
            if self.dedicated and timed:     # the stream's batches in order: vertex records
                nb = self._record_bytes(outs[u.view], src, np.concatenate(cnts), rs, chans[u.view])
                cols[2][-len(cnts):] = np.split(nb, np.cumsum([len(x) for x in cnts])[:-1])
        ready_s, chan, nbytes, count, start, phase = (np.concatenate(x) for x in cols)
        nrm = len(rm_ready)
        is_rm = np.zeros(len(ready_s), bool)
        is_rm[:nrm] = True
        # the node's link sends in program order: number the messages in
        # the order they become ready (channels interleave); ties: maps
        # first, then by channel, then in production order
        order = np.lexsort((np.arange(len(ready_s)), chan, ~is_rm, ready_s))
        tab = MessageTable(np.arange(len(order), dtype=np.int64), chan[order], is_rm[order],
                           nbytes[order], ready_s[order], count[order], start[order])
        tab.phase = phase[order]
        pos = np.empty(len(order), np.int64)
        pos[order] = tab.seq
        tab.rm_maps = {int(pos[i]): rm_maps[i] for i in range(nrm)}
        self.busy += compute_end
        self.finish = compute_end
        self.stats = [o.stats for o in outs]
        # each view's whole output and parameter sets per part (the lazy maps
        # of a VISA-alone frame read their normals)
        self.view_outs, self.view_counts = outs, counts_v
        return tab

    def _record_bytes(self, view_out, src: np.ndarray, cnt: np.ndarray, rs: int, ch) -> np.ndarray:
        """Link bytes of a VISA's stream of batches (cnt triangles each, src
        the source face of each triangle in stream order) as vertex and
        triangle records for its dedicated setup processor (visa.setupproc):
        indexed batches into the node's vertex table there, each mesh vertex
        sent once per frame, with the first batch that uses it.  A triangle
        that is the only piece of an unclipped face indexes the face's mesh
        vertices; a face cut into k pieces (clipped, or subdivided by dirty
        Phong) sends its fan's k + 2 new vertices with its batch."""
        nb = len(cnt)
        bid = np.repeat(np.arange(nb, dtype=np.int64), cnt)
        mult = np.bincount(view_out.stats["pset_source"], minlength=self.n_faces)
        fate = view_out.stats["fate"]
        simple = (mult[src] == 1) & (fate[src] != 3)
        vid = self.face_verts[src[simple]]
        _, first = np.unique(vid.reshape(-1), return_index=True)
        nv = np.bincount(np.repeat(bid[simple], 3)[first], minlength=nb)
        nf = max(self.n_faces, 1)
        pair, k = np.unique(bid[~simple] * nf + src[~simple], return_counts=True)
        fan = np.bincount(pair // nf, weights=k + 2, minlength=nb).astype(np.int64)
        part = self.face_part[src]
        change = np.concatenate([[False], (part[1:] != part[:-1]) & (bid[1:] == bid[:-1])])
        runs = 1 + np.bincount(bid[change], minlength=nb)
        vb = setupproc.vertex_bytes(self.cfg["visa"]["shading"],
                                    any(lt.coloured for lt in ch.lightings))
        ext = rs - paramset.record_size(self.layout)
        table = len(np.unique(vid)) + int(fan.sum())        # vertex table entries this frame
        return setupproc.batch_bytes(nv + fan, cnt, runs, vb, ext, table)


def reference_record_bytes(node: "MannaNode", view_out, src, cnt, rs: int, ch) -> np.ndarray:
    """MannaNode._record_bytes batch by batch and triangle by triangle, as
    the node would fill its batches (tests hold the array version against
    it): a mesh vertex is new the first time a whole, unclipped face uses
    it this frame; each face cut into k pieces sends k + 2 vertices with
    every batch that carries pieces of it; a batch opens an object run,
    and another wherever the object changes."""
    n_faces = int(node.n_faces)
    pieces = [0] * max(n_faces, 1)
    for s_ in view_out.stats["pset_source"]:
        pieces[int(s_)] += 1
    fate = view_out.stats["fate"]
    seen: set = set()
    new_v, fans, runs = [], [], []
    j = 0
    for b in range(len(cnt)):
        nv, cut, nrun, last = 0, {}, 0, None
        for _ in range(int(cnt[b])):
            face = int(src[j])
            j += 1
            if pieces[face] == 1 and int(fate[face]) != 3:
                for v in node.face_verts[face]:
                    if int(v) not in seen:
                        seen.add(int(v))
                        nv += 1
            else:
                cut[face] = cut.get(face, 0) + 1
            part = int(node.face_part[face])
            if part != last:
                nrun, last = nrun + 1, part
        new_v.append(nv)
        fans.append(sum(k + 2 for k in cut.values()))
        runs.append(max(nrun, 1))
    vb = setupproc.vertex_bytes(node.cfg["visa"]["shading"], any(lt.coloured for lt in ch.lightings))
    ext = rs - paramset.record_size(node.layout)
    table = len(seen) + sum(fans)
    return np.array([setupproc.batch_bytes([nv + fa], [int(c)], [ru], vb, ext, table)[0]
                     for nv, fa, c, ru in zip(new_v, fans, cnt, runs)], np.int64)


def _subset(out, sel: np.ndarray):
    """The parameter sets sel of a node output, for one tile's VISA."""
    st = {"pset_source": out.stats["pset_source"][sel], "fate": out.stats["fate"]}
    return type(out)(out.packed[sel], None if out.side is None else out.side[sel], st,
                     None if out.normals is None else out.normals[sel],
                     None if out.win is None else out.win[sel])


@dataclass
class MessageTable:
    """A node's messages of one frame as columns, in send order (seq)."""
    seq: np.ndarray       # int64, 0..M-1
    channel: np.ndarray   # int64
    is_rm: np.ndarray     # bool: reflectance-map block, else a parameter-set batch
    nbytes: np.ndarray    # int64, charged on the link
    ready: np.ndarray     # float64, virtual seconds from frame start
    count: np.ndarray     # int64, parameter sets or RM entries
    start: np.ndarray     # int64, first parameter set of a batch in its channel's stream
    rm_maps: dict = None  # seq -> maps of each RM block
    phase: np.ndarray = None  # int64, RM phase of a batch (manna.rmplan), 0 for maps

    def _stream(self, ci: int) -> np.ndarray:
        sel = np.nonzero((self.channel == ci) & ~self.is_rm)[0]
        return sel[np.argsort(self.start[sel], kind="stable")]

    def stream_batches(self, ci: int) -> np.ndarray:
        """(B, 3) int64 [seq, start, count] of channel ci's batches, by start."""
        sel = self._stream(ci)
        return np.stack([self.seq[sel], self.start[sel], self.count[sel]], 1)

    def stream_phases(self, ci: int) -> np.ndarray:
        """(B,) int64 RM phase of channel ci's batches, by start."""
        return self.phase[self._stream(ci)]


def batches(r: np.ndarray, size: int, timeout: float):
    """Batches of a stream whose parameter sets are ready at times r
    (non-decreasing): a batch leaves when full, or `timeout` after its
    first parameter set was ready (the node does not hoard output).
    Returns (send time, first index, count) per batch."""
    m = len(r)
    lim = r + timeout
    idx = np.arange(m)
    # end of a batch starting at a: full, or the sets ready by its deadline
    end = np.maximum(np.minimum(idx + size, np.searchsorted(r, lim, side="right")), idx + 1)
    a = _batch_starts(end.astype(np.int64))
    b = end[a]
    cnt = b - a
    full = (cnt == size) | (b == m)
    sent = np.where(full, r[b - 1], lim[a])
    return sent, a, cnt


@njit(cache=True)
def _batch_chain(end, out):
    a = 0
    k = 0
    while a < end.shape[0]:
        out[k] = a
        k += 1
        a = end[a]
    return k


def _batch_starts(end: np.ndarray) -> np.ndarray:
    """0, end[0], end[end[0]], ... while < len(end): the first index of
    each batch (numba: a Python loop here cost ~0.3 ms per node and channel)."""
    out = np.empty(len(end), np.int64)
    return out[:_batch_chain(end, out)]
