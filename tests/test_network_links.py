"""Link model, topology and event queue: exact virtual times (1 tick = 1 ps).

At 50 MB/s a byte occupies a link for 20000 ticks; latency 1 us = 1e6 ticks.
"""

import random

import numpy as np

import pytest

from mannavisa.errors import INPUT_ERRORS, user_message
from network.errors import NetworkConfigError, TopologyError
from network.model.links import NetworkModel
from network.model.topology import Topology, split_link
from network.model.vtime import Event, EventQueue

US = 1_000_000          # ticks per microsecond
BYTE = 20_000           # ticks per byte at 50e6 B/s
PSET = 96               # bytes per parameter set (paper)


def sim(top, msgs, **kw):
    return NetworkModel(top).simulate(msgs, **kw)


def both(top, msgs, **model_kw):
    """Simulate with both solvers and insist on identical results."""
    nm = NetworkModel(top, **model_kw)
    a = nm.simulate(msgs, method="sweep")
    b = nm.simulate(msgs, method="events")
    assert a.method == "sweep" and b.method == "events"
    assert a.delivery_ticks.tolist() == b.delivery_ticks.tolist()
    assert a.link_bytes == b.link_bytes
    for n in a.link_names:
        for x, y in zip(a._intervals[n], b._intervals[n]):
            assert x.tolist() == y.tolist(), n
    return a


# ---------------------------------------------------------------- ping-pong
@pytest.mark.parametrize("method", ["sweep", "events"])
def test_ping_pong_tiny_is_latency_bound(method):
    top = Topology.single(2, 0)
    ping = sim(top, [(0, "manna0", "manna1", 1, 0.0, ())], method=method)
    assert ping.delivery_ticks.tolist() == [2 * US + 1 * BYTE]
    t = ping.delivery[0]
    pong = sim(top, [(1, "manna1", "manna0", 1, t, ())], method=method)
    assert pong.delivery_ticks.tolist() == [2 * (2 * US + BYTE)]
    assert pong.delivery[0] == pytest.approx(4e-6 + 2 / 50e6, rel=1e-12)


def test_tiny_message_across_clusters_pays_every_hop():
    top = Topology.clustered(100, 4)
    route = top.route("manna3", "manna57")
    assert len(route) == 4
    r = both(top, [(0, "manna3", "manna57", 1, 0.0, ())])
    assert r.delivery_ticks.tolist() == [4 * US + BYTE]


@pytest.mark.parametrize("method", ["sweep", "events"])
def test_big_message_is_bandwidth_bound(method):
    nbytes = 10_000_000
    r = sim(Topology.single(1, 1), [(0, "manna0", "visa0", nbytes, 0.0, ())], method=method)
    # Cut-through: the payload time is paid once, not per hop.
    assert r.delivery_ticks.tolist() == [2 * US + nbytes * BYTE]
    assert r.delivery[0] == pytest.approx(nbytes / 50e6, rel=1e-3)


