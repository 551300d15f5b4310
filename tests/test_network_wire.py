"""Wire envelopes: round trips, every kind of bad envelope -> one-line WireError."""

import struct

import msgpack
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mannavisa.errors import INPUT_ERRORS, UserError, user_message
from network.errors import NetworkError, WireError
from network.host import wire

import wire_kinds  # noqa: F401  (the test-only envelope kinds)
from network.host.wire import (SCHEMA_VERSION, decode_envelope, encode_envelope, pack_array,
                          register_kind, unpack_array)

WHO = "manna node 5 (rank 2)"
REC = np.dtype([("pos", "<f4", (3,)), ("color", "<u1", (4,)), ("id", "<i4")])


def records(n):
    a = np.zeros(n, dtype=REC)
    a["pos"] = np.arange(3 * n, dtype=np.float32).reshape(n, 3)
    a["id"] = np.arange(n) * 7
    a["color"] = 200
    return a


def paramsets(n=5):
    a = records(n)
    return encode_envelope("paramsets", 5, {"n": n, "record_size": REC.itemsize,
                                         "data": a.tobytes()})


def raw(body, kind="paramsets", v=SCHEMA_VERSION, src=5, magic="MV", **extra):
    top = {"magic": magic, "v": v, "kind": kind, "src": src, "body": body, **extra}
    return msgpack.packb(top, use_bin_type=True)


def bad(data, match, **kw):
    with pytest.raises(WireError) as ei:
        decode_envelope(data, sender_name=WHO, **kw)
    msg = user_message(ei.value)
    assert msg.startswith(f"frame from {WHO}: "), msg
    assert "\n" not in msg
    assert match in msg, msg
    return msg


def test_round_trip_paramsets():
    f = decode_envelope(paramsets(5), expect_kind="paramsets", sender_name=WHO)
    assert (f.kind, f.src, f.version) == ("paramsets", 5, SCHEMA_VERSION)
    got = np.frombuffer(f.body["data"], dtype=REC)
    assert got.tobytes() == records(5).tobytes()


def test_record_buffer_travels_as_bin_not_list():
    data = paramsets(3)
    payload = records(3).tobytes()
    assert msgpack.packb(payload, use_bin_type=True) in data


def test_round_trip_array_helpers():
    for a in (records(4), np.arange(12, dtype="<f8").reshape(3, 4),
              np.zeros((0, 3), dtype="|u1"), np.array([True, False])):
        f = decode_envelope(encode_envelope("array", 1, {"name": "x", "array": pack_array(a)}))
        b = unpack_array(f.body["array"])
        assert b.dtype == a.dtype and b.shape == a.shape and b.tobytes() == a.tobytes()
    assert unpack_array(pack_array(np.arange(3)), copy=True).flags.writeable


def test_pack_array_refuses_object_and_padding():
    with pytest.raises(ValueError):
        pack_array(np.array([object()]))
    with pytest.raises(ValueError):
        pack_array(np.array(["abc"]))
    with pytest.raises(ValueError, match="padding"):
        pack_array(np.zeros(2, dtype=np.dtype([("a", "u1"), ("b", "<f8")], align=True)))


def test_unpack_array_rejects_bad_dicts():
    good = pack_array(np.arange(4, dtype="<i4"))
    for d, match in [({**good, "dtype": "|O"}, "not allowed"),
                     ({**good, "dtype": "<U4"}, "not allowed"),
                     ({**good, "shape": [5]}, "needs 20 bytes"),
                     ({**good, "shape": [-1]}, "shape"),
                     ({**good, "data": [1, 2]}, "not bytes"),
                     ({**good, "extra": 1}, "exactly"),
                     ({**good, "dtype": [["a", "|O"]]}, "not allowed")]:
        with pytest.raises(WireError, match=match):
            unpack_array(d, sender_name=WHO)
    env = raw({"name": "x", "array": {**good, "dtype": "|O"}}, kind="array")
    bad(env, "not allowed")


