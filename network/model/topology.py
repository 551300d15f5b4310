"""MANNA interconnect topology: crossbar switches, endpoints, routes.

Paper facts modelled here: every MANNA node has exactly one bidirectional
link; the interconnect is built from byte-wide 16x16 crossbars composed
hierarchically; a cluster crossbar joins 10 nodes and spends its other 6
ports on uplinks to 6 top-level crossbars; VISA renderers hang on free
crossbar ports (in the clustered scheme: free ports of the top crossbars).

Names: switches ``xbar<k>``, MANNA nodes ``manna<i>``, VISA renderers
``visa<c>``.  A bidirectional link is two directed links ``"a->b"`` and
``"b->a"``; the simulator treats each directed link as one server.

Routing (``route``) is a deterministic shortest path.  Distances come from a
BFS from the destination over neighbours in natural-name order; walking from
the source, each step goes to a neighbour one hop closer.  When several
neighbours are equally close (in the clustered scheme this only happens at a
cluster crossbar routing node->node between clusters: any top crossbar will
do) the walk takes candidate ``(i_src + i_dst) mod n_candidates`` where
``i_*`` are the endpoint numbers, so traffic between different pairs spreads
over the top crossbars.  Toward a VISA there is never a tie: only the top
crossbar the VISA is attached to lies on a shortest path.
"""

from __future__ import annotations

import math
import re
from collections import deque
from typing import Iterable

from ..errors import TopologyError

__all__ = ["Topology", "link_name", "split_link", "natural_key"]

KINDS = ("single", "clustered", "auto")
# Where the clustered scheme puts the VISAs: on free ports of the joining
# (top) crossbars, or on cluster ports, as computation units (the paper's
# 160-node reading: 16 clusters of 10 fill all 96 joining ports).
VISA_PORTS = ("joining", "cluster")
# Paper: cluster crossbar = 10 nodes + 6 uplinks on a 16x16 crossbar.
PAPER_NODES_PER_CLUSTER = 10
PAPER_PORTS = 16

_NAME_RE = re.compile(r"^([a-z]+)(\d+)$")


def natural_key(name: str) -> tuple:
    """Sort key so that xbar2 < xbar10 (string order would not)."""
    m = _NAME_RE.match(name)
    if m:
        return (m.group(1), int(m.group(2)), "")
    return (name, -1, name)


def link_name(a: str, b: str) -> str:
    return f"{a}->{b}"


def split_link(name: str) -> tuple[str, str]:
    a, sep, b = name.partition("->")
    if not sep:
        raise ValueError(f"not a directed link name: {name!r}")
    return a, b


def _index(name: str) -> int:
    m = _NAME_RE.match(name)
    return int(m.group(2)) if m else 0


