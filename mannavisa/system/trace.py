"""A run's virtual timeline: the Chrome Trace Event file (``--trace``:
DIR/trace.json, the JSON Object Format that Perfetto's UI and
chrome://tracing open; above GZIP_EVENTS events DIR/trace.json.gz) and the split of each frame's time by resource
(stats.json ``time_by_resource_s``).

Layout of the trace: one trace "process" per kind of resource and one
track ("thread") per resource, named by metadata events:

* frames: one slice per frame (the end-of-frame barriers);
* MANNA nodes: the node's compute, cut where it sends: each slice is the
  compute up to a send, with what was sent (parameter sets, RM maps);
* network links: every directed link that carries traffic, its busy
  periods (back-to-back messages merged) with bytes and messages, and a
  counter of its utilisation per frame;
* VISA: triangle batches rendered, waits for data, RM loads, the
  Z-filter's FCM segment init, inside one slice per frame.

Every interval is the models' own (MANNA ready times, the network
model's grants, the VISA kernel's gate times); ts and dur are virtual
microseconds written exactly from the integer picosecond clocks.  A new
resource (a setup processor, a compositor) adds a group with
``Trace.group``, its tracks with ``Trace.track`` and its intervals with
``Trace.slice``.
"""
from __future__ import annotations

import gzip
import json
from pathlib import Path

import numpy as np

from simtime import TICKS_PER_US, to_ticks

from network.model.topology import natural_key
from visa.node import TL_DRAIN, TL_FCM_INIT, TL_RM_LOAD, TL_TRIANGLES, TL_WAIT

from ..errors import UserError
from ..output import atomic_write
from ..stats import SPLIT_KEYS

#: above this many events the trace is written gzip-compressed (trace.json.gz): 24 showroom
#: frames make 481,369 events, 67 MB of JSON, 4.4 MB compressed (docs/outputs.md)
GZIP_EVENTS = 100_000
GZIP_LEVEL = 6            # zlib's default: 1 would save a second of 2.3 for a 38 % larger file

PS_PER_US = TICKS_PER_US

# trace processes, in display order; a new kind of resource picks an
# order number between (e.g. a setup processor 25, a compositor 45)
FRAMES, MANNA, LINKS, VISA = "frames", "MANNA nodes", "network links", "VISA"
SETUP, COMPOSE = "setup processors", "depth compositing"
GROUP_ORDER = {FRAMES: 10, MANNA: 20, LINKS: 30, SETUP: 35, VISA: 40, COMPOSE: 45}

VISA_SLICE = {TL_TRIANGLES: "triangles", TL_WAIT: "wait for data", TL_RM_LOAD: "RM load",
              TL_DRAIN: "RGB pipeline drain", TL_FCM_INIT: "Z-filter init"}



def parse_frames(spec: str | None, frames: int) -> range:
    """--trace-frames A:B (frames A to B-1, like a Python slice; either
    side may be left out) within a run of `frames` frames."""
    if spec is None:
        return range(frames)
    a, sep, b = spec.partition(":")
    try:
        lo = int(a) if a.strip() else 0
        hi = int(b) if b.strip() else frames
    except ValueError:
        lo = hi = None
    if not sep or lo is None:
        raise UserError(f"--trace-frames {spec}: expected A:B (frames A to B-1)")
    if not 0 <= lo < hi <= frames:
        raise UserError(f"--trace-frames {spec}: out of range for a run of {frames} frame(s) "
                        f"(0 <= A < B <= {frames})")
    return range(lo, hi)


