"""The executor: the system model (system/model.py) run on any number of
OS processes.  It is the only code that knows ranks: it places the
model's roles (MANNA nodes, the network, each VISA) on processes, carries
their records between them as the envelopes of system/protocol.py over a
transport (network/host: MPI, or in-process for --embedded) and writes
the images.  It does no modeling arithmetic: what a frame is and when
each thing happens in virtual time is the model's.

Per frame: every process runs its MANNA nodes and sends their payloads
to the processes of their VISAs (all-to-all) and their link-message
tables to rank 0 (gather); rank 0 runs the network role and broadcasts
the schedule; each process runs its VISAs on what reached them and
gathers their results on rank 0, which collects the frame.
"""
from __future__ import annotations

import os
import signal
import time
from pathlib import Path

import numpy as np

from network.host.wire import encode_envelope

from ..progress import FrameProgress
from . import protocol as proto
from .frames import composite, composite_planes, image_name
from .model import SystemModel, message_rows
from .records import LinkMessages, payload_table
from .writer import ImageWriter


def _fault_hook(rank: int, frame: int):
    """Test hook for fault injection: MANNAVISA_FAULT=raise@RANK@FRAME or
    kill@RANK@FRAME makes that rank fail at the start of that frame."""
    spec = os.environ.get("MANNAVISA_FAULT")
    if not spec:
        return
    how, r, f = spec.split("@")
    if int(r) == rank and int(f) == frame:
        stamp = os.environ.get("MANNAVISA_FAULT_STAMP")
        if stamp:               # when it struck: tests time the job's end from here
            with open(stamp, "w") as fh:
                fh.write(repr(time.time()))
        if how == "kill":
            os.kill(os.getpid(), signal.SIGKILL)
        raise RuntimeError(f"injected fault at frame {frame}")


