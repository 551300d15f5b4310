"""What the network model hands back for a frame's messages: each
message's delivery and ready time, and each link's busy intervals and
grants, in ticks, with the views in seconds that the stats use
(utilisation, busiest links)."""
from __future__ import annotations

import numpy as np


class SimResult:
    """Outcome of ``NetworkModel.simulate``; times in seconds unless *_ticks."""

    def __init__(self, tick, msg_ids, delivery_ticks, ready_ticks, link_names,
                 intervals, link_bytes, method, log, grants=None):
        self.tick = tick
        self.method = method
        self.log = log
        self.msg_ids = msg_ids                  # input order
        self.delivery_ticks = delivery_ticks    # input order
        self.link_names = link_names
        self._intervals = intervals             # name -> (starts, ends) ticks
        self._grants = grants or {}             # name -> message index (input order) per grant
        self.link_bytes = link_bytes
        self.link_messages = {n: int(len(intervals[n][0])) for n in link_names}
        self.start_ticks = int(ready_ticks.min()) if len(ready_ticks) else 0
        self.end_ticks = int(delivery_ticks.max()) if len(delivery_ticks) else 0
        self.link_busy_ticks = {n: int((e - s).sum()) for n, (s, e) in intervals.items()}
        self._index = None

    @property
    def delivery(self) -> np.ndarray:
        return self.delivery_ticks * self.tick

    @property
    def start_time(self) -> float:
        return self.start_ticks * self.tick

    @property
    def end_time(self) -> float:
        return self.end_ticks * self.tick

    @property
    def makespan(self) -> float:
        """From the first ready time to the last delivery."""
        return (self.end_ticks - self.start_ticks) * self.tick

    @property
    def link_busy(self) -> dict[str, float]:
        return {n: b * self.tick for n, b in self.link_busy_ticks.items()}

    @property
    def utilisation(self) -> dict[str, float]:
        span = self.end_ticks - self.start_ticks
        if span <= 0:
            return {n: 0.0 for n in self.link_names}
        return {n: b / span for n, b in self.link_busy_ticks.items()}

    def utilisation_window(self, t0: float, t1: float) -> dict[str, float]:
        """Busy fraction of every directed link within [t0, t1] seconds."""
        a, b = round(t0 / self.tick), round(t1 / self.tick)
        if b <= a:
            raise ValueError(f"empty window [{t0}, {t1}]")
        out = {}
        for n, (s, e) in self._intervals.items():
            out[n] = float((np.clip(e, a, b) - np.clip(s, a, b)).sum()) / (b - a)
        return out

    def link_intervals(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """(start, end) seconds of every message on a link, in grant order."""
        s, e = self._intervals[name]
        return s * self.tick, e * self.tick

    def link_grants(self, name: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(start, end) ticks and the message (index in input order) of
        every grant of a link, in grant order."""
        s, e = self._intervals[name]
        return s, e, self._grants.get(name, np.zeros(0, dtype=np.int64))

    def delivery_of(self, msg_id: int) -> float:
        if self._index is None:
            self._index = {int(m): i for i, m in enumerate(self.msg_ids.tolist())}
        return int(self.delivery_ticks[self._index[msg_id]]) * self.tick

    def busiest(self, k: int = 5) -> list[tuple[str, float]]:
        u = self.utilisation
        return sorted(u.items(), key=lambda kv: (-kv[1], kv[0]))[:k]
