"""Run as ``mpiexec -n 3 python tests/mpi_transport_check.py``.

Exercises MPITransport collectives with payloads of different lengths
(including empty ones) and msgpack envelopes; exit 0 on success, 1 otherwise.
"""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

import numpy as np  # noqa: E402

from network.host.transport import MPITransport  # noqa: E402
from network.host.wire import decode_envelope, encode_envelope, pack_array, unpack_array  # noqa: E402

import wire_kinds  # noqa: E402,F401  (the test-only envelope kinds)


def payload(src: int, dst: int) -> bytes:
    # Lengths differ per pair; (1, 2) and every self-send of rank 2 are empty.
    if (src, dst) == (1, 2) or src == dst == 2:
        return b""
    n = 1 + 37 * src + 1001 * dst
    return bytes((src * 7 + dst * 13 + i) % 251 for i in range(n))


def main() -> int:
    t = MPITransport()
    r, n = t.rank, t.size
    errors = []

    def expect(cond, what):
        if not cond:
            errors.append(f"rank {r}: {what}")

    expect(n >= 2, f"needs >= 2 ranks, got {n}")
    got = t.alltoall_bytes([payload(r, d) for d in range(n)])
    for s in range(n):
        expect(got[s] == payload(s, r), f"alltoall from {s}: {len(got[s])} bytes wrong")

    # All-empty exchange must work too.
    expect(t.alltoall_bytes([b""] * n) == [b""] * n, "empty alltoall")

    g = t.gather_bytes(b"x" * (r * 5), root=0)
    if r == 0:
        expect(g == [b"x" * (s * 5) for s in range(n)], f"gather got {g!r:.80}")
    else:
        expect(g is None, "gather on non-root must be None")

    g = t.gather_bytes(bytes([r]) * 3, root=n - 1)
    if r == n - 1:
        expect(g == [bytes([s]) * 3 for s in range(n)], "gather to last rank")

    b = t.bcast_bytes(b"hello from root" if r == 0 else None, root=0)
    expect(b == b"hello from root", f"bcast got {b!r}")
    b = t.bcast_bytes(b"" if r == 1 else None, root=1)
    expect(b == b"", f"empty bcast got {b!r}")

    # Envelopes with a packed numpy record array end to end.
    rec = np.zeros(4 + r, dtype=[("x", "<f4"), ("id", "<i4")])
    rec["id"] = np.arange(4 + r) + 100 * r
    envs = [encode_envelope("array", r, {"name": f"to{d}", "array": pack_array(rec)})
            for d in range(n)]
    for s, data in enumerate(t.alltoall_bytes(envs)):
        env = decode_envelope(data, expect_kind="array", sender_name=f"rank {s}")
        a = unpack_array(env.body["array"])
        expect(env.src == s and env.body["name"] == f"to{r}", f"envelope from {s} header")
        expect(a.shape == (4 + s,) and (a["id"] == np.arange(4 + s) + 100 * s).all(),
               f"envelope from {s} array")

    t.barrier()
    ok = np.array([0 if errors else 1], dtype=np.int64)
    allok = np.zeros(1, dtype=np.int64)
    t.comm.Allreduce([ok, t._MPI.INT64_T], [allok, t._MPI.INT64_T], op=t._MPI.MIN)
    for e in errors:
        print(e, file=sys.stderr)
    if r == 0 and allok[0]:
        print(f"mpi transport check passed on {n} ranks")
    return 0 if allok[0] else 1


if __name__ == "__main__":
    sys.exit(main())
