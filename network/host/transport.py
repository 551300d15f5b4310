"""Byte transports between ranks for the run driver.

Payloads are opaque bytes (wire envelopes).  ``MPITransport`` moves them with
mpi4py's buffer-based collectives only (uppercase ``Alltoallv``/``Gatherv``/
``Bcast`` on numpy uint8 arrays with exchanged counts) so nothing is ever
pickled.  mpi4py is imported lazily inside ``MPITransport``; the rest of the
package never imports it.
"""

from __future__ import annotations

import os
from abc import ABC, abstractmethod

import numpy as np

from ..errors import NetworkConfigError, TransportError

__all__ = ["Transport", "InprocTransport", "MPITransport", "get_transport", "TRANSPORTS"]

TRANSPORTS = ("inproc", "mpi", "auto")


class Transport(ABC):
    rank: int
    size: int

    @abstractmethod
    def alltoall_bytes(self, chunks: list) -> list[bytes]:
        """``chunks[d]`` goes to rank d; returns what every rank sent here."""

    @abstractmethod
    def gather_bytes(self, data: bytes, root: int = 0) -> list[bytes] | None:
        """Rank-ordered list at ``root``, None elsewhere."""

    @abstractmethod
    def bcast_bytes(self, data: bytes | None, root: int = 0) -> bytes:
        """``root``'s bytes on every rank (others pass None)."""

    @abstractmethod
    def barrier(self) -> None: ...

    @abstractmethod
    def abort(self, code: int = 1) -> None: ...

    def _check_root(self, root: int) -> None:
        if not 0 <= root < self.size:
            raise ValueError(f"root {root} out of range for {self.size} rank(s)")

    def _check_chunks(self, chunks) -> list:
        chunks = list(chunks)
        if len(chunks) != self.size:
            raise ValueError(f"alltoall needs {self.size} chunk(s), got {len(chunks)}")
        for c in chunks:
            if not isinstance(c, (bytes, bytearray, memoryview)):
                raise TypeError(f"alltoall chunk must be bytes, got {type(c).__name__}")
        return chunks


class InprocTransport(Transport):
    """One rank in this process (``--embedded`` runs and tests)."""

    rank = 0
    size = 1

    def alltoall_bytes(self, chunks):
        return [bytes(c) for c in self._check_chunks(chunks)]

    def gather_bytes(self, data, root=0):
        self._check_root(root)
        return [bytes(data)]

    def bcast_bytes(self, data, root=0):
        self._check_root(root)
        if data is None:
            raise ValueError("bcast root must pass bytes")
        return bytes(data)

    def barrier(self):
        pass

    def abort(self, code=1):
        raise SystemExit(code)


def _u8(data) -> np.ndarray:
    return np.frombuffer(bytes(data) if isinstance(data, memoryview) else data, dtype=np.uint8)


