"""Virtual time travels between the models and on the wire as integer
ticks (simtime; issue 22, item 5): no float round trip.

* the records between roles hold ints: the link messages' ready times,
  a frame's Schedule (arrivals, link busy times, the network's end) and
  each VISA's UnitResult.ticks,
  and the seconds of stats.json are those ticks times S_PER_TICK;
* a time past 2^53 ticks, which float64 seconds cannot hold to the tick,
  survives exactly: on the wire (descriptors, schedule, results), into the network
  model (ready_ticks) and into a VISA's frame (arrival ticks);
* float times where the schema says ticks are refused.
"""
from __future__ import annotations

import msgpack
import numpy as np
import pytest

import runutil as U
from mannavisa.config import load_config
from mannavisa.system import protocol
from mannavisa.system.model import SystemModel
from mannavisa.stats import TRIANGLE_KEYS
from mannavisa.system.records import LinkMessages, NodeFinish, Schedule, UnitResult
from network.errors import WireError
from network.host import wire
from network.model.links import NetworkModel
from network.model.topology import Topology
from pinutil import rect_pset
from simtime import HORIZON_TICKS, S_PER_TICK, to_seconds
from visa import paramset as ps
from visa.node import TL_TRIANGLES, TL_WAIT, VisaNode

SMALL = ("display.width=96", "display.height=80", "scene.polygon_pixels=15")
BIG = 2 ** 53 + 1            # ticks: float64 seconds cannot hold it to the tick


def _ints(a) -> bool:
    return isinstance(a, np.ndarray) and a.dtype == np.int64


@pytest.mark.parametrize("extra", [(), ("system.setup=dedicated",),
                                   ("system.decomposition=depth", "system.channels=2")])
def test_the_records_between_roles_carry_ticks(extra):
    cfg = load_config(U.config("mono"), [*SMALL, *extra])
    m = SystemModel(cfg, frames=1)
    nodes = {k: m.make_node(k) for k in range(m.n_nodes)}
    visas = {c: m.make_visa(c) for c in range(len(m.units))}
    scheds = []
    net_frame = m.network_frame
    m.network_frame = lambda *a: scheds.append(net_frame(*a)) or scheds[-1]
    rec, res = m.frame(0, nodes, visas)
    (s,) = scheds
    assert all(_ints(ids) and _ints(arr) for ids, arr in s.arrivals)
    assert type(s.net_end_ticks) is int and s.net_end_ticks > 0
    assert all(type(b) is int and type(busy) is int for _, b, busy in s.links)
    for c, u in res.items():
        assert set(u.ticks) == set(protocol.RESULT_TICKS)
        assert all(type(v) is int for v in u.ticks.values())
        st = rec.stats["channels"][m.unames[c]]
        # the reported seconds are the ticks, formed once
        assert st["end_s"] == to_seconds(u.ticks["end"]) and st["busy_s"] == to_seconds(u.ticks["busy"])
        assert st["fb_stall_s"] == to_seconds(u.ticks["fb_stall"])
        assert st["pipeline_drain_s"] == to_seconds(u.ticks["pipeline_drain"])
        assert u.ticks["end"] == int(u.timeline[-1, 2])


def test_a_time_past_2_53_ticks_survives_the_wire():
    assert round(BIG * S_PER_TICK / S_PER_TICK) != BIG          # what float seconds would lose
    arr = np.array([0, BIG, HORIZON_TICKS - 1], np.int64)
    s = Schedule([(np.arange(3, dtype=np.int64), arr)], [("manna0->xbar0", 10, BIG)], HORIZON_TICKS - 1)
    back = protocol.decode_schedule(protocol.encode_schedule(s), 1)
    assert back.arrivals[0][1].dtype == np.int64 and back.arrivals[0][1].tolist() == arr.tolist()
    assert back.links == [("manna0->xbar0", 10, BIG)] and back.net_end_ticks == HORIZON_TICKS - 1


def _raw_schedule(arr, busy, end) -> bytes:
    """A schedule envelope as a sender that skips the schema would send it."""
    body = {"channels": [[wire.pack_array(np.arange(len(arr), dtype=np.int64)), wire.pack_array(arr)]],
            "links": [["manna0->xbar0", 1, busy]], "net_end_ticks": end}
    return msgpack.packb({"magic": wire.MAGIC, "v": wire.SCHEMA_VERSION, "kind": "schedule", "src": 0,
                          "body": body}, use_bin_type=True)


def test_float_or_out_of_range_times_in_a_schedule_are_refused():
    good = np.array([0, BIG], np.int64)
    assert protocol.decode_schedule(_raw_schedule(good, 3, BIG), 1).arrivals[0][1].tolist() == [0, BIG]
    for arr, busy, end in ((good * S_PER_TICK, 3, BIG),                 # seconds, not ticks
                           (np.array([0, HORIZON_TICKS], np.int64), 3, BIG),
                           (np.array([0, -1], np.int64), 3, BIG),
                           (good, 3, BIG * S_PER_TICK),
                           (good, 3, HORIZON_TICKS),
                           (good, BIG + 1, BIG),                           # busy past the end
                           (good, 1e-9, BIG)):
        with pytest.raises(WireError):
            protocol.decode_schedule(_raw_schedule(arr, busy, end), 1)