class Topology:
    """Switches with numbered ports, endpoints with one link each."""

    def __init__(self, ports: int = PAPER_PORTS, kind: str = "custom"):
        if ports < 2:
            raise TopologyError(f"topology: switches need at least 2 ports, got {ports}")
        self.ports = int(ports)
        self.kind = kind
        self.switches: list[str] = []
        self.nodes: list[str] = []
        self.visas: list[str] = []
        self.nodes_per_cluster: int | None = None
        self.clusters: list[str] = []     # clustered: the cluster crossbars
        self.joining: list[str] = []      # clustered: the crossbars joining them
        # vertex -> neighbours in port order (switch) / the one neighbour
        self._nbrs: dict[str, list[str]] = {}
        # (switch, neighbour) -> port number on that switch
        self._port: dict[tuple[str, str], int] = {}
        self._dist_cache: dict[str, dict[str, int]] = {}
        self._route_cache: dict[tuple[str, str], list[str]] = {}

    # ------------------------------------------------------------ building
    def add_switch(self, name: str) -> str:
        self._new_vertex(name)
        self.switches.append(name)
        return name

    def add_endpoint(self, name: str) -> str:
        self._new_vertex(name)
        if name.startswith("manna"):
            self.nodes.append(name)
        elif name.startswith("visa"):
            self.visas.append(name)
        else:
            raise ValueError(f"endpoint names start with 'manna' or 'visa': {name!r}")
        return name

    def _new_vertex(self, name: str) -> None:
        if "->" in name or name in self._nbrs:
            raise ValueError(f"bad or duplicate vertex name {name!r}")
        self._nbrs[name] = []

    def is_switch(self, name: str) -> bool:
        return name in self._nbrs and not self.is_endpoint(name)

    def is_endpoint(self, name: str) -> bool:
        return name.startswith("manna") or name.startswith("visa")

    def connect(self, a: str, b: str) -> None:
        """One bidirectional link; takes the next free port on switches."""
        for v, w in ((a, b), (b, a)):
            if v not in self._nbrs:
                raise ValueError(f"unknown vertex {v!r}")
            if w in self._nbrs[v]:
                raise ValueError(f"{v} and {w} are already linked")
            if self.is_endpoint(v) and self._nbrs[v]:
                # Paper: each MANNA node (and VISA) has exactly one link.
                raise TopologyError(f"topology: endpoint {v} already has its one link")
            if not self.is_endpoint(v) and len(self._nbrs[v]) >= self.ports:
                raise TopologyError(
                    f"topology: switch {v} has no free port for {w} (all {self.ports} used)")
        for v, w in ((a, b), (b, a)):
            if not self.is_endpoint(v):
                self._port[(v, w)] = len(self._nbrs[v])
            self._nbrs[v].append(w)
        self._dist_cache.clear()
        self._route_cache.clear()

    # -------------------------------------------------------- constructors
    @classmethod
    def single(cls, n_nodes: int, n_visa: int, ports: int = PAPER_PORTS) -> "Topology":
        """All nodes and VISAs on one crossbar."""
        _check_counts(n_nodes, n_visa)
        if n_nodes + n_visa > ports:
            raise TopologyError(
                f"topology 'single': one {ports}-port crossbar cannot join "
                f"{n_nodes} MANNA nodes + {n_visa} VISA ({n_nodes + n_visa} ports needed); "
                f"use topology 'clustered' or 'auto'")
        t = cls(ports, kind="single")
        sw = t.add_switch("xbar0")
        for i in range(n_nodes):
            t.connect(t.add_endpoint(f"manna{i}"), sw)
        for c in range(n_visa):
            t.connect(t.add_endpoint(f"visa{c}"), sw)
        return t

    @classmethod
    def clustered(cls, n_nodes: int, n_visa: int,
                  nodes_per_cluster: int = PAPER_NODES_PER_CLUSTER,
                  ports: int = PAPER_PORTS, grow: bool = True, visa_ports: str = "joining") -> "Topology":
        """The paper's two-level scheme, generalised.

        ``ceil(n / k)`` cluster crossbars hold ``k`` nodes each (node i on
        cluster i // k); each cluster spends its ``ports - k`` other ports on
        one uplink to each of ``ports - k`` top crossbars.  VISA c goes on the
        next free port of top crossbar ``c mod (ports - k)``.

        With k = 10 on 16 ports, 100 nodes give the paper's 10 + 6 = 16
        crossbars.  160 nodes would need 16 clusters, which fills all 16 ports
        of every top crossbar and leaves none for a VISA; with ``grow`` the
        nearest larger k that fits is used instead (160 + 4 VISA -> k = 11:
        15 clusters + 5 tops), otherwise TopologyError.

        ``visa_ports = "cluster"``: the VISAs are computation units of the
        clusters, after the nodes (unit i on cluster i // k, the nodes
        first), and the top crossbars need no free port: 156 nodes + 4
        VISA on k = 10 are 16 clusters whose 96 uplinks fill the 6 tops.
        """
        _check_counts(n_nodes, n_visa)
        if visa_ports not in VISA_PORTS:
            raise TopologyError(f"topology 'clustered': visa_ports must be one of {', '.join(VISA_PORTS)}, "
                                f"got {visa_ports!r}")
        on_cluster = visa_ports == "cluster"
        if not 1 <= nodes_per_cluster < ports:
            raise TopologyError(
                f"topology 'clustered': nodes_per_cluster must be 1..{ports - 1}, "
                f"got {nodes_per_cluster}")
        k = nodes_per_cluster
        while True:
            why = (_clustered_misfit(n_nodes + n_visa, 0, k, ports) if on_cluster
                   else _clustered_misfit(n_nodes, n_visa, k, ports))
            if why is None:
                break
            if not grow or k + 1 >= ports:
                raise TopologyError(
                    f"topology 'clustered': {n_nodes} MANNA nodes + {n_visa} VISA do not fit "
                    f"{ports}-port crossbars with {nodes_per_cluster} nodes per cluster: {why}")
            k += 1
        n_cl = max(1, math.ceil((n_nodes + (n_visa if on_cluster else 0)) / k))
        n_up = ports - k
        t = cls(ports, kind="clustered")
        t.visa_ports = visa_ports
        t.nodes_per_cluster = k
        clusters = [t.add_switch(f"xbar{c}") for c in range(n_cl)]
        tops = [t.add_switch(f"xbar{n_cl + u}") for u in range(n_up)]
        t.clusters, t.joining = clusters, tops
        # Nodes first so they take ports 0..k-1, then uplinks (ports k..).
        for i in range(n_nodes):
            t.connect(t.add_endpoint(f"manna{i}"), clusters[i // k])
        for cl in clusters:
            for top in tops:
                t.connect(cl, top)
        for c in range(n_visa):
            t.connect(t.add_endpoint(f"visa{c}"), clusters[(n_nodes + c) // k] if on_cluster else tops[c % n_up])
        return t

    @classmethod
    def build(cls, kind: str, n_nodes: int, n_visa: int, ports: int = PAPER_PORTS,
              nodes_per_cluster: int = PAPER_NODES_PER_CLUSTER, grow: bool = True,
              visa_ports: str = "joining") -> "Topology":
        """``kind`` in single/clustered/auto (auto: single if it fits);
        clustered: ``nodes_per_cluster``, ``grow`` and ``visa_ports`` as in
        ``clustered`` (grow False: exactly that layout, or TopologyError)."""
        if kind == "single":
            return cls.single(n_nodes, n_visa, ports)
        if kind == "clustered":
            return cls.clustered(n_nodes, n_visa, nodes_per_cluster, ports, grow, visa_ports)
        if kind == "auto":
            _check_counts(n_nodes, n_visa)
            if n_nodes + n_visa <= ports:
                return cls.single(n_nodes, n_visa, ports)
            return cls.clustered(n_nodes, n_visa, nodes_per_cluster, ports, grow, visa_ports)
        raise TopologyError(f"topology: unknown kind {kind!r} (expected one of {', '.join(KINDS)})")

    # ------------------------------------------------------------- queries
    @property
    def endpoints(self) -> list[str]:
        return self.nodes + self.visas

    def neighbours(self, v: str) -> list[str]:
        """Neighbours in port order."""
        return list(self._nbrs[v])

    def port(self, switch: str, neighbour: str) -> int:
        """Port number on ``switch`` of the link to ``neighbour``."""
        return self._port[(switch, neighbour)]

    def links(self) -> list[str]:
        """Every directed link, in natural order of (from, to)."""
        out = [(natural_key(v), natural_key(w), v, w)
               for v, ws in self._nbrs.items() for w in ws]
        out.sort()
        return [link_name(v, w) for _, _, v, w in out]

    def input_ports(self, link: str) -> list[str]:
        """Directed links feeding the output ``link``, by input port number.

        For a link leaving an endpoint the only input is the endpoint itself
        (returned as ``[endpoint]``)."""
        a, _ = split_link(link)
        if self.is_endpoint(a):
            return [a]
        return [link_name(w, a) for w in self._nbrs[a]]

    def _dist_to(self, dst: str) -> dict[str, int]:
        d = self._dist_cache.get(dst)
        if d is not None:
            return d
        if dst not in self._nbrs:
            raise KeyError(f"unknown endpoint {dst!r}")
        d = {dst: 0}
        q = deque([dst])
        while q:
            v = q.popleft()
            if v != dst and self.is_endpoint(v):
                continue  # endpoints never forward traffic
            for w in sorted(self._nbrs[v], key=natural_key):
                if w not in d:
                    d[w] = d[v] + 1
                    q.append(w)
        self._dist_cache[dst] = d
        return d

    def route(self, src: str, dst: str) -> list[str]:
        """Directed links from ``src`` to ``dst`` (see module doc for ties)."""
        key = (src, dst)
        r = self._route_cache.get(key)
        if r is not None:
            return list(r)
        for e in (src, dst):
            if e not in self._nbrs or not self.is_endpoint(e):
                raise KeyError(f"unknown endpoint {e!r}")
        if src == dst:
            raise ValueError(f"route from {src} to itself")
        dist = self._dist_to(dst)
        if src not in dist:
            raise TopologyError(f"topology: no path from {src} to {dst}")
        spread = _index(src) + _index(dst)
        path, v = [], src
        while v != dst:
            cands = [w for w in sorted(self._nbrs[v], key=natural_key)
                     if dist.get(w, -1) == dist[v] - 1
                     and (w == dst or not self.is_endpoint(w))]
            w = cands[spread % len(cands)]
            path.append(link_name(v, w))
            v = w
        self._route_cache[key] = path
        return list(path)

    def used_switches(self, routes: Iterable[Iterable[str]]) -> list[str]:
        """Switches crossed by any of ``routes`` (model only what is needed)."""
        used = set()
        for r in routes:
            for ln in r:
                for v in split_link(ln):
                    if not self.is_endpoint(v):
                        used.add(v)
        return sorted(used, key=natural_key)

    def describe(self) -> str:
        s = (f"{self.kind} topology: {len(self.switches)} crossbars x {self.ports} ports, "
             f"{len(self.nodes)} MANNA nodes, {len(self.visas)} VISA")
        if self.nodes_per_cluster:
            s += (f", {self.nodes_per_cluster} nodes per cluster: {len(self.clusters)} cluster crossbars, "
                  f"{len(self.joining)} joining crossbars, the VISAs on "
                  + ("cluster ports" if getattr(self, "visa_ports", "joining") == "cluster"
                     else "free ports of the joining ones"))
        return s

    def __repr__(self) -> str:
        return f"<Topology {self.describe()}>"


def _check_counts(n_nodes: int, n_visa: int) -> None:
    if int(n_nodes) != n_nodes or n_nodes < 1:
        raise TopologyError(f"topology: need at least 1 MANNA node, got {n_nodes}")
    if int(n_visa) != n_visa or n_visa < 0:
        raise TopologyError(f"topology: VISA count must be >= 0, got {n_visa}")


def _clustered_misfit(n_nodes: int, n_visa: int, k: int, ports: int) -> str | None:
    n_cl = max(1, math.ceil(n_nodes / k))
    n_up = ports - k
    if n_cl > ports:
        return f"{n_cl} clusters exceed the {ports} ports of a top crossbar"
    per_top = math.ceil(n_visa / n_up) if n_visa else 0
    if per_top > ports - n_cl:
        return (f"{n_cl} clusters leave {ports - n_cl} free port(s) per top crossbar, but "
                f"{n_visa} VISA spread over {n_up} tops need {per_top}: no free port for them")
    return None
