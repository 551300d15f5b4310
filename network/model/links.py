"""Link-level timing model of the MANNA crossbar network.

Model (virtual cut-through, infinite switch buffers):

* Every directed link is a server that carries one message at a time.
  Occupancy of message m on link L is ``dur = nbytes / bandwidth(L)``.
* A message becomes ready at its source at ``ready_time``.  Messages from one
  source leave on the source's own link strictly in ``(order_key, msg_id)``
  order (program order: a later-ready head blocks the ones behind it).
* The head reaches the switch at the far end of hop k ``latency`` after the
  message started on hop k.  It may start on hop k+1 at
  ``arrive_{k+1} = max(start_k + latency, end_k + latency - dur_{k+1})``:
  the second term says it cannot finish hop k+1 before its tail has arrived
  over hop k (matters only when link bandwidths differ).
* If the output link is busy the message waits buffered in the switch; the
  upstream link is released at ``end_k`` regardless (no back-pressure).
* Output-port arbitration is round robin over the switch's input ports (by
  port number) that hold a waiting message, starting after the port granted
  last, so ports never tie; within one input port messages queue FIFO in
  arrival order, which is the upstream grant order and so, back at the
  source, ``order_key`` order.
  The arbiter decides at ``max(link free, earliest waiting arrival)`` after
  every arrival up to that instant has been queued.
* Delivery (tail arrival at the destination) is ``end_last + latency``; a
  lone message over h hops thus takes ``h * latency + nbytes / bandwidth``.

Time is kept in integer ticks (default 1 ps) so that ties are exact and the
two solvers agree bit for bit:

* ``events``: a discrete-event simulation on ``vtime.EventQueue`` (arrivals
  at priority 0 fire before arbitration at priority 1 at the same tick);
  general, and the only one that can log a transcript.
* ``sweep``: without back-pressure a link's schedule depends only on its
  upstream links, so when the link-dependency graph of the routes in use is
  acyclic (always, for up/down routes in the clustered tree) links are solved
  one at a time in topological order.  A link fed by one input (each node's
  own link; any link with one busy input port) is a FIFO solved vectorised:
  ``end_j = S_j + max_{i<=j}(arrive_i - S_{i-1})`` with ``S = cumsum(dur)``.
  Other links run a tight round-robin loop.
"""

from __future__ import annotations

import heapq
from collections import deque
from typing import Mapping

import numpy as np

from simtime import HORIZON_TICKS, S_PER_TICK

from ..errors import NetworkConfigError
from .arbiter import _fifo, round_robin_fast
from .result import SimResult
from .topology import Topology, split_link
from .vtime import EventQueue

__all__ = ["NetworkModel", "SimResult"]

TICK = S_PER_TICK  # seconds per tick (simtime: 1 ps)
# Times are int64 ticks; a job whose messages could end past 2^62 ticks
# (4.6e6 s at 1 ps) is refused before any cast, leaving 2x headroom for sums.


