"""A link's arbiter: the start times of the messages it carries.  A FIFO
server (a link fed by one input: each node's own link) solved vectorised,
and round-robin arbitration over a switch's input ports (the rule in
links.py's opening comment), as a plain scalar reference (_round_robin)
beside its numba kernel (round_robin_fast); all times int64 ticks."""
from __future__ import annotations

from collections import deque

import numpy as np
from numba import njit


def _fifo(arrive: np.ndarray, dur: np.ndarray) -> np.ndarray:
    """Start times of a FIFO server: start_j = max(arrive_j, end_{j-1})."""
    if len(arrive) == 0:
        return arrive.astype(np.int64)
    S = np.cumsum(dur)
    end = S + np.maximum.accumulate(arrive - (S - dur))
    return end - dur


@njit(cache=True)
def _round_robin_kernel(at, prt, dur, nports, starts, who):
    """_round_robin on arrays: one FIFO per input port as a linked list
    (head, tail, nxt) of arrival indices."""
    n = at.shape[0]
    head = np.full(nports, -1, np.int64)
    tail = np.full(nports, -1, np.int64)
    nxt = np.full(n, -1, np.int64)
    f = at[0] if n else 0
    i = 0
    g = 0
    waiting = 0
    ptr = 0
    while g < n:
        if waiting:
            t = f
        else:
            t = at[i]
            if t < f:
                t = f
        while i < n and at[i] <= t:
            q = prt[i]
            if tail[q] < 0:
                head[q] = i
            else:
                nxt[tail[q]] = i
            tail[q] = i
            i += 1
            waiting += 1
        p = ptr
        while head[p] < 0:
            p += 1
            if p == nports:
                p = 0
        j = head[p]
        head[p] = nxt[j]
        if head[p] < 0:
            tail[p] = -1
        waiting -= 1
        ptr = p + 1 if p + 1 < nports else 0
        starts[g] = t
        who[g] = j
        f = t + dur[j]
        g += 1


def round_robin_fast(at: np.ndarray, prt: np.ndarray, dur: np.ndarray, nports: int):
    """_round_robin in numba (the same grants): (start, arrival index) per
    grant as int64 arrays."""
    n = len(at)
    starts = np.empty(n, np.int64)
    who = np.empty(n, np.int64)
    _round_robin_kernel(np.ascontiguousarray(at, np.int64), np.ascontiguousarray(prt, np.int64),
           np.ascontiguousarray(dur, np.int64), int(nports), starts, who)
    return starts, who


def _round_robin(at: list, prt: list, dur: list, nports: int):
    """One output link with round-robin arbitration over input ports.

    ``at`` sorted arrivals.  Returns (start per grant, arrival index per
    grant), both in grant order."""
    n = len(at)
    qs = [deque() for _ in range(nports)]
    starts = [0] * n
    who = [0] * n
    f = at[0] if n else 0
    i = g = waiting = ptr = 0
    while g < n:
        if waiting:
            t = f
        else:
            t = at[i]
            if t < f:
                t = f
        while i < n and at[i] <= t:
            qs[prt[i]].append(i)
            i += 1
            waiting += 1
        p = ptr
        qp = qs[p]
        while not qp:
            p += 1
            if p == nports:
                p = 0
            qp = qs[p]
        j = qp.popleft()
        waiting -= 1
        ptr = p + 1 if p + 1 < nports else 0
        starts[g] = t
        who[g] = j
        f = t + dur[j]
        g += 1
    return starts, who
