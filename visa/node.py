"""A VISA renderer process's role: one channel's rendering processor fed
by the messages the network model delivered, in arrival order.

Queueing: the scanline initializer takes a batch's first parameter set
when the batch has arrived (the input FIFO is deep enough to absorb a
frame: no back-pressure onto the link).  Reflectance maps arriving in a
frame are loaded (one RM word per pipeline clock, t_pixel) into the RM
bank the next frame will use, while this frame shades from the other
bank; the input takes no parameter set meanwhile.

Each frame leaves its timeline in ``VisaNode.timeline``: one row per
interval of the VISA's virtual clock, (kind, start ps, end ps, count,
delivery), in time order: triangle batches rendered (count: parameter
sets), waits for a delivery that has not arrived, RM loads (count: RM
entries) and, at the frame's end, the RGB pipeline's drain (count:
stages) and the Z-filter's FCM segment init (count: entries), both with
delivery -1.  The times
are the model's own: the kernel reports the time it reached each batch's
gate.
"""
from __future__ import annotations

import numpy as np

from simtime import to_seconds

from . import paramset, texture
from .errors import ParamsetError
from .renderer import FastVisa
from .state import as_float


#: kinds of the timeline's intervals
TL_TRIANGLES, TL_WAIT, TL_RM_LOAD, TL_FCM_INIT, TL_DRAIN = range(5)
TIMELINE_COLUMNS = 5        # kind, start ps, end ps, count, delivery index