class MPITransport(Transport):
    def __init__(self, comm=None):
        try:
            from mpi4py import MPI
        except ImportError as e:  # pragma: no cover - depends on install
            raise TransportError(f"transport 'mpi': cannot import mpi4py ({e})") from None
        self._MPI = MPI
        self.comm = MPI.COMM_WORLD if comm is None else comm
        self.rank = self.comm.Get_rank()
        self.size = self.comm.Get_size()
        tasks = _slurm_tasks()
        if comm is None and tasks > 1 and self.size == 1:
            # srun started the tasks but MPI did not join them: each would
            # run the whole job alone and write the same outputs
            raise TransportError(f"transport 'mpi': srun started {tasks} tasks but MPI sees 1 process; "
                                 "start them with MPI's process manager (srun --mpi=pmi2 or pmix, "
                                 "as the MPI library was built) or under mpiexec")

    def alltoall_bytes(self, chunks):
        MPI = self._MPI
        chunks = self._check_chunks(chunks)
        scounts = np.array([len(c) for c in chunks], dtype=np.int64)
        rcounts = np.empty(self.size, dtype=np.int64)
        self.comm.Alltoall([scounts, MPI.INT64_T], [rcounts, MPI.INT64_T])
        sdispl = np.zeros(self.size, dtype=np.int64)
        sdispl[1:] = np.cumsum(scounts)[:-1]
        rdispl = np.zeros(self.size, dtype=np.int64)
        rdispl[1:] = np.cumsum(rcounts)[:-1]
        sbuf = np.frombuffer(b"".join(bytes(c) for c in chunks), dtype=np.uint8)
        # 1-byte minimum so the buffer always has an address.
        rbuf = np.empty(max(1, int(rcounts.sum())), dtype=np.uint8)
        if sbuf.size == 0:
            sbuf = np.zeros(1, dtype=np.uint8)
        self.comm.Alltoallv([sbuf, (scounts, sdispl), MPI.BYTE],
                            [rbuf, (rcounts, rdispl), MPI.BYTE])
        return [rbuf[d:d + c].tobytes() for d, c in zip(rdispl.tolist(), rcounts.tolist())]

    def gather_bytes(self, data, root=0):
        MPI = self._MPI
        self._check_root(root)
        n = np.array([len(data)], dtype=np.int64)
        counts = np.empty(self.size, dtype=np.int64) if self.rank == root else None
        self.comm.Gather([n, MPI.INT64_T], [counts, MPI.INT64_T] if counts is not None else None,
                         root=root)
        sbuf = _u8(data) if len(data) else np.zeros(1, dtype=np.uint8)
        if self.rank != root:
            self.comm.Gatherv([sbuf, int(n[0]), MPI.BYTE], None, root=root)
            return None
        displ = np.zeros(self.size, dtype=np.int64)
        displ[1:] = np.cumsum(counts)[:-1]
        rbuf = np.empty(max(1, int(counts.sum())), dtype=np.uint8)
        self.comm.Gatherv([sbuf, int(n[0]), MPI.BYTE], [rbuf, (counts, displ), MPI.BYTE],
                          root=root)
        return [rbuf[d:d + c].tobytes() for d, c in zip(displ.tolist(), counts.tolist())]

    def bcast_bytes(self, data, root=0):
        MPI = self._MPI
        self._check_root(root)
        n = np.zeros(1, dtype=np.int64)
        if self.rank == root:
            if data is None:
                raise ValueError("bcast root must pass bytes")
            n[0] = len(data)
        self.comm.Bcast([n, MPI.INT64_T], root=root)
        buf = np.empty(max(1, int(n[0])), dtype=np.uint8)
        if self.rank == root and n[0]:
            buf[:] = _u8(data)
        self.comm.Bcast([buf, int(n[0]), MPI.BYTE], root=root)
        return buf[:int(n[0])].tobytes()

    def barrier(self):
        self.comm.Barrier()

    def abort(self, code=1):
        self.comm.Abort(code)


def _slurm_tasks() -> int:
    """Tasks of the Slurm job step this process is one of (srun), or 0."""
    if "SLURM_STEP_ID" not in os.environ:
        return 0
    try:
        return int(os.environ.get("SLURM_STEP_NUM_TASKS") or os.environ.get("SLURM_NTASKS") or 0)
    except ValueError:
        return 0


def _launched_by_mpi() -> bool:
    """Started by an MPI launcher (mpiexec of MPICH or Open MPI, with or
    without a hostfile, or Slurm's srun with several tasks)."""
    env = os.environ
    for k in ("PMI_SIZE", "PMI_RANK", "OMPI_COMM_WORLD_SIZE", "PMIX_RANK", "MPI_LOCALNRANKS"):
        if k in env:
            return True
    return _slurm_tasks() > 1


def get_transport(kind: str = "auto") -> Transport:
    """inproc, mpi, or auto (MPI when started by mpiexec, else inproc)."""
    if kind == "inproc":
        return InprocTransport()
    if kind == "mpi":
        return MPITransport()
    if kind == "auto":
        return MPITransport() if _launched_by_mpi() else InprocTransport()
    raise NetworkConfigError(f"transport: unknown kind {kind!r} (expected one of {', '.join(TRANSPORTS)})")