class NetworkModel:
    def __init__(self, topology: Topology, bandwidth: float = 50e6, latency: float = 1e-6,
                 link_bandwidth: Mapping[str, float] | None = None, tick: float = TICK):
        if not bandwidth > 0:
            raise NetworkConfigError(f"network: link bandwidth must be > 0, got {bandwidth}")
        self.topology = topology
        self.bandwidth = float(bandwidth)
        self.latency = float(latency)
        self.tick = float(tick)
        self.latency_ticks = round(latency / tick)
        # Strictly positive so every arrival is scheduled before it happens,
        # which the sweep solver relies on to match the event solver.
        if self.latency_ticks < 1:
            raise NetworkConfigError(f"network: link latency must be at least one tick ({tick} s), "
                                     f"got {latency}")
        self.link_names = topology.links()
        self.link_index = {n: i for i, n in enumerate(self.link_names)}
        self.link_bandwidth = {}
        for n, bw in (link_bandwidth or {}).items():
            if n not in self.link_index:
                raise KeyError(f"unknown link {n!r}")
            if not bw > 0:
                raise NetworkConfigError(f"network: bandwidth of {n} must be > 0, got {bw}")
            self.link_bandwidth[n] = float(bw)
        # Input port number (at the link's upstream switch) of each link.
        self._in_port = {}
        self._n_ports = {}
        for n in self.link_names:
            a, b = split_link(n)
            if topology.is_endpoint(a):
                self._n_ports[n] = 1
            else:
                self._n_ports[n] = topology.ports
            if not topology.is_endpoint(b):
                self._in_port[n] = topology.port(b, a)

    # ----------------------------------------------------------- input prep
    def _check_horizon(self, nbytes, ready_t, hops: int) -> None:
        """Bound the last delivery: the latest ready time plus every message
        crossing every hop of the longest route back to back at the slowest
        link."""
        if not len(nbytes):
            return
        bw = min([self.bandwidth, *self.link_bandwidth.values()])
        end = float(ready_t.max()) + hops * (float(nbytes.sum(dtype=np.float64)) / (bw * self.tick)
                                                       + len(nbytes) * self.latency_ticks)
        if not end < HORIZON_TICKS:
            raise NetworkConfigError(
                f"network: {len(nbytes)} messages of {int(nbytes.sum())} bytes at {bw:g} bytes/s could end "
                f"after {end * self.tick:.3g} s of virtual time, past its horizon of "
                f"{HORIZON_TICKS * self.tick:.3g} s (link bandwidth too small, or times too large)")

    def _durations(self, link: str, nbytes: np.ndarray) -> np.ndarray:
        bw = self.link_bandwidth.get(link, self.bandwidth)
        return np.rint(nbytes / (bw * self.tick)).astype(np.int64)

    def _prepare(self, messages):
        if isinstance(messages, Mapping):
            cols = messages
            ids = np.asarray(cols["msg_id"])
            srcs, dsts = list(cols["src"]), list(cols["dst"])
            nbytes = np.asarray(cols["nbytes"])
            # ready times in seconds (ready_time), or already in ticks (ready_ticks)
            given_t = np.asarray(cols["ready_ticks"]) if "ready_ticks" in cols else None
            if given_t is not None and given_t.dtype.kind not in "iu":
                raise ValueError("ready_ticks must be integers")
            ready = given_t if given_t is not None else np.asarray(cols["ready_time"], dtype=np.float64)
            okeys = cols["order_key"]
            codes = (cols.get("src_id"), cols.get("dst_id"))
        else:
            messages = list(messages)
            if messages and any(len(m) != 6 for m in messages):
                raise ValueError("a message is (msg_id, src, dst, nbytes, ready_time, order_key)")
            if messages:
                ids, srcs, dsts, nbytes, ready, okeys = zip(*messages)
            else:
                ids = srcs = dsts = nbytes = ready = okeys = ()
            ids = np.asarray(ids)
            nbytes = np.asarray(nbytes)
            ready = np.asarray(ready, dtype=np.float64)
            codes = (None, None)
            given_t = None
        M = len(ids)
        if not (len(srcs) == len(dsts) == len(nbytes) == len(ready) == len(okeys) == M):
            raise ValueError("message columns differ in length")
        if M == 0:
            ids = ids.astype(np.int64)
            nbytes = nbytes.astype(np.int64)
        if ids.dtype.kind not in "iu" or nbytes.dtype.kind not in "iu":
            raise ValueError("msg_id and nbytes must be integers")
        ids = ids.astype(np.int64)
        nbytes = nbytes.astype(np.int64)
        if M and nbytes.min() < 0:
            raise ValueError("nbytes must be >= 0")
        if M and not (np.isfinite(ready).all() and ready.min() >= 0):
            raise ValueError("ready_time must be finite and >= 0")
        if M > 1:
            sid = np.sort(ids)
            if (sid[1:] == sid[:-1]).any():
                raise ValueError(f"msg_id values must be unique (duplicate {int(sid[1:][sid[1:] == sid[:-1]][0])})")
        # Routes per distinct (src, dst) pair.
        rid, pairs = _pair_ids(srcs, dsts, *codes)
        routes = []
        for (s, d) in pairs:
            r = self.topology.route(s, d)
            routes.append([self.link_index[x] for x in r])
        ready_t = given_t.astype(np.int64) if given_t is not None else np.rint(ready / self.tick).astype(np.int64)
        self._check_horizon(nbytes, ready_t, max((len(r) for r in routes), default=0))
        rank = self._rank(ids, okeys)
        return ids, nbytes, ready_t, rank, rid, routes

    @staticmethod
    def _rank(ids: np.ndarray, okeys) -> np.ndarray:
        """rank[m] = position of m in (order_key, msg_id) order."""
        M = len(ids)
        arr = None
        if isinstance(okeys, np.ndarray) and okeys.ndim == 2:
            arr = okeys
        else:
            okeys = list(okeys)
            lens = {len(k) for k in okeys}
            if len(lens) <= 1:
                width = lens.pop() if lens else 0
                arr = np.array(okeys, dtype=object).reshape(M, width) if width else \
                    np.zeros((M, 0), dtype=np.int64)
        if arr is not None:
            if arr.dtype == object:
                if not all(type(v) is int or isinstance(v, np.integer) for v in arr.flat):
                    raise ValueError("order_key must be a tuple of ints")
                arr = arr.astype(np.int64)
            elif arr.dtype.kind not in "iu":
                raise ValueError("order_key must be a tuple of ints")
            keys = [ids] + [arr[:, j] for j in range(arr.shape[1] - 1, -1, -1)]
            order = np.lexsort(keys)
        else:
            for k in okeys:
                if not all(type(v) is int or isinstance(v, np.integer) for v in k):
                    raise ValueError("order_key must be a tuple of ints")
            idl = ids.tolist()
            order = np.array(sorted(range(M), key=lambda i: (tuple(okeys[i]), idl[i])),
                             dtype=np.int64)
        rank = np.empty(M, dtype=np.int64)
        rank[order] = np.arange(M, dtype=np.int64)
        return rank

    def _topo_order(self, routes) -> list[int] | None:
        """Links in dependency order, or None if the routes form a cycle."""
        succ: dict[int, set] = {}
        indeg: dict[int, int] = {}
        for r in routes:
            for L in r:
                succ.setdefault(L, set())
                indeg.setdefault(L, 0)
            for a, b in zip(r, r[1:]):
                if b not in succ[a]:
                    succ[a].add(b)
                    indeg[b] += 1
        ready = [L for L, d in indeg.items() if d == 0]
        heapq.heapify(ready)
        out = []
        while ready:
            L = heapq.heappop(ready)
            out.append(L)
            for b in sorted(succ[L]):
                indeg[b] -= 1
                if indeg[b] == 0:
                    heapq.heappush(ready, b)
        return out if len(out) == len(indeg) else None

    # ------------------------------------------------------------- simulate
    def simulate(self, messages, method: str = "auto", log: bool = False) -> SimResult:
        """Simulate ``messages``: tuples (msg_id, src, dst, nbytes, ready_time,
        order_key) or a mapping of equally long columns with those names
        (``order_key`` may then be an (M, k) int array; ``ready_ticks``, int
        ticks, may replace ``ready_time``, seconds; optional ``src_id`` and
        ``dst_id``: integer codes of the names, to group routes fast).

        ``method``: "auto" (sweep when possible; events when ``log``),
        "sweep" or "events"."""
        if method not in ("auto", "sweep", "events"):
            raise ValueError(f"unknown method {method!r}")
        ids, nbytes, ready_t, rank, rid, routes = self._prepare(messages)
        order = None if method == "events" or log else self._topo_order(routes)
        if method == "sweep" and order is None:
            raise ValueError("sweep solver needs acyclic link dependencies"
                             + (" and no log" if log else ""))
        if order is None:
            deliv, per_link, qlog = self._run_events(ids, nbytes, ready_t, rank, rid, routes, log)
            used = "events"
        else:
            deliv, per_link = self._run_sweep(nbytes, ready_t, rank, rid, routes, order)
            qlog, used = None, "sweep"
        intervals, link_bytes, grants = {}, {}, {}
        empty = np.zeros(0, dtype=np.int64)
        for i, n in enumerate(self.link_names):
            if i in per_link:
                s, d, b, who = per_link[i]
                intervals[n] = (s, s + d)
                link_bytes[n] = int(b)
                grants[n] = who
            else:
                intervals[n] = (empty, empty)
                link_bytes[n] = 0
                grants[n] = empty
        return SimResult(self.tick, ids, deliv, ready_t, self.link_names, intervals,
                         link_bytes, used, qlog, grants)

    # ---------------------------------------------------------------- sweep
    def _run_sweep(self, nbytes, ready_t, rank, rid, routes, order):
        M = len(nbytes)
        lat = self.latency_ticks
        uniform = not self.link_bandwidth
        base_dur = self._durations("", nbytes) if uniform else None
        # Messages of each route, in rank order.
        by_rank = np.argsort(rank, kind="stable")
        o = by_rank[np.argsort(rid[by_rank], kind="stable")]
        counts = np.bincount(rid, minlength=len(routes))
        mids = np.split(o, np.cumsum(counts)[:-1]) if len(routes) else []
        users: dict[int, list] = {}
        for r, links in enumerate(routes):
            for k, L in enumerate(links):
                users.setdefault(L, []).append((r, k))
        arr, gseq = {}, {}
        deliv = np.zeros(M, dtype=np.int64)
        per_link = {}
        durs = {}

        def dur_of(L, r):
            if uniform:
                return base_dur[mids[r]]
            key = (L, r)
            d = durs.get(key)
            if d is None:
                d = durs[key] = self._durations(self.link_names[L], nbytes[mids[r]])
            return d

        for L in order:
            parts = users[L]
            sizes = [len(mids[r]) for r, _ in parts]
            idx = np.concatenate([mids[r] for r, _ in parts])
            dur = np.concatenate([dur_of(L, r) for r, _ in parts])
            n = len(idx)
            if parts[0][1] == 0:
                # The source's own link: program order, FIFO.
                srt = np.argsort(rank[idx], kind="stable")
                start_s = _fifo(ready_t[idx][srt], dur[srt])
            else:
                at = np.concatenate([arr[(r, k)] for r, k in parts])
                up = np.concatenate([gseq[(r, k - 1)] for r, k in parts])
                prt = np.repeat([self._in_port[self.link_names[routes[r][k - 1]]]
                                 for r, k in parts], sizes)
                srt = np.lexsort((up, at))
                if prt.min() == prt.max():
                    start_s = _fifo(at[srt], dur[srt])
                else:
                    start_s, g = round_robin_fast(at[srt], prt[srt], dur[srt],
                                                  self._n_ports[self.link_names[L]])
                    srt = srt[g]
            # start_s is in grant order srt; scatter back to parts.
            start = np.empty(n, dtype=np.int64)
            start[srt] = start_s
            gs = np.empty(n, dtype=np.int64)
            gs[srt] = np.arange(n, dtype=np.int64)
            dur_s = dur[srt]
            per_link[L] = (start_s, dur_s, int(nbytes[idx].sum()), idx[srt])
            off = 0
            for (r, k), sz in zip(parts, sizes):
                st = start[off:off + sz]
                gseq[(r, k)] = gs[off:off + sz]
                if k + 1 < len(routes[r]):
                    if uniform:
                        arr[(r, k + 1)] = st + lat
                    else:
                        d_here = dur[off:off + sz]
                        d_next = dur_of(routes[r][k + 1], r)
                        arr[(r, k + 1)] = np.maximum(st + lat, st + d_here + lat - d_next)
                else:
                    deliv[mids[r]] = st + dur[off:off + sz] + lat
                off += sz
            for r, k in parts:
                if k >= 1:
                    arr.pop((r, k), None)
                    gseq.pop((r, k - 1), None)
        return deliv, per_link

    # --------------------------------------------------------------- events
    def _run_events(self, ids, nbytes, ready_t, rank, rid, routes, log):
        M = len(nbytes)
        lat = self.latency_ticks
        names = self.link_names
        q = EventQueue(log=log)
        rec = q.record if log else None
        nb = nbytes.tolist()
        rdy = ready_t.tolist()
        rid_l = rid.tolist()
        mid = ids.tolist()  # logs name messages by msg_id
        # per message: link list, per-hop durations, per-hop input ports
        route_dur = {}

        def hop_durs(m):
            r = rid_l[m]
            key = (r, nb[m])
            d = route_dur.get(key)
            if d is None:
                d = []
                for L in routes[r]:
                    bw = self.link_bandwidth.get(names[L], self.bandwidth)
                    d.append(int(np.rint(nb[m] / (bw * self.tick))))
                route_dur[key] = d
            return d

        port_of = {L: self._in_port.get(names[L]) for r in routes for L in r}
        nports = {L: self._n_ports[names[L]] for r in routes for L in r}
        free = dict.fromkeys(port_of, 0)
        rr = dict.fromkeys(port_of, 0)
        waiting = dict.fromkeys(port_of, 0)
        qs = {L: [deque() for _ in range(nports[L])] for L in port_of}
        starts = {L: [] for L in port_of}
        dlist = {L: [] for L in port_of}
        who = {L: [] for L in port_of}
        deliv = [0] * M
        srcq: dict[int, deque] = {}
        for m in np.argsort(rank, kind="stable").tolist():
            srcq.setdefault(routes[rid_l[m]][0], deque()).append(m)

        def grant(L, m, k, now):
            d = hop_durs(m)
            end = now + d[k]
            free[L] = end
            starts[L].append(now)
            dlist[L].append(d[k])
            who[L].append(m)
            if rec:
                rec("start", link=names[L], msg=mid[m], hop=k, end=end)
            links = routes[rid_l[m]]
            if k + 1 < len(links):
                a = max(now + lat, end + lat - d[k + 1])
                q.schedule(a, 0, arrive, links[k + 1], m, k + 1)
            else:
                q.schedule(end + lat, 0, deliver, m)
            q.schedule(end, 1, src_arb if k == 0 else arb, L)

        def src_arb(L):
            now = q.now
            dq = srcq[L]
            if free[L] > now or not dq:
                return
            m = dq[0]
            if rdy[m] > now:
                q.schedule(rdy[m], 1, src_arb, L)
                return
            dq.popleft()
            grant(L, m, 0, now)

        def arrive(L, m, k):
            p = port_of[routes[rid_l[m]][k - 1]]
            qs[L][p].append((m, k))
            waiting[L] += 1
            if rec:
                rec("arrive", link=names[L], msg=mid[m], port=p)
            if free[L] <= q.now:
                q.schedule(q.now, 1, arb, L)

        def arb(L):
            now = q.now
            if free[L] > now or not waiting[L]:
                return
            ql, n, p = qs[L], nports[L], rr[L]
            while not ql[p]:
                p = (p + 1) % n
            m, k = ql[p].popleft()
            waiting[L] -= 1
            rr[L] = (p + 1) % n
            grant(L, m, k, now)

        def deliver(m):
            deliv[m] = q.now
            if rec:
                rec("deliver", msg=mid[m])

        for L, dq in sorted(srcq.items()):
            q.schedule(rdy[dq[0]], 1, src_arb, L)
        q.run()
        byte_sum = dict.fromkeys(port_of, 0)
        for m in range(M):
            for L in routes[rid_l[m]]:
                byte_sum[L] += nb[m]
        per_link = {L: (np.asarray(starts[L], dtype=np.int64),
                        np.asarray(dlist[L], dtype=np.int64), byte_sum[L],
                        np.asarray(who[L], dtype=np.int64)) for L in port_of}
        return np.asarray(deliv, dtype=np.int64), per_link, (q.log if log else None)