class VisaNode:
    def __init__(self, channel: int, name: str, cfg: dict, lighting, shade: bool = True,
                 region: tuple | None = None, capture_depth: bool = False):
        """region: (x0, y0, x1, y1), the screen region this VISA draws (a
        tile; None: the display); capture_depth: keep each frame's written
        pixels and their z (``written``, ``zmem``) for depth compositing."""
        self.channel, self.name = channel, name
        self.r = FastVisa(cfg, lighting, shade)
        if region is not None:
            self.r.set_region(*region)
        self.capture_depth = capture_depth
        self.written = self.zmem = None
        self.busy = 0.0
        self.stall = 0.0
        self.timeline = np.zeros((0, TIMELINE_COLUMNS), np.int64)
        #: the last frame's times in integer ticks, what the model reads:
        #: end, busy, fb_stall, texture_stall, fcm_init, pipeline_drain
        self.frame_ticks = {}

    def frame(self, items, next_slot: int = 3) -> dict:
        """items: [(arrival ticks, kind, body)] in arrival order; kind "pset" with
        body (stream, start, count), or "rm" with body {"maps"}.  The
        parameter sets are gathered in arrival order and rendered in one
        kernel call; each batch waits for its arrival (gate), RM loads split
        the call.  Returns stats with 'end_s' (frame-relative) and 'busy_s'
        (reporting; the model reads frame_ticks).
        A stream is a dict with "fields", "side", "n" (protocol.decode_payload)
        or a protocol.PsetStream."""
        streams, sid = [], {}
        arr = np.array([it[0] for it in items]) if items else np.zeros(0, np.int64)
        is_rm = np.array([it[1] == "rm" for it in items], bool)
        ref = np.zeros(len(items), np.int64)
        start = np.zeros(len(items), np.int64)
        count = np.zeros(len(items), np.int64)
        maps = {}
        for i, (_, kind, body) in enumerate(items):
            if kind == "rm":
                maps[i] = body["maps"]
                continue
            st, start[i], count[i] = body
            if id(st) not in sid:
                sid[id(st)] = len(streams)
                streams.append(st)
            ref[i] = sid[id(st)]
        return self.frame_arrays(arr, is_rm, ref, start, count, streams, maps, next_slot)

    def frame_arrays(self, arrival, is_rm, stream, start, count, streams, maps,
                     next_slot: int = 3, phase=None, rm_order=None, loads=None, n_phases: int = 1,
                     regs=None) -> dict:
        """frame() with the deliveries as columns: arrival (int64 ticks), is_rm, and
        for a batch its stream (index into streams), start and count; maps:
        {delivery index: RM maps}.

        Without loads, every RM block goes to next_slot, for the next frame.
        With loads (manna.rmplan): the RM blocks in their node's send order
        (rm_order: {delivery index: place}) are loads[place] = (slot,
        phase, maps); phase -1 loads are for the next frame (into the bank
        not in use) and interleave with the batches in arrival order;
        phase p loads are made before the batches of phase p (phase: per
        delivery), and a phase's batches wait, in the input FIFO, until
        the previous phase's are drawn and its maps loaded.  regs: {phase:
        [(slot, lighting)]}, the lighting registers of modes 2-4 per slot."""
        r = self.r
        self.r.fb.clear_back()                                  # r.begin_frame()
        r.restart_clock()
        order = np.argsort(arrival, kind="stable")
        a_ps = np.asarray(arrival)
        if a_ps.dtype.kind not in "iu":
            raise TypeError(f"arrival times: integer ticks, got {a_ps.dtype}")
        a_ps = a_ps.astype(np.int64, copy=False)
        busy = 0
        src = _Sources(streams)
        n = len(arrival)
        ph = np.zeros(n, np.int64) if phase is None else np.asarray(phase, np.int64)
        slot = np.full(n, next_slot, np.int64)
        lph = np.full(n, -1, np.int64)              # an RM block's phase (-1: next frame)
        rm_i = np.nonzero(is_rm)[0]
        if loads is not None:
            if rm_order is None:
                rm_order = {int(i): k for k, i in enumerate(rm_i)}
            if len(rm_i) != len(loads):
                raise ParamsetError(f"{len(rm_i)} reflectance-map blocks arrived, "
                                    f"{len(loads)} planned")
            for i in rm_i:
                sl, lp, k = loads[rm_order[int(i)]]
                if maps[int(i)].shape[0] != k:
                    raise ParamsetError(f"reflectance-map block of {maps[int(i)].shape[0]} maps "
                                        f"for {k} slots")
                slot[i], lph[i] = sl, lp
        n_loaded = 0
        n_reloaded = 0
        tl = []

        def load(i):
            nonlocal busy, n_loaded, n_reloaded
            a = int(a_ps[i])
            if r.t < a:
                tl.append([[TL_WAIT, r.t, a, 0, i]])
                r.t = a
            m = maps[int(i)]
            r.load_rm(int(slot[i]), m)
            dt = int(m.size) * r.t_pix                  # one RM word per clock
            tl.append([[TL_RM_LOAD, r.t, r.t + dt, int(m.size), i]])
            r.t += dt
            r.hold_input()
            busy += dt
            n_loaded += int(m.shape[0])
            if lph[i] > 0:
                n_reloaded += int(m.shape[0])

        for p in range(max(int(n_phases), 1)):
            if p > 0 or loads is not None:
                own = [int(i) for i in rm_i if lph[i] == p]
                for i in sorted(own, key=lambda i: rm_order[i]):
                    load(i)
            for sl, lt in (regs or {}).get(p, []):
                r.set_slot_lighting(sl, lt)
            sel = order[(is_rm[order] & (lph[order] == -1) & (p == 0))
                        | (~is_rm[order] & (ph[order] == p))]
            # runs of batches between the next frame's reflectance-map loads
            rm_pos = np.nonzero(is_rm[sel])[0].tolist()
            bounds = [-1, *rm_pos, len(sel)]
            for j in range(len(bounds) - 1):
                seg = sel[bounds[j] + 1:bounds[j + 1]]
                if len(seg):
                    busy += self._render(src, seg, stream[seg], start[seg], count[seg], a_ps[seg], tl)
                if j < len(bounds) - 2:
                    load(int(sel[bounds[j + 1]]))
        t_init = r.t
        if self.capture_depth:
            # the pixels this frame wrote (FCM == FC) and their z, before the
            # frame counter moves on (sec. 5)
            self.written = r.zf.fcm == r.zf.fc
            self.zmem = r.zf.zmem.copy()
        st = r.end_frame()
        busy += (st["fcm_init_entries"] + r.rgb_stages) * r.t_pix
        t_drained = t_init + r.rgb_stages * r.t_pix
        tl.append([[TL_DRAIN, t_init, t_drained, r.rgb_stages, -1],
                   [TL_FCM_INIT, t_drained, r.t, st["fcm_init_entries"], -1]])
        self.timeline = np.concatenate([np.asarray(x, np.int64).reshape(-1, TIMELINE_COLUMNS) for x in tl])
        self.frame_ticks = {"end": int(r.t), "busy": int(busy), **r.frame_ticks}
        st["end_s"] = to_seconds(r.t)
        st["busy_s"] = to_seconds(busy)
        st["rm_loads"] = n_loaded
        st["rm_reloads"] = n_reloaded
        st["rm_phases"] = max(int(n_phases), 1)
        self.busy += to_seconds(busy)
        self.stall += st["fb_stall_s"]
        return st

    def snapshot(self) -> dict:
        return {"renderer": self.r.snapshot(), "busy": float(self.busy), "stall": float(self.stall)}

    def restore(self, s: dict) -> None:
        self.r.restore(s["renderer"])
        self.busy = as_float(s["busy"], "VISA busy time")
        self.stall = as_float(s["stall"], "VISA stall time")

    def _render(self, src, seg, stream, start, count, arrival, tl) -> int:
        """Render the batches seg (delivery indices) in one kernel call;
        their waits and batches go to the timeline tl."""
        fields, side, gate = src.gather(stream, start, count, arrival)
        dt = self.r.render(None, side, fields=fields, gate=gate)
        if self.r.last_reached is not None:
            tl.append(_batch_rows(seg, count, arrival, self.r.last_reached, self.r.t))
        return dt - self.r.last_idle


