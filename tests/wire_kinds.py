"""Two envelope kinds the wire tests use (tests/test_network_wire.py, the
fuzzers, tests/mpi_transport_check.py): the product's kinds are declared
in mannavisa/system/protocol.py; these only exercise the framing."""
from network.host.wire import _array_check, register_kind, registered_kinds


def _nonneg(v, body):
    return v >= 0 or f"must be >= 0, got {v}"


def _positive(v, body):
    return v > 0 or f"must be > 0, got {v}"


def _paramsets_len(v, body):
    n, rs = body.get("n"), body.get("record_size")
    if type(n) is int and type(rs) is int and len(v) != n * rs:
        return f"{len(v)} bytes of data for n={n} x record_size={rs} = {n * rs}"
    return True


if "paramsets" not in registered_kinds():
    # packed records of a fixed size
    register_kind("paramsets", {
        "n": (int, _nonneg),
        "record_size": (int, _positive),
        "data": (bytes, _paramsets_len),
    })
if "array" not in registered_kinds():
    # a generic numpy payload
    register_kind("array", {
        "name": (str, None),
        "array": (dict, _array_check),
    })