def placement(n_nodes: int, n_chan: int, size: int):
    """OS rank of each MANNA node and each VISA (deterministic; results do
    not depend on it).  The VISAs go to ranks 1.. (rank 0 runs the network
    role); with no more ranks than VISAs, rank 0 takes its share too, so
    the VISAs render in parallel."""
    node_rank = [(k * size) // n_nodes for k in range(n_nodes)]
    if size == 1:
        visa_rank = [0] * n_chan
    elif n_chan >= size:
        visa_rank = [(c + 1) % size for c in range(n_chan)]
    else:
        visa_rank = [1 + (c % (size - 1)) for c in range(n_chan)]
    return node_rank, visa_rank


IDLE_SLEEP_S = 0.0002       # polling interval of a rank waiting for the others


class Run:
    """The model of `cfg` on this process's share of the roles.  shade,
    mesh: as for SystemModel."""

    def __init__(self, cfg: dict, transport, shade: bool = True, mesh=None):
        self.cfg, self.tp, self.shade = cfg, transport, shade
        self.rank, self.size = transport.rank, transport.size
        self.model = m = SystemModel(cfg, shade, mesh)
        self.node_rank, self.visa_rank = placement(m.n_nodes, len(m.units), self.size)
        self.nodes = {k: m.make_node(k) for k in range(m.n_nodes) if self.node_rank[k] == self.rank}
        self.visas = {c: m.make_visa(c) for c in range(len(m.units)) if self.visa_rank[c] == self.rank}
        self.images = {}           # this rank's views: the last frame's pictures
        self._writer = ImageWriter()
        self._write, self._drain = self._writer.write, self._writer.drain
        #: CPU seconds of this process's main thread per part (benchmarks/
        #: rank_busy.py): the model's roles, the wire (encode, decode) and the
        #: collectives; CPU, not wall, so that oversubscription does not count
        self.busy_s = dict.fromkeys(("manna", "network", "visa", "collect", "wire", "wait"), 0.0)
        self._t = time.thread_time()

    def _lap(self, part: str):
        """Charge the CPU time since the last lap to `part`."""
        t = time.thread_time()
        self.busy_s[part] += t - self._t
        self._t = t

    # the model's, as the run's callers read them
    scene = property(lambda self: self.model.scene)
    mesh = property(lambda self: self.model.mesh)
    names = property(lambda self: self.model.names)
    unames = property(lambda self: self.model.unames)
    units = property(lambda self: self.model.units)
    per_frame = property(lambda self: self.model.per_frame)
    frame_times = property(lambda self: self.model.frame_times)
    frames_total = property(lambda self: self.model.frames_total,
                            lambda self, n: setattr(self.model, "frames_total", n))
    trace = property(lambda self: self.model.trace, lambda self, t: setattr(self.model, "trace", t))

    def frame(self, f: int, out_dir=None):
        try:
            self._frame(f, out_dir)
        except BaseException:
            # images of earlier frames still being written are completed,
            # so --out holds whole frames only
            self._drain(raise_errors=False)
            raise
        self.model.frames_done = f + 1
        if f + 1 >= self.frames_total:
            self.flush()

    def flush(self):
        """Wait until every image handed to the writer is on disk."""
        self._drain(raise_errors=True)

    def _frame(self, f: int, out_dir=None):
        m = self.model
        _fault_hook(self.rank, f)
        self._t = time.thread_time()
        if f == 0:
            m.startup_rm(self.visas)
        jobs, loads = m.rm_jobs(f)
        # MANNA nodes: one envelope per RM block and per unit's parameter-set
        # stream (the link messages, batches, are listed inside it)
        per_rank = [[] for _ in range(self.size)]
        tables, finish, wire_len = [], [], {}
        for k, node in sorted(self.nodes.items()):
            t, fin = m.manna_frame(f, node, jobs)
            self._lap("manna")
            wl = np.zeros(len(t.seq), np.int64)
            for seq in sorted(t.rm_maps):
                data = proto.encode_rm(f, int(t.channel[seq]), k, seq, t.rm_maps[seq])
                per_rank[self.visa_rank[int(t.channel[seq])]].append(data)
                wl[seq] = len(data)
            for ci in sorted(node.streams):
                bt = t.stream_batches(ci)
                phases = t.stream_phases(ci) if self._phases(f, ci) > 1 else None
                data = proto.encode_psets(f, ci, k, int(bt[0, 0]), node.streams[ci].packed, m.layout,
                                          node.streams[ci].side, bt, phases)
                per_rank[self.visa_rank[ci]].append(data)
                wl[bt[0, 0]] = len(data)
            tables.append((node, t))
            finish.append(fin)
            wire_len[k] = wl
        bundles = [encode_envelope("bundle", self.rank, {"items": items}) for items in per_rank]
        desc = proto.encode_descriptors(self.rank, LinkMessages.from_table(*message_rows(tables, wire_len)), finish)
        self._lap("wire")
        self._idle()
        recv = self.tp.alltoall_bytes(bundles)
        gathered = self.tp.gather_bytes(desc, root=0)
        self._lap("wait")
        sched = items = None
        # VISA side: decode everything first (all-or-nothing), then render
        if self.rank == 0:
            parts = [proto.decode_descriptors(d, r, m.n_nodes, len(m.units), len(m.views))
                     for r, d in enumerate(gathered)]
            msgs = LinkMessages(*(np.concatenate([getattr(p[0], a) for p in parts])
                                  for a in LinkMessages.__dataclass_fields__))
            self._lap("wire")
            sched = m.network_frame(f, msgs, [x for p in parts for x in p[1]])
            self._lap("network")
            sched = proto.encode_schedule(sched)
        elif self.visas:
            items = proto.decode_bundles(recv, m.rm_size, m.layout)
        self._lap("wire")
        self._idle()                      # every rank: a collective
        sched = self.tp.bcast_bytes(sched, root=0)
        self._lap("wait")
        sched = proto.decode_schedule(sched, len(m.units))
        if self.visas and items is None:
            items = proto.decode_bundles(recv, m.rm_size, m.layout)
        results = []
        if self.visas:
            pay = payload_table(items)
            self._lap("wire")
            dl = m.deliveries(f, sched, self.visas, pay)
            need = composite_planes(self.cfg, m.names) if (out_dir is not None and self.rank != 0) else {}
            for c, vn in sorted(self.visas.items()):
                whole_view = m.decomposition == "channels"
                results.append(m.visa_frame(f, c, vn, dl[c], loads[c],
                                            need.get(m.names[c], []) if whole_view else ()))
                if whole_view:
                    self.images[m.names[c]] = img = vn.r.image().copy()
                    if out_dir is not None:
                        self._write(Path(out_dir) / image_name(f, m.names[c]), img)
            self._lap("visa")
        if self.rank != 0:
            # this rank's images of the frame are on disk before rank 0
            # hears the frame is done (complete frames only in --out)
            self._drain(raise_errors=True)
        res = proto.encode_results(self.rank, results)
        self._lap("wire")
        self._idle()
        got = self.tp.gather_bytes(res, root=0)
        self._lap("wait")
        if self.rank == 0:
            n_dl = m.deliveries_per_unit()
            depth_units = {c for c, u in enumerate(m.units) if u.share is not None}
            res = {u.unit: u for r, data in enumerate(got)
                   for u in proto.decode_results(data, r, len(m.units), m.shape, n_dl, depth_units, self.shade)}
            self._lap("wire")
            rec = m.collect(f, sched, res)
            self._write_frame(f, rec, res, out_dir)
            self._lap("collect")

    def _phases(self, f: int, unit: int) -> int:
        return self.model.scene.state(f).chans[self.model.units[unit].view].n_phases

    def _write_frame(self, f, rec, res, out_dir):
        """Rank 0: the views assembled from their units (tiles, depth) and
        the composite (anaglyph, panorama) from the planes it needs; each
        whole view's own image was written by the rank that renders it."""
        m = self.model
        for name, img in rec.images.items():
            self.images[name] = img
            if out_dir is not None:
                self._write(Path(out_dir) / image_name(f, name), img)
        need = composite_planes(self.cfg, m.names) if out_dir is not None else {}
        if not need:
            return
        planes = {}
        for c, name in enumerate(m.names):
            if name not in need:
                continue
            if name in self.images and (c in self.visas or m.decomposition != "channels"):
                planes[name] = {p: self.images[name][..., p] for p in need[name]}
            else:
                u = res[c]
                planes[name] = {p: u.image[..., i] for i, p in enumerate(u.planes)}
        kind, comp_img = composite(self.cfg, m.names, planes)
        self._write(Path(out_dir) / image_name(f, kind), comp_img)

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

    # -- checkpoints (system/checkpoint.py) --------------------------------
    def roles(self) -> dict:
        """This rank's stateful roles, {kind: {id: object}}; each has
        snapshot() / restore() and is saved by id, not by rank."""
        return {"manna": self.nodes, "visa": self.visas}

    def snapshot(self) -> dict:
        return self.model.snapshot()

    def restore(self, s: dict) -> None:
        self.model.restore(s, self.visas)

    def stats(self) -> dict:
        return self.model.stats()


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
