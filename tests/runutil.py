"""Shared helpers for the distributed-emulation tests (test_run_*.py,
test_protocol.py): small configs, running `mannavisa run` in a subprocess
with a timeout, reading its outputs, comparing stats, generated scenes,
and looking for leftover worker processes in /proc.

Nothing here writes outside the temporary directories pytest hands out.
"""
from __future__ import annotations

import json
import math
import os
import struct
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = ROOT / "configs"

#: a small display for everything that is not a full-size check
SMALL = ("display.width=160", "display.height=128")
MEDIUM = ("display.width=320", "display.height=256")

#: stats keys that legitimately differ between runs / process counts
VOLATILE = ("wall_time_s", "processes")


def config(name: str) -> str:
    """Path of a shipped config (configs/NAME.toml) as a string."""
    p = CONFIGS / f"{name}.toml"
    assert p.exists(), p
    return str(p)


def cli(*args: str) -> list[str]:
    """argv of `mannavisa ...` for this interpreter (no PATH lookup)."""
    return [sys.executable, "-m", "mannavisa.cli", *args]


def sets(*kv: str) -> list[str]:
    out = []
    for s in kv:
        out += ["--set", s]
    return out


def child_env(**extra) -> dict:
    """Environment for a child `mannavisa`: no inherited fault hook or MPI
    rank variables, plus ``extra``."""
    env = {k: v for k, v in os.environ.items()
           if k != "MANNAVISA_FAULT" and not k.startswith(("PMI_", "PMIX_", "OMPI_", "MPI_LOCAL"))}
    env.setdefault("PYTHONUNBUFFERED", "1")
    env.update({k: str(v) for k, v in extra.items()})
    return env


class Result:
    def __init__(self, proc: subprocess.CompletedProcess, wall: float):
        self.returncode = proc.returncode
        self.stdout = proc.stdout
        self.stderr = proc.stderr
        self.wall = wall

    def __repr__(self):
        return (f"<exit {self.returncode} after {self.wall:.2f} s\n--- stdout\n{self.stdout}"
                f"\n--- stderr\n{self.stderr}>")


def run_cli(args, timeout: float = 120.0, env: dict | None = None, cwd=None) -> Result:
    """Run `mannavisa ARGS` to completion (killed and failed after timeout)."""
    t0 = time.monotonic()
    proc = subprocess.run(cli(*args), capture_output=True, text=True, timeout=timeout,
                          env=child_env() if env is None else env, cwd=cwd,
                          stdin=subprocess.DEVNULL)
    return Result(proc, time.monotonic() - t0)


def run_here(args) -> Result:
    """`mannavisa ARGS` in this process: the same command line, its status
    and output, without an interpreter of its own (for a test whose point
    is the run's outputs, not the process)."""
    import contextlib
    import io

    from mannavisa.cli import main
    out, err = io.StringIO(), io.StringIO()
    t0 = time.monotonic()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main([str(a) for a in args])
    return Result(subprocess.CompletedProcess(args, rc, out.getvalue(), err.getvalue()), time.monotonic() - t0)


def run_job(cfg_name_or_path: str, out: Path, *overrides: str, np_: int | None = None,
            embedded: bool = False, frames: int = 1, timeout: float = 120.0,
            env: dict | None = None, extra=(), here: bool = False) -> Result:
    """`mannavisa run CONFIG --out OUT [--np N | --embedded] --frames F --set ...`
    (here: an --embedded run in this process, run_here)"""
    cfgp = cfg_name_or_path if cfg_name_or_path.endswith(".toml") else config(cfg_name_or_path)
    args = ["run", cfgp, "--out", str(out), "--frames", str(frames), *sets(*overrides), *extra]
    if embedded:
        args.append("--embedded")
    if np_ is not None:
        args += ["--np", str(np_)]
    if here:
        assert embedded and np_ is None and env is None, "in this process: --embedded only"
        return run_here(args)
    return run_cli(args, timeout=timeout, env=loopback_env() if env is None else env)


def load_stats(out: Path) -> dict:
    return json.loads((Path(out) / "stats.json").read_text())


def drop_wall(x):
    """A stats tree without its wall-clock times (wall_s, wall_time_s)."""
    if isinstance(x, dict):
        return {k: drop_wall(v) for k, v in x.items() if k not in ("wall_s", "wall_time_s")}
    if isinstance(x, list):
        return [drop_wall(v) for v in x]
    return x