def _batch_rows(seg, count, arrival, reached, t_end) -> np.ndarray:
    """Timeline rows of batches rendered in one kernel call: batch b was
    reached at reached[first_b], starts at max(that, arrival_b) (waiting
    in between) and ends where the next batch is reached."""
    keep = count > 0
    seg, count, arrival = seg[keep], count[keep], arrival[keep]
    first = np.cumsum(count) - count
    r = reached[first]
    begin = np.maximum(r, arrival)
    end = np.append(r[1:], t_end)
    rows = np.zeros((2 * len(seg), TIMELINE_COLUMNS), np.int64)
    rows[0::2] = np.stack([np.full(len(seg), TL_WAIT), r, arrival, np.zeros(len(seg), np.int64), seg], 1)
    rows[1::2] = np.stack([np.full(len(seg), TL_TRIANGLES), begin, end, count, seg], 1)
    keep = np.ones(len(rows), bool)
    keep[0::2] = arrival > r             # a wait only where the batch was late
    return rows[keep]


class _Sources:
    """The streams of one frame, concatenated once (records, extension
    records, side data), for gathering batches in arrival order."""

    def __init__(self, streams):
        self.streams = streams
        self.off = np.zeros(len(streams) + 1, np.int64)
        self.off[1:] = np.cumsum([s["n"] if isinstance(s, dict) else s.n for s in streams])
        self._cat = {}

    def _all(self, key, get):
        if key not in self._cat:
            self._cat[key] = np.concatenate([get(s) for s in self.streams])
        return self._cat[key]

    def gather(self, stream, start, count, arrival):
        """Fields (int64 arrays), side data and gates of the batches, in
        the given order; gate[k] is the arrival (ps) of the batch whose
        first parameter set is k, else -1."""
        total = int(count.sum())
        first = np.cumsum(count) - count
        idx = np.arange(total, dtype=np.int64) + np.repeat(self.off[stream] + start - first, count)
        gate = np.full(total, -1, np.int64)
        gate[first] = arrival
        s0 = self.streams[int(stream[0])]
        if isinstance(s0, dict):
            # decoded fields (protocol.decode_payload)
            fields = {name: self._all(name, lambda s: s["fields"][name])[idx] for name in s0["fields"]}
            side = None if s0["side"] is None else self._all("side", lambda s: s["side"])[idx]
            return fields, side, gate
        fields = paramset.unpack_fast(self._all("base", lambda s: s.base), s0.layout, check=False, rows=idx)
        if texture.is_texture_ext(s0.ext):        # texture records (visa.texture)
            fields.update(texture.fields_of(self._all("ext", lambda s: s.ext)[idx]))
        elif s0.ext is not None:
            fields["ext"] = self._all("ext", lambda s: s.ext)[idx]
        side = None if s0.side is None else self._all("side", lambda s: s.side)[idx]
        return fields, side, gate
