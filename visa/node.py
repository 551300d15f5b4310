"""A VISA renderer process's role: one channel's rendering processor fed
by the messages the network model delivered, in arrival order.

Queueing: a batch starts when it has arrived and the previous one is done
(the input FIFO is deep enough to absorb a frame: no back-pressure onto
the link).  Reflectance maps arriving in a frame are
loaded (one RM word per 25 ns clock) into the RM bank the next frame
will use, while this frame shades from the other bank.
"""
from __future__ import annotations

import numpy as np

from . import paramset
from .errors import ParamsetError
from .renderer import PS, VisaRenderer


class VisaNode:
    def __init__(self, channel: int, name: str, cfg: dict, lighting):
        self.channel, self.name = channel, name
        self.r = VisaRenderer(cfg, lighting)
        self.busy = 0.0
        self.stall = 0.0

    def frame(self, items, next_slot: int = 3) -> dict:
        """items: [(arrival_s, kind, body)] in arrival order; kind "pset" with
        body (stream, start, count), or "rm" with body {"maps"}.  The
        parameter sets are gathered in arrival order and rendered in one
        kernel call; each batch waits for its arrival (gate), RM loads split
        the call.  Returns stats with 'end_s' (frame-relative) and 'busy_s'.
        A stream is a dict with "fields", "side", "n" (protocol.decode_payload)
        or a protocol.PsetStream."""
        streams, sid = [], {}
        arr = np.array([it[0] for it in items], np.float64)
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
        """frame() with the deliveries as columns: arrival (s), is_rm, and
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
        r.t = 0
        r.bank_ring[:] = 0
        r.bank_last[:] = 0
        order = np.argsort(arrival, kind="stable")
        a_ps = np.rint(arrival / PS).astype(np.int64)       # == int(round(arrival / PS))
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

        def load(i):
            nonlocal busy, n_loaded, n_reloaded
            a = int(a_ps[i])
            if r.t < a:
                r.t = a
            m = maps[int(i)]
            r.load_rm(int(slot[i]), m)
            dt = int(m.size) * r.t_pix                  # one RM word per clock
            r.t += dt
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
                    busy += self._render(src, stream[seg], start[seg], count[seg], a_ps[seg])
                if j < len(bounds) - 2:
                    load(int(sel[bounds[j + 1]]))
        st = r.end_frame()
        busy += st["fcm_init_entries"] * r.t_pix
        st["end_s"] = r.t * PS
        st["busy_s"] = busy * PS
        st["rm_loads"] = n_loaded
        st["rm_reloads"] = n_reloaded
        st["rm_phases"] = max(int(n_phases), 1)
        self.busy += busy * PS
        self.stall += st["fb_stall_s"]
        return st

    def _render(self, src, stream, start, count, arrival) -> int:
        fields, side, gate = src.gather(stream, start, count, arrival)
        dt = self.r.render(None, side, fields=fields, gate=gate)
        return dt - self.r.last_idle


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
        if s0.ext is not None:
            fields["ext"] = self._all("ext", lambda s: s.ext)[idx]
        side = None if s0.side is None else self._all("side", lambda s: s.side)[idx]
        return fields, side, gate