def comparable(stats: dict) -> dict:
    """stats without the keys that may differ between equivalent runs."""
    return {k: v for k, v in stats.items() if k not in VOLATILE}


def read_pngs(out: Path) -> dict[str, np.ndarray]:
    """{file name: decoded RGB pixels} of every PNG in ``out`` (fully decoded)."""
    from PIL import Image
    res = {}
    for p in sorted(Path(out).glob("*.png")):
        with Image.open(p) as im:
            im.load()
            res[p.name] = np.asarray(im.convert("RGB")).copy()
    return res


def leftovers(out: Path) -> list[str]:
    """Temporary files the atomic writer would leave behind."""
    return sorted(p.name for p in Path(out).iterdir() if p.name.endswith(".tmp"))


def diff_stats(a, b, path="stats") -> list[str]:
    """Human-readable differences between two JSON-like values (exact)."""
    out = []
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b), key=str):
            if k not in a or k not in b:
                out.append(f"{path}.{k}: only in {'first' if k in a else 'second'}")
            else:
                out += diff_stats(a[k], b[k], f"{path}.{k}")
    elif isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            out.append(f"{path}: length {len(a)} != {len(b)}")
        for i, (x, y) in enumerate(zip(a, b)):
            out += diff_stats(x, y, f"{path}[{i}]")
    elif a != b or type(a) is not type(b):
        out.append(f"{path}: {a!r} != {b!r}")
    return out[:40]


def same_run(a, b):
    """The files of two run directories, checkpoints aside, as a run
    promises them: identical but for wall time and process count
    (stats.json less VOLATILE, exactly, types too; every other file byte
    for byte)."""
    fa = sorted(p.name for p in a.iterdir() if p.is_file())
    fb = sorted(p.name for p in b.iterdir() if p.is_file())
    assert fa == fb
    for n in fa:
        if n == "stats.json":
            ja, jb = (json.loads((d / n).read_text()) for d in (a, b))
            for j in (ja, jb):
                for k in VOLATILE:
                    j.pop(k)
            assert diff_stats(ja, jb) == [], n
        else:
            assert (a / n).read_bytes() == (b / n).read_bytes(), n


# ----------------------------------------------------------------- /proc
def worker_processes(marker: str = "mannavisa.worker") -> list[tuple[int, str]]:
    """(pid, cmdline) of live processes whose command line contains marker
    (zombies are not alive: they hold no resources and are reaped by init)."""
    found = []
    me = os.getpid()
    for d in Path("/proc").iterdir():
        if not d.name.isdigit() or int(d.name) == me:
            continue
        try:
            cmd = (d / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
            state = (d / "stat").read_text().rsplit(")", 1)[1].split()[0]
        except (OSError, IndexError):
            continue
        if marker in cmd and state not in ("Z", "X"):
            found.append((int(d.name), cmd.strip()))
    return found


def wait_no_workers(timeout: float = 5.0, marker: str = "mannavisa.worker") -> list:
    """Poll until no worker process is alive; returns what is still there."""
    t_end = time.monotonic() + timeout
    while True:
        left = worker_processes(marker)
        if not left or time.monotonic() > t_end:
            return left
        time.sleep(0.1)


# --------------------------------------------------------- generated scenes
def _write_obj(path: Path, pos: np.ndarray, nrm: np.ndarray, faces: np.ndarray, seed: int):
    """OBJ with per-vertex normals; faces in a fixed pseudo-random order so
    the contiguous per-node split gets a fair sample of the scene."""
    order = np.random.default_rng(seed).permutation(len(faces))
    faces = faces[order]
    lines = [f"# generated by tests/runutil.py: {len(faces)} triangles"]
    lines += [f"v {x:.7f} {y:.7f} {z:.7f}" for x, y, z in pos]
    lines += [f"vn {x:.7f} {y:.7f} {z:.7f}" for x, y, z in nrm]
    lines += [f"f {a}//{a} {b}//{b} {c}//{c}" for a, b, c in (faces + 1)]
    Path(path).write_text("\n".join(lines) + "\n")
    return Path(path)


def _quads(nu: int, nv: int) -> np.ndarray:
    i, j = np.meshgrid(np.arange(nu), np.arange(nv), indexing="ij")
    a = (i * (nv + 1) + j).ravel()
    b = a + (nv + 1)
    c = b + 1
    d = a + 1
    # counter-clockwise seen from +normal side for the grid below
    return np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])