def test_slower_downstream_link_waits_for_the_tail():
    top = Topology.single(1, 1)
    # VISA input twice as fast: hop 1 may not finish before the tail arrives.
    r = both(top, [(0, "manna0", "visa0", PSET, 0.0, ())],
             link_bandwidth={"xbar0->visa0": 100e6})
    end0 = PSET * BYTE
    assert r.link_intervals("xbar0->visa0")[0][0] == pytest.approx(
        (end0 + US - PSET * BYTE // 2) * 1e-12)
    assert r.delivery_ticks.tolist() == [end0 + US + US]


# ------------------------------------------------------ contention / fairness
def test_two_senders_into_one_port_second_waits():
    top = Topology.single(2, 1)
    r = both(top, [(0, "manna0", "visa0", PSET, 0.0, ()),
                   (1, "manna1", "visa0", PSET, 0.0, ())])
    d = PSET * BYTE
    # Both heads reach xbar0 at 1 us; round robin starts at port 0.
    assert r.delivery_ticks.tolist() == [US + d + US, US + 2 * d + US]
    assert r.link_busy_ticks["xbar0->visa0"] == 2 * d


def test_fair_alternation_with_many_messages():
    top = Topology.single(2, 1)
    n = 20
    msgs = [(s * 100 + k, f"manna{s}", "visa0", PSET, 0.0, (k,))
            for s in range(2) for k in range(n)]
    r = both(top, msgs)
    d = PSET * BYTE
    for s in range(2):
        for k in range(n):
            got = r.delivery_of(s * 100 + k)
            assert round(got * 1e12) == US + (2 * k + s + 1) * d + US
    starts = r.link_intervals("xbar0->visa0")[0]
    assert len(starts) == 2 * n


def test_round_robin_skips_empty_ports_then_returns():
    top = Topology.single(3, 1)
    d = PSET * BYTE
    # manna0 floods, manna2 sends one message that arrives mid-stream.
    msgs = [(k, "manna0", "visa0", PSET, 0.0, (k,)) for k in range(5)]
    msgs.append((99, "manna2", "visa0", PSET, 2e-6, (0,)))
    r = both(top, msgs)
    # Grants at 1, 2.92, 4.84 us; manna2's head arrives at 3 us, so at
    # 4.84 us the pointer (past port 0) finds port 2 before port 0 again.
    assert round(r.delivery_of(99) * 1e12) == US + 2 * d + d + US
    assert round(r.delivery_of(2) * 1e12) == US + 3 * d + d + US


def test_source_sends_in_order_key_order_even_if_later_ready():
    top = Topology.single(1, 1)
    d = PSET * BYTE
    msgs = [(7, "manna0", "visa0", PSET, 0.0, (1, 0)),
            (3, "manna0", "visa0", PSET, 5e-6, (0, 9))]
    r = both(top, msgs)
    assert round(r.delivery_of(3) * 1e12) == 5 * US + d + 2 * US
    assert round(r.delivery_of(7) * 1e12) == 5 * US + 2 * d + 2 * US


def test_ragged_order_keys_sort_lexicographically():
    top = Topology.single(1, 1)
    d = PSET * BYTE
    msgs = [(1, "manna0", "visa0", PSET, 0.0, (1,)),
            (2, "manna0", "visa0", PSET, 0.0, (0, 5)),
            (3, "manna0", "visa0", PSET, 0.0, ()),
            (4, "manna0", "visa0", PSET, 0.0, (0,))]
    r = both(top, msgs)
    order = sorted(msgs, key=lambda m: m[5])
    for k, m in enumerate(order):
        assert round(r.delivery_of(m[0]) * 1e12) == (k + 1) * d + 2 * US
    assert [m[0] for m in order] == [3, 4, 2, 1]


def test_eight_senders_saturate_the_visa_link():
    top = Topology.single(8, 1)
    per = 100
    msgs = [(s * per + k, f"manna{s}", "visa0", PSET, 0.0, (k,))
            for s in range(8) for k in range(per)]
    r = both(top, msgs)
    d = PSET * BYTE
    busy = 8 * per * d
    assert r.end_ticks == US + busy + US
    u = r.utilisation
    assert u["xbar0->visa0"] == pytest.approx(busy / (busy + 2 * US))
    assert u["xbar0->visa0"] > 0.99
    assert u["manna0->xbar0"] == pytest.approx(per * d / (busy + 2 * US))
    w = r.utilisation_window(10e-6, 1000e-6)
    assert w["xbar0->visa0"] == 1.0
    assert w["visa0->xbar0"] == 0.0
    # Paper: one VISA link bounds the rate at 50e6 / 96 ~ 520K sets/s.
    rate = 8 * per / r.makespan
    assert 0.99 * 50e6 / PSET < rate <= 50e6 / PSET


def test_per_link_byte_counts():
    top = Topology.clustered(40, 2)
    rnd = random.Random(7)
    msgs = []
    for i in range(400):
        s = f"manna{rnd.randrange(40)}"
        d = rnd.choice(["visa0", "visa1", f"manna{rnd.randrange(40)}"])
        if d == s:
            continue
        msgs.append((i, s, d, rnd.randint(PSET, 6144), rnd.random() * 1e-4, (i,)))
    r = both(top, msgs)
    want = dict.fromkeys(top.links(), 0)
    for _, s, d, nb, _, _ in msgs:
        for ln in top.route(s, d):
            want[ln] += nb
    assert r.link_bytes == want
    assert set(r.link_bytes) == set(top.links())
    for ln, b in r.link_bytes.items():
        assert r.link_busy_ticks[ln] == b * BYTE


def test_used_links_and_zero_for_unused():
    top = Topology.single(3, 2)
    r = both(top, [(0, "manna1", "visa1", 10, 0.0, ())])
    nonzero = {k for k, v in r.link_bytes.items() if v}
    assert nonzero == {"manna1->xbar0", "xbar0->visa1"}
    assert r.link_messages["xbar0->visa1"] == 1
    assert r.utilisation["xbar0->visa0"] == 0.0


# --------------------------------------------------------------- transcript
EXPECTED_LOG = [
    (0, 'start', {'link': 'manna0->xbar0', 'msg': 1, 'hop': 0, 'end': 1920000}),
    (0, 'start', {'link': 'manna1->xbar0', 'msg': 3, 'hop': 0, 'end': 1000000}),
    (0, 'start', {'link': 'manna2->xbar1', 'msg': 2, 'hop': 0, 'end': 1920000}),
    (1000000, 'arrive', {'link': 'xbar0->xbar2', 'msg': 1, 'port': 0}),
    (1000000, 'arrive', {'link': 'xbar0->xbar2', 'msg': 3, 'port': 1}),
    (1000000, 'arrive', {'link': 'xbar1->xbar2', 'msg': 2, 'port': 0}),
    (1000000, 'start', {'link': 'xbar0->xbar2', 'msg': 1, 'hop': 1, 'end': 2920000}),
    (1000000, 'start', {'link': 'xbar1->xbar2', 'msg': 2, 'hop': 1, 'end': 2920000}),
    (1920000, 'start', {'link': 'manna0->xbar0', 'msg': 4, 'hop': 0, 'end': 3840000}),
    (2000000, 'arrive', {'link': 'xbar2->visa0', 'msg': 1, 'port': 0}),
    (2000000, 'arrive', {'link': 'xbar2->visa0', 'msg': 2, 'port': 1}),
    (2000000, 'start', {'link': 'xbar2->visa0', 'msg': 1, 'hop': 2, 'end': 3920000}),
    (2920000, 'arrive', {'link': 'xbar0->xbar2', 'msg': 4, 'port': 0}),
    # round robin: port 1 (msg 3) goes before port 0's newly arrived msg 4
    (2920000, 'start', {'link': 'xbar0->xbar2', 'msg': 3, 'hop': 1, 'end': 3920000}),
    (3920000, 'arrive', {'link': 'xbar2->xbar1', 'msg': 3, 'port': 0}),
    (3920000, 'start', {'link': 'xbar2->visa0', 'msg': 2, 'hop': 2, 'end': 5840000}),
    (3920000, 'start', {'link': 'xbar0->xbar2', 'msg': 4, 'hop': 1, 'end': 5840000}),
    (3920000, 'start', {'link': 'xbar2->xbar1', 'msg': 3, 'hop': 2, 'end': 4920000}),
    (4920000, 'deliver', {'msg': 1}),
    (4920000, 'arrive', {'link': 'xbar2->visa0', 'msg': 4, 'port': 0}),
    (4920000, 'arrive', {'link': 'xbar1->manna3', 'msg': 3, 'port': 2}),
    (4920000, 'start', {'link': 'xbar1->manna3', 'msg': 3, 'hop': 3, 'end': 5920000}),
    (5840000, 'start', {'link': 'xbar2->visa0', 'msg': 4, 'hop': 2, 'end': 7760000}),
    (6840000, 'deliver', {'msg': 2}),
    (6920000, 'deliver', {'msg': 3}),
    (8760000, 'deliver', {'msg': 4}),
]


def test_reference_transcript():
    top = Topology.clustered(4, 1, nodes_per_cluster=2, ports=4)
    msgs = [(1, "manna0", "visa0", PSET, 0.0, (0,)),
            (2, "manna2", "visa0", PSET, 0.0, (0,)),
            (3, "manna1", "manna3", 50, 0.0, (0,)),
            (4, "manna0", "visa0", PSET, 0.0, (1,))]
    r = sim(top, msgs, log=True)
    assert r.method == "events"
    assert r.log == EXPECTED_LOG
    assert both(top, msgs).delivery_ticks.tolist() == [4920000, 6840000, 6920000, 8760000]


# -------------------------------------------------------------- determinism
def random_workload(top, n, seed):
    rnd = random.Random(seed)
    eps = top.endpoints
    msgs = []
    for i in range(n):
        s, d = rnd.sample(eps, 2)
        msgs.append((10 * i + 3, s, d, rnd.choice([0, 1, PSET, 500, 6144]),
                     rnd.choice([0.0, rnd.random() * 2e-4]),
                     (rnd.randrange(4), rnd.randrange(4))))
    return msgs


@pytest.mark.parametrize("seed", range(6))
def test_solvers_agree_and_are_deterministic(seed):
    top = (Topology.clustered(35, 3) if seed % 2 else Topology.single(9, 3))
    msgs = random_workload(top, 300, seed)
    a = both(top, msgs)
    b = both(top, msgs)
    assert a.delivery_ticks.tolist() == b.delivery_ticks.tolist()
    shuffled = list(msgs)
    random.Random(seed + 100).shuffle(shuffled)
    c = both(top, shuffled)
    by_id = dict(zip(c.msg_ids.tolist(), c.delivery_ticks.tolist()))
    assert [by_id[m[0]] for m in msgs] == a.delivery_ticks.tolist()
    assert c.link_busy_ticks == a.link_busy_ticks
    assert c.end_ticks == a.end_ticks


def test_solvers_agree_with_mixed_link_speeds():
    top = Topology.clustered(25, 2)
    rnd = random.Random(3)
    speeds = {ln: rnd.choice([20e6, 50e6, 120e6]) for ln in top.links()}
    both(top, random_workload(top, 250, 11), link_bandwidth=speeds)


def test_columns_input_matches_tuples():
    top = Topology.single(4, 2)
    msgs = random_workload(top, 50, 5)
    cols = {k: [m[i] for m in msgs] for i, k in
            enumerate(["msg_id", "src", "dst", "nbytes", "ready_time", "order_key"])}
    a = sim(top, msgs)
    b = sim(top, cols)
    assert a.delivery_ticks.tolist() == b.delivery_ticks.tolist()


def test_bad_messages_are_rejected():
    top = Topology.single(2, 1)
    with pytest.raises(ValueError, match="unique"):
        sim(top, [(1, "manna0", "visa0", 1, 0.0, ()), (1, "manna1", "visa0", 1, 0.0, ())])
    with pytest.raises(ValueError, match="ready_time"):
        sim(top, [(1, "manna0", "visa0", 1, -1.0, ())])
    with pytest.raises(KeyError):
        sim(top, [(1, "manna0", "visa7", 1, 0.0, ())])
    # the network layer's config error; the application's one-line input error
    for kw, what in (({"latency": 0}, "latency"), ({"bandwidth": 0}, "bandwidth")):
        with pytest.raises(NetworkConfigError, match=what) as ei:
            NetworkModel(top, **kw)
        assert isinstance(ei.value, INPUT_ERRORS) and user_message(ei.value) == str(ei.value)


def test_empty_workload():
    r = sim(Topology.single(2, 1), [])
    assert r.makespan == 0 and len(r.delivery) == 0
    assert set(r.utilisation.values()) == {0.0}


# ------------------------------------------------------------------ topology
def test_clustered_paper_configuration():
    # 10 clusters x 10 nodes + 6 top crossbars = the paper's 16 crossbars.
    top = Topology.clustered(100, 4)
    assert len(top.switches) == 16
    assert top.nodes_per_cluster == 10
    for c in range(10):
        nb = top.neighbours(f"xbar{c}")
        assert len(nb) == 16
        assert sum(n.startswith("manna") for n in nb) == 10
        assert [n for n in nb if n.startswith("xbar")] == [f"xbar{10 + u}" for u in range(6)]
    # VISA c on top crossbar c mod 6.
    for c in range(4):
        assert top.neighbours(f"visa{c}") == [f"xbar{10 + c}"]


def test_paper_machine_config():
    """configs/manna-paper-100.toml builds exactly the paper's machine: 10
    cluster crossbars of 10 nodes, 6 joining crossbars, 16 in all, each VISA
    on a free port of a joining crossbar; the same layout cannot hold 160
    nodes (grow_clusters = false: an error naming it, not a bigger machine)."""
    from mannavisa.studies.paper import machine_topology
    top = machine_topology("manna-paper-100.toml")
    assert (len(top.clusters), len(top.joining), len(top.switches)) == (10, 6, 16)
    assert top.nodes_per_cluster == 10 and len(top.nodes) == 100 and len(top.visas) == 4
    for v in top.visas:
        assert top.neighbours(v)[0] in top.joining
    for j in top.joining:
        assert sum(n in top.clusters for n in top.neighbours(j)) == 10
    with pytest.raises(TopologyError, match="no free port"):
        Topology.build("clustered", 160, 4, grow=False)
    # the 160-node reading: 16 clusters of 10 units fill the joining crossbars'
    # 96 ports, so the VISAs are units of the clusters (system.visa_ports)
    big = machine_topology("manna-paper-160.toml")
    assert big.nodes_per_cluster == 10 and len(big.switches) == 22 and len(big.nodes) == 156
    assert all(len(big.neighbours(j)) == 16 for j in big.joining)
    assert all(big.neighbours(v)[0] in big.clusters for v in big.visas)


def test_clustered_160_nodes_4_visa():
    top = Topology.clustered(160, 4)
    assert len(top.nodes) == 160 and len(top.visas) == 4
    assert len(top.endpoints) == 164
    # 16 clusters of 10 would fill every top port; 11 per cluster leaves room.
    assert top.nodes_per_cluster == 11
    assert len(top.switches) == 15 + 5
    for s in top.switches:
        assert len(top.neighbours(s)) <= 16
    for e in top.endpoints:
        assert len(top.neighbours(e)) == 1        # one link per node (paper)
    links = set(top.links())
    for i in range(160):
        for v in top.visas:
            r = top.route(f"manna{i}", v)
            assert len(r) == 3
            assert r[0] == f"manna{i}->xbar{i // 11}"
            assert r[-1].endswith(f"->{v}")
            assert set(r) <= links
            for a, b in zip(r, r[1:]):
                assert split_link(a)[1] == split_link(b)[0]
    with pytest.raises(TopologyError, match="no free port"):
        Topology.clustered(160, 4, grow=False)
    assert len(Topology.clustered(160, 0).switches) == 16 + 6


def test_node_to_node_routes_spread_over_top_switches():
    top = Topology.clustered(100, 0)
    tops = {top.route(f"manna{i}", "manna95")[1] for i in range(10)}
    assert len(tops) == 6
    again = [top.route(f"manna{i}", "manna95") for i in range(10)]
    assert again == [Topology.clustered(100, 0).route(f"manna{i}", "manna95") for i in range(10)]


def test_single_rejects_too_many_endpoints():
    with pytest.raises(TopologyError) as ei:
        Topology.single(16, 1)
    msg = str(ei.value)
    assert "16 MANNA nodes + 1 VISA" in msg and "17" in msg and "clustered" in msg
    # a network config error, which the application prints as this one line
    assert isinstance(ei.value, NetworkConfigError) and isinstance(ei.value, INPUT_ERRORS)
    assert user_message(ei.value) == msg
    assert len(Topology.single(15, 1).switches) == 1


def test_build_kinds():
    assert Topology.build("auto", 12, 4).kind == "single"
    assert Topology.build("auto", 16, 1).kind == "clustered"
    assert Topology.build("clustered", 12, 4).kind == "clustered"
    with pytest.raises(TopologyError, match="unknown kind"):
        Topology.build("torus", 4, 1)


def test_links_and_used_switches():
    top = Topology.clustered(30, 2)
    links = top.links()
    assert len(links) == len(set(links)) == 2 * (30 + 2 + 3 * 6)
    assert "manna3->xbar0" in links and "xbar0->manna3" in links
    routes = [top.route("manna0", "visa0"), top.route("manna1", "visa0")]
    assert top.used_switches(routes) == ["xbar0", "xbar3"]


# -------------------------------------------------------------------- vtime
def test_event_queue_orders_by_time_priority_seq():
    q = EventQueue(log=True)
    out = []
    q.schedule(5, 1, lambda: out.append("t5p1"))
    q.schedule(5, 0, lambda: out.append("t5p0a"))
    q.schedule(5, 0, lambda: out.append("t5p0b"))
    q.schedule(1, 9, lambda: (out.append("t1"), q.record("x", n=1)))
    ev = Event()
    ev.callbacks.append(lambda e: out.append("event"))
    q.schedule(3, 0, ev)
    q.schedule(2, 0, out.append, "args")
    assert q.run() == 5
    assert out == ["t1", "args", "event", "t5p0a", "t5p0b", "t5p1"]
    assert q.log == [(1, "x", {"n": 1})]
    with pytest.raises(ValueError):
        q.schedule(4, 0, print)


def test_event_queue_run_until():
    q = EventQueue()
    out = []
    for t in (1, 2, 3):
        q.schedule(t, 0, out.append, t)
    assert q.run(until=2) == 2
    assert out == [1, 2] and len(q) == 1


@pytest.mark.parametrize("seed", range(6))
def test_round_robin_fast_grants_what_the_reference_grants(seed):
    """network.model.arbiter.round_robin_fast (numba) against _round_robin, the
    plain reference: bursts, gaps, ties, idle ports."""
    from network.model.arbiter import _round_robin, round_robin_fast
    rng = np.random.default_rng(seed)
    n, nports = int(rng.integers(1, 400)), int(rng.integers(1, 17))
    at = np.sort(rng.choice([0, 5, 10**6], size=n) + rng.integers(0, 50, size=n) * int(rng.integers(1, 5000)))
    prt = rng.integers(0, nports, size=n)
    dur = rng.integers(0, 3000, size=n)
    ref = _round_robin(at.tolist(), prt.tolist(), dur.tolist(), nports)
    fast = round_robin_fast(at, prt, dur, nports)
    assert fast[0].tolist() == ref[0] and fast[1].tolist() == ref[1]


def test_pair_ids_number_routes_in_order_of_first_appearance():
    from network.model.links import _pair_ids
    ids, pairs = _pair_ids(["b", "a", "b", "c", "a"], ["x", "x", "x", "y", "y"])
    assert ids.tolist() == [0, 1, 0, 2, 3]
    assert pairs == [("b", "x"), ("a", "x"), ("c", "y"), ("a", "y")]


def test_pair_ids_from_integer_codes_match_the_names():
    from network.model.links import _pair_ids
    rng = np.random.default_rng(2)
    s = rng.integers(0, 7, 300)
    d = rng.integers(0, 3, 300)
    names = ([f"manna{k}" for k in s], [f"visa{k}" for k in d])
    a, pa = _pair_ids(*names)
    b, pb = _pair_ids(*names, s, d)
    assert a.tolist() == b.tolist() and pa == pb
