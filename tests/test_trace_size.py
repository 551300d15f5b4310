"""Traces a viewer opens quickly: above GZIP_EVENTS events the trace is
written gzip-compressed, DIR/trace.json.gz (Perfetto's UI opens it as it
is), the same bytes on every run; below, plain DIR/trace.json."""
from __future__ import annotations

import gzip
import json

import numpy as np

from mannavisa.system.trace import GZIP_EVENTS, MANNA, Trace


def _trace(n):
    tr = Trace(range(1), {"config": "x.toml"})
    t0 = np.arange(n, dtype=np.int64) * 1000
    tr.slices(MANNA, "manna0", "parameter sets", t0, t0 + 900, {"bytes": np.full(n, 96)})
    return tr


def test_small_trace_is_plain_json(tmp_path):
    tr = _trace(10)
    p = tr.write(tmp_path / "trace.json")
    assert p == tmp_path / "trace.json" and not (tmp_path / "trace.json.gz").exists()
    assert len(json.loads(p.read_bytes())["traceEvents"]) == 10 + 4   # + process/thread names and orders


def test_large_trace_is_gzip_compressed_and_deterministic(tmp_path):
    tr = _trace(GZIP_EVENTS + 1)
    assert tr.n_events() == GZIP_EVENTS + 1
    p = tr.write(tmp_path / "trace.json")
    assert p == tmp_path / "trace.json.gz" and not (tmp_path / "trace.json").exists()
    raw = p.read_bytes()
    assert raw[:2] == b"\x1f\x8b" and raw[4:8] == b"\0\0\0\0"     # gzip, no time stamp
    data = gzip.decompress(raw)
    assert data == tr.to_bytes()
    assert len(json.loads(data)["traceEvents"]) == GZIP_EVENTS + 1 + 4
    assert len(raw) < len(data) / 5
    (tmp_path / "again").mkdir()
    assert _trace(GZIP_EVENTS + 1).write(tmp_path / "again" / "trace.json").read_bytes() == raw
    # at the threshold itself: still plain
    assert _trace(GZIP_EVENTS).write(tmp_path / "t2.json").name == "t2.json"