class Trace:
    """Chrome Trace Event records, kept as integer picoseconds in columns
    (numpy arrays: a long run's trace stays small until written).
    Process and thread ids are given at write time from the groups' order
    numbers and the tracks' sort keys, so they do not depend on the order
    in which tracks appeared."""

    def __init__(self, frames: range, meta: dict | None = None):
        self.frames = frames
        self.meta = dict(meta or {})
        self._groups: dict[str, int] = {}
        self._tracks: dict[str, dict[str, tuple]] = {}
        self._chunks: list[tuple] = []     # (group, track, ph, names, t0, t1, args)

    def traced(self, f: int) -> bool:
        return f in self.frames

    def group(self, name: str, order: int | None = None):
        if name not in self._groups:
            self._groups[name] = GROUP_ORDER.get(name, 100) if order is None else order
            self._tracks[name] = {}

    def track(self, group: str, name: str, key=None):
        self.group(group)
        self._tracks[group].setdefault(name, natural_key(name) if key is None else key)

    def slices(self, group: str, track: str, names, t0, t1, args: dict | None = None):
        """Complete events (ph X) from t0 to t1 ps (arrays, or scalars for
        one event).  names: one name or one per event; args: {key: one
        value or one per event} (ints, floats or strings)."""
        t0 = np.atleast_1d(np.asarray(t0, np.int64))
        t1 = np.atleast_1d(np.asarray(t1, np.int64))
        if t0.shape != t1.shape or (t1 < t0).any() or (t0 < 0).any():
            raise ValueError(f"{group}/{track}: slices must start at >= 0 and end after they start")
        self.track(group, track)
        self._chunks.append((group, track, "X", names, t0, t1, args or {}))

    def slice(self, group: str, track: str, name: str, t0: int, t1: int, args: dict | None = None):
        self.slices(group, track, name, t0, t1, args)

    def instant(self, group: str, track: str, name: str, t: int, args: dict | None = None):
        self.track(group, track)
        t = np.atleast_1d(np.asarray(t, np.int64))
        self._chunks.append((group, track, "i", name, t, t, args or {}))

    def counter(self, group: str, name: str, t: int, values: dict):
        """A counter (ph C, process-wide) from t ps on."""
        self.group(group)
        t = np.atleast_1d(np.asarray(t, np.int64))
        self._chunks.append((group, None, "C", name, t, t, values))

    # -- a checkpoint's copy (system/checkpoint.py) -------------------------
    def state(self) -> dict:
        """The events so far as plain values (numpy integer and float
        columns kept as arrays, strings as lists): a checkpoint saves them,
        restore() puts them back, and the trace written at the end is the
        one an uninterrupted run writes."""
        def col(v):
            if isinstance(v, np.ndarray) and v.dtype.kind in "US":
                return [str(x) for x in v.tolist()]
            return v
        return {"groups": dict(self._groups),
                "tracks": {g: [[t, list(k)] for t, k in tr.items()] for g, tr in self._tracks.items()},
                "chunks": [[g, t, ph, col(names), t0, t1, {k: col(v) for k, v in args.items()}]
                           for g, t, ph, names, t0, t1, args in self._chunks]}

    def restore(self, st: dict):
        def key(k):                   # msgpack made the sort keys' tuples lists
            return tuple(key(x) for x in k) if isinstance(k, list) else k
        self._groups = {str(g): int(o) for g, o in st["groups"].items()}
        self._tracks = {g: {t: key(k) for t, k in tr} for g, tr in st["tracks"].items()}
        self._chunks = [(g, t, ph, names, np.asarray(t0, np.int64), np.asarray(t1, np.int64), dict(args))
                        for g, t, ph, names, t0, t1, args in st["chunks"]]

    # ------------------------------------------------------------------
    def to_bytes(self) -> bytes:
        pid = {g: i + 1 for i, g in enumerate(sorted(self._groups, key=lambda g: (self._groups[g], g)))}
        tid = {}
        for g, tracks in self._tracks.items():
            for i, t in enumerate(sorted(tracks, key=lambda t: (tracks[t], t))):
                tid[g, t] = i + 1
        lines = []

        def meta(name, p, t, key, value):
            lines.append(f'{{"name":"{name}","ph":"M","ts":0,"pid":{p},"tid":{t},'
                         f'"args":{{"{key}":{json.dumps(value)}}}}}')

        for g in sorted(pid, key=pid.get):
            meta("process_name", pid[g], 0, "name", g)
            meta("process_sort_index", pid[g], 0, "sort_index", pid[g])
            for t in sorted((t for (gg, t) in tid if gg == g), key=lambda t: tid[g, t]):
                meta("thread_name", pid[g], tid[g, t], "name", t)
                meta("thread_sort_index", pid[g], tid[g, t], "sort_index", tid[g, t])
        # each track in time order, enclosing slices first (a viewer
        # reading the file in order nests them as they are meant); the
        # counters of a process after its tracks
        by_track: dict[tuple, list[int]] = {}
        for i, (g, t, *_rest) in enumerate(self._chunks):
            by_track.setdefault((pid[g], tid[g, t] if t is not None else 1 << 30), []).append(i)
        for key in sorted(by_track):
            idx = by_track[key]
            out, t0s, durs = [], [], []
            for i in idx:
                g, t, ph, names, t0, t1, args = self._chunks[i]
                out += _format(ph, names, t0, t1, args, pid[g], tid[g, t] if t is not None else 0)
                t0s.append(t0)
                durs.append(t1 - t0)
            t0s, durs = np.concatenate(t0s), np.concatenate(durs)
            order = np.lexsort((np.arange(len(t0s)), -durs, t0s))
            lines += [out[j] for j in order.tolist()]
        other = json.dumps({"clock": "virtual time, microseconds", "frames": [self.frames.start, self.frames.stop],
                            **self.meta}, sort_keys=True, separators=(",", ":"))
        body = ",\n".join(lines)
        return (f'{{"displayTimeUnit":"ns","otherData":{other},"traceEvents":[\n{body}\n]}}\n').encode()

    def n_events(self) -> int:
        """Events of the file but the metadata (names, sort order)."""
        return int(sum(len(c[4]) for c in self._chunks))

    def write(self, path) -> Path:
        """Write the trace to path (DIR/trace.json); above GZIP_EVENTS
        events gzip-compressed, to path + ".gz" (Perfetto's UI and
        chrome://tracing open it as it is).  Returns the path written."""
        data = self.to_bytes()
        path = Path(path)
        if self.n_events() > GZIP_EVENTS:
            # mtime 0 and no file name in the header: the same bytes on every run
            data = gzip.compress(data, compresslevel=GZIP_LEVEL, mtime=0)
            path = path.with_name(path.name + ".gz")
        atomic_write(path, lambda f: f.write(data))
        return path