def test_truncated():
    data = paramsets()
    for cut in (1, 2, 10, len(data) // 2, len(data) - 1):
        bad(data[:cut], "truncated")


def test_garbage():
    bad(b"\xc1\xc1\xc1", "malformed")
    bad(b"", "empty")
    bad(b"\x93\x01\x02\x03", "not a map")
    bad(raw({}, magic="XX"), "magic")
    bad(b"this is not msgpack", "trailing")


def test_wrong_version():
    bad(raw({"n": 0, "record_size": 96, "data": b""}, v=SCHEMA_VERSION + 1),
        f"schema version {SCHEMA_VERSION + 1}, expected {SCHEMA_VERSION}")
    bad(raw({"n": 0, "record_size": 96, "data": b""}, v="1"), "schema version")


def test_wrong_kind():
    bad(paramsets(), "expected kind 'array', got 'paramsets'", expect_kind="array")
    bad(raw({}, kind="nonsense"), "unknown frame kind 'nonsense'")
    bad(raw({}, kind=7), "kind is int")


def test_wrong_field_type():
    bad(raw({"n": "5", "record_size": 96, "data": b""}), "paramsets.n is str, expected int")
    bad(raw({"n": True, "record_size": 96, "data": b""}), "paramsets.n is bool")
    bad(raw({"n": 0, "record_size": 96, "data": "text"}), "paramsets.data is str")
    bad(raw({"n": 0, "record_size": 96, "data": b""}, src=-1), "src")
    bad(raw({"n": 0, "record_size": 96, "data": b""}, src="5"), "src")
    bad(raw({"n": 0, "record_size": 0, "data": b""}), "record_size: must be > 0")
    bad(raw([1, 2]), "body is list")


def test_missing_and_extra_fields():
    bad(raw({"n": 0, "record_size": 96}), "missing field 'data'")
    bad(raw({"n": 0, "record_size": 96, "data": b"", "x": 1}), "unexpected field 'x'")
    bad(raw({"n": 0, "record_size": 96, "data": b""}, extra=1), "unexpected field(s) extra")
    bad(msgpack.packb({"magic": "MV", "v": 1, "kind": "paramsets", "src": 1}),
        "missing field(s) body")


def test_inconsistent_data_length():
    bad(raw({"n": 3, "record_size": 32, "data": b"x" * 95}),
        "95 bytes of data for n=3 x record_size=32 = 96")


def test_trailing_bytes():
    bad(paramsets() + b"\x00", "1 trailing byte(s)")
    bad(paramsets() + paramsets(), "trailing")


def test_oversized_declared_lengths():
    # bin32 / str32 / array32 / map32 headers claiming ~4 GiB / 4G items.
    for head in (b"\xc6", b"\xdb", b"\xdd", b"\xdf"):
        data = b"\x81\xa4body" + head + struct.pack(">I", 0xFFFFFFFF) + b"\x00" * 8
        msg = bad(data, "")
        assert "truncated" in msg or "too large" in msg
    bad(b"\xdd\xff\xff\xff\xff", "declared length 4294967295 exceeds the 5 byte(s)")


def test_limits_are_enforced(monkeypatch):
    data = paramsets(20)
    monkeypatch.setattr(wire, "MAX_ENVELOPE_BYTES", 100)
    bad(data, "exceeds the 100-byte frame limit")
    monkeypatch.setattr(wire, "MAX_ITEMS", 5)
    bad(msgpack.packb({"magic": "MV", "v": 1, "kind": "array", "src": 1,
                       "body": {"name": "x", "array": [1, 2, 3, 4, 5, 6]}}),
        "declared array length 6 exceeds the limit 5")


def test_ext_types_and_non_str_keys_refused():
    bad(msgpack.packb({"body": msgpack.ExtType(1, b"abc")}), "ext")
    bad(msgpack.packb({1: 2}), "malformed")
    env = msgpack.packb({"magic": "MV", "v": 1, "kind": "array", "src": 1,
                         "body": {"name": "x", "array": {b"dtype": 1}}}, use_bin_type=True)
    bad(env, "map key of type bytes")


def test_deep_nesting_refused():
    bad(b"\x91" * 5000, "nested too deeply")
    register_kind("test_nested", {"x": (list, None)}, replace=True)
    deep = []
    for _ in range(40):
        deep = [deep]
    bad(raw({"x": deep}, kind="test_nested"), "nested deeper")


def test_register_kind_schema_and_whole_body_check():
    register_kind("test_pair", {"a": (int, None), "b": ((float, type(None)), None)},
                  check=lambda body: body["a"] < 10 or "a too big", replace=True)
    f = decode_envelope(encode_envelope("test_pair", 0, {"a": 1, "b": 2.5}))
    assert f.body == {"a": 1, "b": 2.5}
    assert decode_envelope(encode_envelope("test_pair", 0, {"a": 1})).body == {"a": 1}
    bad(raw({"a": 11, "b": None}, kind="test_pair"), "test_pair: a too big")
    with pytest.raises(ValueError):
        register_kind("test_pair", {"a": (int, None)})
    with pytest.raises(ValueError, match="refusing"):
        encode_envelope("test_pair", 0, {"a": "x"})
    with pytest.raises(ValueError, match="unknown frame kind"):
        encode_envelope("no_such_kind", 0, {})


def test_encode_converts_numpy_scalars_and_refuses_arrays():
    f = decode_envelope(encode_envelope("paramsets", np.int64(3),
                                        {"n": np.int32(0), "record_size": np.uint16(96), "data": b""}))
    assert f.src == 3 and type(f.body["n"]) is int
    with pytest.raises(TypeError, match="pack_array"):
        encode_envelope("paramsets", 0, {"n": 0, "record_size": 96, "data": np.zeros(3)})


def test_wire_error_is_the_network_layers_input_error():
    """WireError is the network layer's own type (no UserError); the
    application takes it as bad input and prints the one line a UserError
    of the same text gives (the text WireError had as a UserError)."""
    assert issubclass(WireError, NetworkError) and not issubclass(WireError, UserError)
    assert issubclass(WireError, INPUT_ERRORS)
    for msg in (f"frame from {WHO}: empty frame", f"frame from {WHO}: kind '\x00\n'\n" + "k" * 1000):
        line = user_message(WireError(msg))
        assert line == str(UserError(msg)) and line.isprintable()


def test_no_pickle_anywhere_in_network():
    from pathlib import Path
    root = Path(__file__).resolve().parents[1] / "network"
    files = sorted(root.rglob("*.py"))
    assert {"wire.py", "transport.py", "links.py"} <= {p.name for p in files}
    for p in files:
        text = p.read_text()
        assert "pickle" not in text.replace("never pickle", "").replace("pickled", ""), p
        if p.name != "transport.py":
            assert "import mpi4py" not in text and "from mpi4py" not in text, p


# ------------------------------------------------------------------- fuzzing
def _only_wire_errors(data):
    try:
        decode_envelope(data, sender_name=WHO)
    except WireError as e:
        assert user_message(e).startswith(f"frame from {WHO}: ")
        assert "\n" not in user_message(e)


@settings(max_examples=300, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow])
@given(st.binary(max_size=256))
def test_fuzz_random_bytes(data):
    _only_wire_errors(data)


@settings(max_examples=300, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow])
@given(st.data())
def test_fuzz_mutated_envelopes(data):
    good = bytearray(paramsets(2))
    n = data.draw(st.integers(1, 6))
    for _ in range(n):
        op = data.draw(st.sampled_from(["flip", "cut", "insert"]))
        if op == "flip" and good:
            i = data.draw(st.integers(0, len(good) - 1))
            good[i] = data.draw(st.integers(0, 255))
        elif op == "cut" and good:
            i = data.draw(st.integers(0, len(good) - 1))
            del good[i:i + data.draw(st.integers(1, 8))]
        else:
            i = data.draw(st.integers(0, len(good)))
            good[i:i] = data.draw(st.binary(min_size=1, max_size=8))
    _only_wire_errors(bytes(good))