def grid_obj(path: Path, n: int, half: float = 1.0, seed: int = 1) -> Path:
    """A flat n x n grid of quads (2 n^2 triangles) in the z=0 plane,
    |x|,|y| <= half, facing +z (the shipped cameras look down -z from +z)."""
    u = np.linspace(-half, half, n + 1)
    x, y = np.meshgrid(u, u, indexing="ij")
    pos = np.stack([x.ravel(), y.ravel(), np.zeros(x.size)], 1)
    nrm = np.tile([0.0, 0.0, 1.0], (len(pos), 1))
    return _write_obj(path, pos, nrm, _quads(n, n), seed)


def arc_obj(path: Path, nu: int, nv: int, centre=(0.0, 0.0, 0.0), radius: float = 1.0,
            half_angle_deg: float = 105.0, half_height: float = 0.33, seed: int = 2) -> Path:
    """The inside of a cylinder arc around ``centre`` (vertical axis), from
    -half_angle to +half_angle about the -z view direction, facing inwards:
    a panorama that fills every look-around channel."""
    th = np.radians(np.linspace(-half_angle_deg, half_angle_deg, nu + 1))
    hv = np.linspace(-half_height, half_height, nv + 1)
    t, h = np.meshgrid(th, hv, indexing="ij")
    cx, cy, cz = centre
    x = cx + radius * np.sin(t)
    z = cz - radius * np.cos(t)
    pos = np.stack([x.ravel(), (cy + h).ravel(), z.ravel()], 1)
    nrm = np.stack([-np.sin(t).ravel(), np.zeros(t.size), np.cos(t).ravel()], 1)
    return _write_obj(path, pos, nrm, _quads(nu, nv), seed)


def max_link(stats: dict) -> dict:
    return max(stats["links"], key=lambda l: l["utilization"])


def link_into(stats: dict, endpoint: str) -> dict:
    """The one link into an endpoint (its crossbar port), whatever the topology."""
    (l,) = [l for l in stats["links"] if l["name"].endswith("->" + endpoint)]
    return l


def link_out_of(stats: dict, endpoint: str) -> dict:
    (l,) = [l for l in stats["links"] if l["name"].startswith(endpoint + "->")]
    return l


def link(stats: dict, name: str) -> dict:
    for l in stats["links"]:
        if l["name"] == name:
            return l
    raise KeyError(f"no link {name!r} in stats (have {[l['name'] for l in stats['links']]})")


def ratio(a: float, b: float) -> float:
    return a / b if b else math.inf


# ------------------------------------------------- digests (any transport)
def digest_stats(stats: dict) -> str:
    import hashlib
    canon = json.dumps(comparable(json.loads(json.dumps(stats))), sort_keys=True)
    return hashlib.sha256(canon.encode()).hexdigest()


def digest_images(out: Path) -> str:
    import hashlib
    h = hashlib.sha256()
    for name, a in read_pngs(out).items():
        h.update(name.encode() + b"\0" + repr(a.shape).encode() + a.tobytes())
    return h.hexdigest()


def _comms_main(argv) -> int:
    """`mpiexec -n N python tests/runutil.py comms OUTDIR FRAMES CONFIG [k=v ...]`:
    one run body on several communicators (world, a dup, a split, self),
    as mpi4py's own tests do; rank 0 of each prints
    ``DIGEST <label> <size> <stats sha256> <images sha256>``."""
    sys.path.insert(0, str(ROOT))
    from mpi4py import MPI

    from mannavisa.config import load_config
    from mannavisa.system.run import run
    from network.host.transport import MPITransport

    base, frames, cfg_path, overrides = Path(argv[0]), int(argv[1]), argv[2], argv[3:]
    cfg = load_config(cfg_path, overrides)
    world = MPI.COMM_WORLD
    wr = world.Get_rank()
    dup = world.Dup()
    color = wr % 2
    split = world.Split(color, wr)
    comms = [("world", world), ("dup", dup), (f"split{color}", split), (f"self{wr}", MPI.COMM_SELF)]
    try:
        for label, comm in comms:
            tp = MPITransport(comm)
            out = base / label
            if tp.rank == 0:
                out.mkdir(parents=True, exist_ok=True)
            comm.Barrier()
            stats, _ = run(cfg, tp, frames=frames, out_dir=out)
            if tp.rank == 0:
                # one write of the whole line: print() writes the text and
                # the newline apart, so two ranks' lines (the split's two
                # halves print at once) could run together on the pipe
                sys.stdout.write(f"DIGEST {label} {tp.size} {digest_stats(stats)} {digest_images(out)}\n")
                sys.stdout.flush()
            world.Barrier()
    except BaseException as e:  # one line, then end the whole job
        print(f"rank {wr}: {type(e).__name__}: {e}", file=sys.stderr, flush=True)
        world.Abort(1)
    dup.Free()
    split.Free()
    return 0