def test_the_network_takes_ready_ticks_exactly():
    topo = Topology.build("single", 1, 1)
    net = NetworkModel(topo, 50e6, 1e-6)
    msg = {"msg_id": np.array([1], np.int64), "src": ["manna0"], "dst": ["visa0"],
           "nbytes": np.array([100], np.int64), "order_key": np.array([[0]], np.int64)}
    a = net.simulate({**msg, "ready_ticks": np.array([BIG], np.int64)})
    b = net.simulate({**msg, "ready_ticks": np.array([0], np.int64)})
    assert int(a.delivery_ticks[0]) == BIG + int(b.delivery_ticks[0])
    with pytest.raises(ValueError):
        net.simulate({**msg, "ready_ticks": np.array([1e-6])})


def test_a_visa_frame_takes_its_arrivals_in_ticks():
    cfg = load_config(None, ["display.width=80", "display.height=80", "visa.rm_size=45"])
    node = VisaNode(0, "mono", cfg, None, shade=False)
    p = rect_pset(0, 0, 8, 8)
    st = {"fields": {k: p[k] for k in ps.FIELDS}, "side": None, "n": 1}
    one = np.ones(1, np.int64)
    node.frame_arrays(np.array([BIG], np.int64), np.zeros(1, bool), np.zeros(1, np.int64),
                      np.zeros(1, np.int64), one, [st], {})
    tl = node.timeline
    wait = tl[tl[:, 0] == TL_WAIT]
    tri = tl[tl[:, 0] == TL_TRIANGLES]
    assert wait[0, 2] == BIG and tri[0, 1] == BIG
    assert node.frame_ticks["end"] == int(tl[-1, 2]) > BIG
    with pytest.raises(TypeError):
        node.frame_arrays(np.array([1e-6]), np.zeros(1, bool), np.zeros(1, np.int64),
                          np.zeros(1, np.int64), one, [st], {})


def test_a_result_without_its_ticks_is_refused():
    cfg = load_config(U.config("mono"), list(SMALL))
    m = SystemModel(cfg, frames=1)
    nodes = {k: m.make_node(k) for k in range(m.n_nodes)}
    visas = {c: m.make_visa(c) for c in range(len(m.units))}
    _, res = m.frame(0, nodes, visas)
    u = res[0]
    n_dl = {0: int(u.timeline[:, 4].max()) + 1}
    ok = protocol.decode_results(protocol.encode_results(0, [u]), 0, 1, m.shape, n_dl, set(), True)
    assert ok[0].ticks == u.ticks
    big = UnitResult(0, u.stats, u.timeline, {**u.ticks, "end": BIG, "busy": BIG - 1})
    assert protocol.decode_results(protocol.encode_results(0, [big]), 0, 1, m.shape, n_dl, set(),
                                   True)[0].ticks["end"] == BIG
    for ticks in ({}, {**u.ticks, "end": float(u.ticks["end"])}, {**u.ticks, "busy": u.ticks["end"] + 1}):
        with pytest.raises(WireError):
            protocol.decode_results(protocol.encode_results(0, [UnitResult(0, u.stats, u.timeline, ticks)]),
                                    0, 1, m.shape, n_dl, set(), True)


def test_descriptors_carry_ready_ticks():
    rows = np.array([[0, 0, 0, 100, 1, 0, 0], [0, 1, 0, 100, 1, 0, 0]], np.int64)
    msgs = LinkMessages.from_table(rows, np.array([3, BIG], np.int64))
    fin = [NodeFinish(0, 1e-3, [2], [[0] * len(TRIANGLE_KEYS)])]
    back, f2 = protocol.decode_descriptors(protocol.encode_descriptors(0, msgs, fin), 0, 1, 1, 1)
    assert back.ready_ticks.dtype == np.int64 and back.ready_ticks.tolist() == [3, BIG]
    assert f2[0].finish_s == 1e-3
    secs = LinkMessages.from_table(rows, np.array([3, BIG]) * S_PER_TICK)   # seconds where ticks are due
    with pytest.raises(ValueError, match="ready_ticks"):
        protocol.encode_descriptors(0, secs, fin)
    body = {"rows": wire.pack_array(rows), "ready_ticks": wire.pack_array(secs.ready_ticks),
            "manna": [[0, 1e-3]], "view_sets": [[0, [2], [[0] * len(TRIANGLE_KEYS)]]]}
    raw = msgpack.packb({"magic": wire.MAGIC, "v": wire.SCHEMA_VERSION, "kind": "descriptors", "src": 0,
                         "body": body}, use_bin_type=True)
    with pytest.raises(WireError, match="ready_ticks"):
        protocol.decode_descriptors(raw, 0, 1, 1, 1)