def _us_column(ps: np.ndarray) -> list[str]:
    """Integer picoseconds as exact decimal microseconds."""
    q, r = np.divmod(ps, PS_PER_US)
    return [f"{a}.{b:06d}".rstrip("0").rstrip(".") if b else str(a) for a, b in zip(q.tolist(), r.tolist())]


def _column(v, n: int) -> list[str]:
    """JSON texts of one value or of one value per event."""
    if isinstance(v, (str, int, float, np.integer, np.floating)):
        return [json.dumps(v.item() if isinstance(v, np.generic) else v)] * n
    v = np.asarray(v)
    if v.dtype.kind in "iub":
        return [str(x) for x in v.astype(np.int64).tolist()]
    if v.dtype.kind == "f":
        return [json.dumps(x) for x in v.tolist()]
    cache = {}
    return [cache.setdefault(x, json.dumps(str(x))) for x in v.tolist()]


def _format(ph, names, t0, t1, args, pid, tid) -> list[str]:
    n = len(t0)
    nm = _column(names, n)
    ts = _us_column(t0)
    head = [f'{{"name":{a},"ph":"{ph}","ts":{b}' for a, b in zip(nm, ts)]
    if ph == "X":
        head = [f'{h},"dur":{d}' for h, d in zip(head, _us_column(t1 - t0))]
    tail = f',"pid":{pid},"tid":{tid}' + (',"s":"t"' if ph == "i" else "")
    if not args:
        return [f"{h}{tail}}}" for h in head]
    keys = sorted(args)
    cols = [_column(args[k], n) for k in keys]
    pre = [f'"{k}":' for k in keys]
    body = [",".join(p + c for p, c in zip(pre, vals)) for vals in zip(*cols)]
    return [f'{h}{tail},"args":{{{b}}}}}' for h, b in zip(head, body)]