def mpiexec() -> Path:
    return Path(sys.executable).parent / "mpiexec"


def unreadable_files(out: Path) -> list[str]:
    """What in --out a reader could not use: temporary files of atomic
    writes, PNGs that do not decode, JSON or TOML that does not parse."""
    from PIL import Image
    import tomllib
    probs = []
    if not out.exists():
        return probs
    for p in sorted(out.iterdir()):
        if p.name.endswith(".tmp") or ".tmp." in p.name:
            probs.append(f"temporary file {p.name} left")
        elif p.suffix == ".png":
            try:
                with Image.open(p) as im:
                    im.load()
            except Exception as e:          # noqa: BLE001 - any decode failure counts
                probs.append(f"{p.name} does not decode: {e}")
        elif p.suffix in (".json", ".toml"):
            try:
                (json.loads if p.suffix == ".json" else tomllib.loads)(p.read_text())
            except ValueError as e:
                probs.append(f"{p.name} does not parse: {e}")
    return probs


def bad_ply(path: Path) -> tuple[Path, str]:
    """A binary PLY that fails to load with an error quoting a byte that
    is not printable, and the one line every report of it reads (the file,
    then what is wrong, the byte escaped)."""
    head = ("ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty float x\n"
            "property float y\nproperty float z\nelement f\x8fface 1\n"
            "property list uint int vertex_indices\nend_header\n").encode("latin-1")
    path.write_bytes(head + struct.pack("<9f", 0, 0, 0, 1, 0, 0, 0, 1, 0)
                     + struct.pack("<I3i", 1000, 0, 1, 2))
    return path, f"{path}: truncated binary data (element f\\x8fface, item 0)"


def loopback_env(**extra) -> dict:
    """child_env plus MPICH settings that keep a one-host job on loopback,
    so MPICH never probes real network interfaces (caller's values win)."""
    env = child_env(**extra)
    for k, v in {"HYDRA_LAUNCHER": "fork", "HYDRA_IFACE": "lo",
                 "MPIR_CVAR_CH4_NETMOD": "ofi", "FI_PROVIDER": "tcp",
                 "FI_TCP_IFACE": "lo", "UCX_NET_DEVICES": "lo",
                 "OMP_NUM_THREADS": "1"}.items():
        env.setdefault(k, v)
    return env


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "comms":
        sys.exit(_comms_main(sys.argv[2:]))
    sys.exit(f"usage: {sys.argv[0]} comms OUTDIR FRAMES CONFIG [section.key=value ...]")


def run_pty(args, timeout: float = 180.0, env: dict | None = None, cols: int = 120) -> tuple[int, str]:
    """Run `mannavisa ARGS` with stdin, stdout and stderr on a pseudo
    terminal of `cols` columns; returns (exit status, everything it wrote)."""
    import fcntl
    import pty
    import select
    import termios
    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 40, cols, 0, 0))
    proc = subprocess.Popen(cli(*args), stdin=slave, stdout=slave, stderr=slave, close_fds=True,
                            env=loopback_env() if env is None else env)
    os.close(slave)
    out = b""
    deadline = time.monotonic() + timeout
    try:
        while time.monotonic() < deadline:
            r, _, _ = select.select([master], [], [], 0.2)
            if r:
                try:
                    data = os.read(master, 1 << 16)
                except OSError:          # EIO: every writer has closed the terminal
                    break
                if not data:
                    break
                out += data
            elif proc.poll() is not None:
                break
        else:
            proc.kill()
            raise TimeoutError(f"{args} still running after {timeout} s")
        return proc.wait(timeout=30), out.decode(errors="replace")
    finally:
        os.close(master)
