"""network/model/topology.py, system.visa_ports: the VISAs as computation
units on cluster ports (the paper's 160-node reading, sec. 2), and the
default that keeps them on free ports of the joining crossbars."""
from __future__ import annotations

import pytest

from mannavisa.config import load_config
from network.errors import TopologyError
from network.model.topology import Topology


def test_160_units_fill_every_joining_port():
    t = Topology.build("clustered", 156, 4, nodes_per_cluster=10, grow=False, visa_ports="cluster")
    assert (len(t.clusters), len(t.joining), len(t.switches)) == (16, 6, 22)
    assert all(len(t.neighbours(j)) == 16 for j in t.joining)          # 16 clusters x 6 = 96 ports
    assert all(len(t.neighbours(c)) == 16 for c in t.clusters)         # 10 units + 6 uplinks
    assert all(t.neighbours(v)[0] in t.clusters for v in t.visas)
    # every node reaches every VISA; one more unit does not fit
    for n in ("manna0", "manna77", "manna155"):
        for v in t.visas:
            r = t.route(n, v)
            assert r[0].startswith(n + "->") and r[-1].endswith("->" + v)
    with pytest.raises(TopologyError, match="clusters exceed"):
        Topology.build("clustered", 157, 4, nodes_per_cluster=10, grow=False, visa_ports="cluster")


def test_default_keeps_the_visas_on_joining_ports():
    a = Topology.build("clustered", 100, 4, nodes_per_cluster=10, grow=False)
    b = Topology.build("clustered", 100, 4, nodes_per_cluster=10, grow=False, visa_ports="joining")
    assert a.links() == b.links()
    assert all(a.neighbours(v)[0] in a.joining for v in a.visas)
    with pytest.raises(TopologyError, match="visa_ports"):
        Topology.build("clustered", 100, 4, visa_ports="nowhere")


def test_config_key_is_checked():
    assert load_config(None)["system"]["visa_ports"] == "joining"
    with pytest.raises(Exception, match="system.visa_ports"):
        load_config(None, ["system.visa_ports=top"])