# ----------------------------------------------------------------------
# the distributed run's frame (system.run, rank 0)

class RunFrame:
    """What rank 0 knows of one frame once it is done, in one place: the
    link messages (system.records.LinkMessages, sorted by node and seq),
    the MANNA nodes' compute ends, the network model's result, and each
    VISA's timeline with the message ids of its deliveries."""

    def __init__(self, msgs, manna, net, timelines, delivered, names, link_dlv=None,
                 setup=None, compose=None, compose_net=None):
        """link_dlv: each message's delivery by the links (ticks; before a
        dedicated setup processor); setup: {VISA: (messages, start ps, end
        ps)} of its setup processor's batches; compose: the depth
        compositing's sends (system.units.compositing_sends) and
        compose_net the network model's result for them."""
        self.compose_net = compose_net
        self.msgs = msgs
        self.dlv_ps = (np.asarray(link_dlv, np.int64)
                       if link_dlv is not None and len(link_dlv) == len(msgs) else None)
        self.setup = setup or {}
        self.compose = compose or {"end_ps": 0, "sends": []}
        self.ready_ps = np.asarray(msgs.ready_ticks, np.int64)
        # MANNA's finish times: its cost model's seconds (manna.node), to ticks here
        self.manna = {int(k): to_ticks(fin) for k, fin in manna}
        self.net = net
        self.timelines = timelines            # channel -> (K, 5) int64
        self.delivered = delivered            # channel -> row index of each delivery
        self.names = names
        self.visa_end = {c: int(tl[-1, 2]) if len(tl) else 0 for c, tl in timelines.items()}
        self.manna_end = max(self.manna.values(), default=0)
        self.net_end = int(net.end_ticks) if net is not None else 0
        self.compose_end = int(self.compose["end_ps"])
        self.end = max(self.manna_end, self.net_end, max(self.visa_end.values(), default=0),
                       self.compose_end)

    def split(self, fb_stall: dict) -> dict:
        """The frame's time split by what the VISA that finished last was
        doing: rendering (visa), stalled on the frame-buffer banks
        (frame-buffer, the kernel's bank stalls: fb_stall {channel: ps}),
        or waiting for a batch that was still being computed (manna), was
        on its way over the links (link) or in the dedicated setup
        processor (setup); after it finished, the resource that ended the
        frame (depth compositing: compositing).  Integer picoseconds,
        summing to the frame's time."""
        out = dict.fromkeys(SPLIT_KEYS, 0)
        if not self.timelines:
            return out
        c = max(self.visa_end, key=lambda k: (self.visa_end[k], -k))
        tl = self.timelines[c]
        wait = tl[:, 0] == TL_WAIT
        busy = int((tl[~wait, 2] - tl[~wait, 1]).sum())
        stall = min(int(fb_stall.get(c, 0)), busy)
        out["visa"] = busy - stall
        out["frame-buffer"] = stall
        w = tl[wait]
        rdy = np.full(len(w), -1, np.int64)
        has = w[:, 4] >= 0
        rdy[has] = self.ready_ps[self.delivered[c][w[has, 4]]]
        cut = np.clip(rdy, w[:, 1], w[:, 2])
        dlv = w[:, 2].copy()
        if self.dlv_ps is not None and self.setup:
            dlv[has] = self.dlv_ps[self.delivered[c][w[has, 4]]]
        cut2 = np.clip(dlv, cut, w[:, 2])
        out["manna"] = int((cut - w[:, 1]).sum())
        out["link"] = int((cut2 - cut).sum())
        out["setup"] = int((w[:, 2] - cut2).sum())
        tail = self.end - self.visa_end[c]
        if tail > 0 and self.compose_end >= max(self.manna_end, self.net_end):
            out["compositing"] += tail
        else:
            out["manna" if self.manna_end >= self.net_end else "link"] += tail
        return out

    # -- trace events ------------------------------------------------------
    def trace(self, tr: Trace, f: int, t0: int, links_seen: set, split: dict):
        """Add this frame, starting at t0 ps of the run, to the trace."""
        m = self.msgs
        end = self.end
        tr.slice(FRAMES, "frames", f"frame {f}", t0, t0 + end,
                 {"parameter_sets": int(m.count[~m.is_rm].sum()),
                  **{f"{k}_us": v / PS_PER_US for k, v in split.items()}})
        self._trace_manna(tr, f, t0)
        self._trace_links(tr, t0, links_seen)
        self._trace_visa(tr, f, t0)
        self._trace_setup(tr, t0)
        self._trace_compose(tr, t0)

    def _trace_setup(self, tr, t0):
        for c in sorted(self.setup):
            sel, st, en = self.setup[c]
            if not len(sel):
                continue
            m = self.msgs
            tr.track(SETUP, f"setup{c} ({self.names[c]})", key=(c,))
            tr.slices(SETUP, f"setup{c} ({self.names[c]})", "set-up", t0 + st, t0 + en,
                      {"manna_node": m.node[sel], "message": m.seq[sel], "parameter_sets": m.count[sel]})

    def _trace_compose(self, tr, t0):
        for snd, rcv, a, b, nb, px in self.compose["sends"]:
            name = f"visa{snd}->visa{rcv}"
            tr.track(COMPOSE, name, key=(rcv, snd))
            if b > a:
                tr.slice(COMPOSE, name, "pixels", t0 + a, t0 + b, {"bytes": nb, "pixels": px})

    def _trace_manna(self, tr, f, t0):
        m = self.msgs
        for k in sorted(self.manna):
            name = f"manna{k}"
            sel = np.nonzero(m.node == k)[0]       # in send order (seq)
            sent = self.ready_ps[sel]
            # the cost model's compute end; a last send may round past it
            fin = max(self.manna[k], int(sent.max()) if len(sent) else 0)
            tr.slice(MANNA, name, f"frame {f}", t0, t0 + fin)
            if len(sel):
                # the compute up to each send, with all sent at that instant
                first = np.nonzero(np.diff(sent, prepend=-1))[0]
                rm, nbytes, count = m.is_rm[sel], m.nbytes[sel], m.count[sel]
                n_rm = np.add.reduceat(rm.astype(np.int64), first)
                n = np.diff(np.append(first, len(sel)))
                to = np.bitwise_or.reduceat(np.left_shift(1, m.unit[sel]), first)
                what = np.where(n_rm == n, "RM maps", np.where(n_rm == 0, "parameter sets",
                                                               "parameter sets, RM maps"))
                masks = {m: ",".join(self.names[c] for c in range(len(self.names)) if m >> c & 1)
                         for m in np.unique(to).tolist()}
                t_end = sent[first]
                tr.slices(MANNA, name, what, t0 + np.append(0, t_end[:-1]), t0 + t_end,
                          {"messages": n, "bytes": np.add.reduceat(nbytes, first),
                           "parameter_sets": np.add.reduceat(np.where(rm, 0, count), first),
                           "rm_entries": np.add.reduceat(np.where(rm, count, 0), first),
                           "to": np.array([masks[m] for m in to.tolist()])})
                last = int(t_end[-1])
            else:
                last = 0
            if fin > last:
                tr.slice(MANNA, name, "compute", t0 + last, t0 + fin, {"messages": 0})

    def _trace_links(self, tr, t0, links_seen):
        m = self.msgs
        util = {}
        # the geometry's grants, then the depth compositing's (after the
        # geometry on every link they share: system.units.compositing_sends)
        passes = [(self.net, "busy", m.nbytes, np.where(m.is_rm, 0, m.count))]
        if self.compose_net is not None:
            cb = np.array([x[4] for x in self.compose["sends"]], np.int64)
            passes.append((self.compose_net, "compositing", cb, np.zeros(len(cb), np.int64)))
        for net, what, nbytes, psets in passes:
            if net is None:
                continue
            for n in net.link_names:
                s, e, who = net.link_grants(n)
                if not len(s):
                    continue
                links_seen.add(n)
                util[n] = util.get(n, 0.0) + (float((e - s).sum()) / self.end if self.end > 0 else 0.0)
                # busy periods: grants back to back are one period
                first = np.nonzero(np.append(True, s[1:] != e[:-1]))[0]
                last = np.append(first[1:], len(s)) - 1
                tr.slices(LINKS, n, what, t0 + s[first], t0 + e[last],
                          {"bytes": np.add.reduceat(nbytes[who], first), "messages": last - first + 1,
                           "parameter_sets": np.add.reduceat(psets[who], first)})
        for n in sorted(links_seen, key=natural_key):
            tr.counter(LINKS, f"{n} utilisation", t0, {"value": util.get(n, 0.0)})

    def _trace_visa(self, tr, f, t0):
        m = self.msgs
        for c in sorted(self.timelines):
            tl = self.timelines[c]
            name = f"visa{c} ({self.names[c]})"
            tr.track(VISA, name, key=(c,))
            tr.slice(VISA, name, f"frame {f}", t0, t0 + self.visa_end[c])
            for kind, what in VISA_SLICE.items():
                x = tl[tl[:, 0] == kind]
                if not len(x):
                    continue
                args = {}
                if kind not in (TL_FCM_INIT, TL_DRAIN):
                    i = self.delivered[c][x[:, 4]]
                    args = {"manna_node": m.node[i], "message": m.seq[i]}
                if kind == TL_TRIANGLES:
                    args["parameter_sets"] = x[:, 3]
                elif kind in (TL_RM_LOAD, TL_FCM_INIT):
                    args["entries"] = x[:, 3]
                else:
                    args["stages"] = x[:, 3]
                tr.slices(VISA, name, what, t0 + x[:, 1], t0 + x[:, 2], args)