def _pair_ids(srcs, dsts, src_id=None, dst_id=None):
    """Route id of each message: distinct (src, dst) pairs numbered in order
    of first appearance; returns (ids, pairs).  src_id / dst_id: integer
    codes of the names (one per name), if the caller has them: grouped by
    np.unique instead of a dict lookup per message."""
    if not len(srcs):
        return np.zeros(0, np.int64), []
    if src_id is None or dst_id is None:
        pair_rid: dict = {}
        rid = np.fromiter((pair_rid.setdefault(p, len(pair_rid)) for p in zip(srcs, dsts)),
                          dtype=np.int64, count=len(srcs))
        return rid, list(pair_rid)
    si = np.asarray(src_id, np.int64)
    di = np.asarray(dst_id, np.int64)
    if si.shape != (len(srcs),) or di.shape != (len(srcs),) or si.min() < 0 or di.min() < 0:
        raise ValueError("src_id / dst_id must be non-negative integers, one per message")
    nd = int(di.max()) + 1
    code = si * nd + di
    cu, first, inv = np.unique(code, return_index=True, return_inverse=True)
    by_first = np.argsort(first, kind="stable")
    num = np.empty(len(cu), np.int64)
    num[by_first] = np.arange(len(cu), dtype=np.int64)
    pairs = [(srcs[i], dsts[i]) for i in first[by_first].tolist()]
    return num[inv.reshape(-1)], pairs