# ----------------------------------------------------------------------
# the single-process driver's frame (system.driver, mannavisa render)

def trace_render_frame(tr: Trace, f: int, channels):
    """One frame of `mannavisa render`: channels [(name, (start, render
    end, pipeline drained, frame end) ps of the VISA clock, stats)].  The driver hands each
    VISA the whole frame's parameter sets at once (no network, no MANNA
    timing): one triangle slice and the Z-filter init per channel; its RM
    loads take no modeled time (instants).  Each VISA's clock runs on from
    frame to frame; the frame ends when the last VISA is done."""
    for i, (name, (a, b, d, c), st) in enumerate(channels):
        track = f"visa{i} ({name})"
        tr.track(VISA, track, key=(i,))
        tr.slice(VISA, track, f"frame {f}", a, c)
        tr.slice(VISA, track, "triangles", a, b, {"parameter_sets": int(st.get("parameter_sets", 0))})
        tr.slice(VISA, track, "RGB pipeline drain", b, d)
        tr.slice(VISA, track, "Z-filter init", d, c, {"entries": int(st.get("fcm_init_entries", 0))})
        if st.get("rm_entries_loaded"):
            tr.instant(VISA, track, "RM load", a, {"entries": int(st["rm_entries_loaded"])})
    start = max(a for _, (a, *_x), _s in channels)
    end = max(c for _, (*_x, c), _s in channels)
    tr.slice(FRAMES, "frames", f"frame {f}", start, end,
             {"parameter_sets": int(sum(st.get("parameter_sets", 0) for *_x, st in channels))})


def trace_end(tr: Trace, t: int, links_seen: set):
    """Counters drop to zero where the traced frames end."""
    for n in sorted(links_seen, key=natural_key):
        tr.counter(LINKS, f"{n} utilisation", t, {"value": 0.0})
