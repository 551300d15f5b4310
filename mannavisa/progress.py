"""What a run tells a person at a terminal, on stderr: a progress bar for
a long run (frames done, the virtual time emulated so far, wall time
against it) and, once, that numba is compiling the kernels, with the time
it has taken so far and, at the end, in all.  Nothing of it when stderr
is not a terminal.  Also: one compile per machine (compile_lock,
precompile) and the parts of the wall time a run's summary shows.

Under the bundled launcher the ranks' stderr is a pipe; the launcher sets
TERMINAL_ENV when its own stderr is a terminal, rank 0 reports each frame
to it (launch.report_progress) and the launcher draws the bar.

The compile notice comes from numba's own compile event ("numba:compile"),
which numba fires only when it compiles: when the kernel's cache index next
to the source (``__pycache__/*.nbi``) is missing or stale for the types the
run calls it with.  A run whose kernels load from the cache says nothing.
Kernels compile lazily, at their first call, so a run compiles only the
kernels it calls.

One compile per machine: every process of this package compiles a kernel
the cache does not hold only while it holds an exclusive lock on one file
per numba cache (compile_lock), so processes started together compile each
kernel once; the others wait and then load what the first one wrote.  A
kernel the cache holds loads without the lock.  The
launcher goes further (launch.precompile): before it starts any rank, it runs the
config's first frame in its own process, so the ranks only load kernels.
"""
from __future__ import annotations

import fcntl
import hashlib
import json
import os
import sys
import tempfile
import threading
import time
from contextlib import contextmanager
from pathlib import Path

from numba.core import event
from tqdm import tqdm

#: set (by the launcher) in a rank's environment: the job's stderr is a terminal
TERMINAL_ENV = "MANNAVISA_TERMINAL"
#: set by the launcher for its ranks: when the command started (time.time())
#: and the seconds it spent compiling before it started them
START_ENV = "MANNAVISA_STARTED_AT"
COMPILED_ENV = "MANNAVISA_COMPILE_S"
#: a run of more frames than this shows a bar
FEW_FRAMES = 3
NOTICE = "mannavisa: compiling kernels, first run only"
#: the packages whose numba kernels the lock covers
_OURS = ("visa", "manna", "network", "mannavisa")


def terminal(stream=None) -> bool:
    stream = sys.stderr if stream is None else stream
    return bool(os.environ.get(TERMINAL_ENV)) or stream.isatty()


def wanted(frames: int, stream=None) -> bool:
    """A bar for this run: more than a few frames, stderr a terminal."""
    return frames > FEW_FRAMES and terminal(stream)


def postfix(virtual_s: float, wall_s: float) -> str:
    ratio = f"{wall_s / virtual_s:.2f}" if virtual_s > 0 else "-"
    return f"virtual {virtual_s * 1e3:.3f} ms, wall/virtual {ratio}"


class FrameProgress:
    """The bar; call it with (frames done, virtual seconds so far, wall
    seconds so far).  It goes at the last frame, before the run's table."""

    def __init__(self, total: int, stream=None):
        self.bar = tqdm(total=total, desc="run", unit="frame", leave=False,
                        file=sys.stderr if stream is None else stream, dynamic_ncols=True)

    def __call__(self, done: int, virtual_s: float, wall_s: float):
        if self.bar.disable:
            return
        self.bar.n = done
        self.bar.set_postfix_str(postfix(virtual_s, wall_s), refresh=False)
        self.bar.refresh()
        if done >= self.bar.total:
            self.close()

    def close(self):
        self.bar.close()


# ------------------------------------------------------------------ compile notice
class _CompileNotice(event.Listener):
    """NOTICE once, when this process first compiles; on a terminal then
    the seconds spent compiling so far, counted on in place (backspaces:
    NOTICE itself is written once), and at finish() the total.  Compiles
    nest (a caller compiles its callees): only the outermost is timed."""

    TICK_S = 1.0

    def __init__(self, stream):
        self.stream = stream
        self.said = False
        self.depth = 0
        self.total = 0.0            # seconds of outermost compiles, finished
        self.t_open = None          # start of the outermost compile running
        self.shown = ""             # the figure last written after NOTICE
        self.lock = threading.RLock()
        self.ticker = None
        self.done = False

    def _out(self):
        return sys.stderr if self.stream is None else self.stream

    def seconds(self) -> float:
        with self.lock:
            return self.total + (time.perf_counter() - self.t_open if self.t_open is not None else 0.0)

    def _live(self) -> bool:
        """Count on in place: only on a real terminal (a pipe to the
        launcher would carry the backspaces as text)."""
        try:
            return self._out().isatty()
        except (AttributeError, ValueError):
            return False

    def _show(self, text: str):
        out = self._out()
        out.write("\b" * len(self.shown) + text + " " * max(0, len(self.shown) - len(text))
                  + "\b" * max(0, len(self.shown) - len(text)))
        out.flush()
        self.shown = text

    def on_start(self, ev):
        with self.lock:
            self.depth += 1
            if self.depth == 1:
                self.t_open = time.perf_counter()
            if not self.said and terminal(self._out()):
                self.said = True
                if self._live():
                    print(NOTICE + ": ", end="", file=self._out(), flush=True)
                    self._show("0 s")
                    self.ticker = threading.Thread(target=self._tick, daemon=True, name="compile notice")
                    self.ticker.start()
                else:
                    print(NOTICE, file=self._out(), flush=True)

    def on_end(self, ev):
        with self.lock:
            self.depth -= 1
            if self.depth == 0 and self.t_open is not None:
                self.total += time.perf_counter() - self.t_open
                self.t_open = None

    def _tick(self):
        while True:
            time.sleep(self.TICK_S)
            with self.lock:
                if self.done:
                    return
                if self.t_open is not None:
                    self._show(f"{self.seconds():.0f} s")

    def finish(self):
        """The total, once, where the notice was counting on."""
        with self.lock:
            if self.said and not self.done and self.shown:
                self.done = True
                self._show(f"{self.seconds():.1f} s")
                self._out().write("\n")
                self._out().flush()
            self.done = True


_NOTICES: list[_CompileNotice] = []


def announce_compiles(stream=None) -> _CompileNotice:
    """Print NOTICE once on stderr (or stream), if it is a terminal, when
    numba first compiles in this process; installing it again changes
    nothing.  Also makes this process take the machine's compile lock."""
    if not _NOTICES:
        n = _CompileNotice(stream)
        event.register("numba:compile", n)
        _NOTICES.append(n)
        serialize_compiles()
    return _NOTICES[0]


def compile_seconds() -> float:
    """Seconds this process has spent compiling kernels, or waiting for its
    compile helper's (0 without the notice)."""
    return _NOTICES[0].seconds() + _WAITED[0] if _NOTICES else 0.0


def notice_said() -> bool:
    """This process has shown the compile notice."""
    return bool(_NOTICES and _NOTICES[0].said)


def compile_finished():
    if _NOTICES:
        _NOTICES[0].finish()


# ------------------------------------------------------------------ one compile per machine
def _cache_key() -> str:
    """Which numba cache this process uses: the package's own __pycache__
    directories, or NUMBA_CACHE_DIR."""
    from numba.core import config as ncfg
    root = Path(__file__).resolve().parents[1]
    return f"{root}|{ncfg.CACHE_DIR or ''}"


def _lock_path(key: str = "") -> Path:
    h = hashlib.sha1(f"{_cache_key()}|{key}".encode()).hexdigest()[:16]
    return Path(tempfile.gettempdir()) / f"mannavisa-compile-{os.getuid()}-{h}.lock"


_HELD = threading.local()
_PROCESS_LOCK = threading.RLock()
_WAITED = [0.0]         # seconds spent waiting for a helper's compile (count_lock_waits)
_COUNT_WAITS = [False]


@contextmanager
def compile_lock(key: str = ""):
    """Exclusive, machine-wide per numba cache and key: held while this
    process compiles the kernel `key` (its module and name), or loads one
    the cache did not hold when it asked, so
    two processes never compile one kernel twice, while different kernels
    compile side by side (launch.precompile uses both cores).  Reentrant
    within the process.  A kernel's compile takes its callees' locks
    inside its own; the call graph has no cycle, so neither have the
    locks.  While a compile helper runs (count_lock_waits), the seconds
    spent waiting for a lock, outside this process's own compiles, are the
    helper compiling: compile_seconds() counts them.  (Elsewhere a wait is
    another process loading a kernel: start-up.)"""
    held = getattr(_HELD, "keys", None)
    if held is None:
        held = _HELD.keys = {}
    if held.get(key):
        held[key] += 1
        try:
            yield
        finally:
            held[key] -= 1
        return
    with _PROCESS_LOCK:
        fd = os.open(_lock_path(key), os.O_RDWR | os.O_CREAT, 0o600)
        try:
            t0 = time.perf_counter()
            fcntl.flock(fd, fcntl.LOCK_EX)
            if _COUNT_WAITS[0] and not (_NOTICES and _NOTICES[0].depth):   # not inside our own compile
                _WAITED[0] += time.perf_counter() - t0
            held[key] = 1
            try:
                yield
            finally:
                held[key] = 0
                fcntl.flock(fd, fcntl.LOCK_UN)
        finally:
            os.close(fd)


def count_lock_waits(on: bool, helper_wait_s: float = 0.0):
    """A compile helper (launch.compile_helper) starts (on) or has ended:
    waits for the kernels' locks meanwhile, and the helper_wait_s spent
    waiting for the helper to end, count as compile time."""
    _COUNT_WAITS[0] = on
    _WAITED[0] += helper_wait_s


def quiet_compiles():
    """This process (launch.precompile's helper) shows no compile notice."""
    for n in _NOTICES:
        n.said = True


_PATCHED: list = []


def _in_cache(disp, sig) -> bool:
    """numba's cache index next to the kernel's source names compiled code
    for this signature (and this source, machine and numba): numba will
    load it rather than compile.  Anything unexpected (another numba's
    internals) answers False: the caller then takes the lock."""
    try:
        cache = disp._cache
        if not getattr(cache, "_enabled", False):
            return False
        key = cache._index_key(sig, disp.targetctx.codegen())
        return key in cache._cache_file._load_index()
    except Exception:                   # noqa: BLE001 - see above
        return False


def serialize_compiles():
    """Make numba's Dispatcher.compile (a cache load, or a compile on a
    miss: numba looks in the cache first) of this package's kernels hold
    compile_lock for that kernel unless the cache already holds it: two
    processes that need the same kernel compile it once, the second loads
    what the first wrote.  Called once per process."""
    if _PATCHED:
        return
    from numba.core.dispatcher import Dispatcher
    orig = Dispatcher.compile

    def compile(self, sig):
        fn = getattr(self, "py_func", None)
        mod = getattr(fn, "__module__", "") or ""
        if mod.split(".")[0] not in _OURS or _in_cache(self, sig):
            # a kernel the cache holds loads without the lock: the ranks of
            # a warm run load theirs side by side, not one after another
            return orig(self, sig)
        with compile_lock(f"{mod}.{getattr(fn, '__qualname__', '')}"):
            return orig(self, sig)

    compile.__wrapped__ = orig
    Dispatcher.compile = compile
    _PATCHED.append(orig)


def _sources_stamp() -> str:
    """What the cached kernels depend on: numba and Python, the cache in
    use, and every module of the packages (path, size, mtime)."""
    import numba
    root = Path(__file__).resolve().parents[1]
    h = hashlib.sha1(f"{numba.__version__}|{sys.version}|{_cache_key()}".encode())
    for pkg in _OURS:
        for p in sorted((root / pkg).rglob("*.py")):
            st = p.stat()
            h.update(f"{p.relative_to(root)}|{st.st_size}|{st.st_mtime_ns}\n".encode())
    return h.hexdigest()


#: config keys that choose which kernels (and signatures) a run calls
KERNEL_KEYS = (("visa", "shading"), ("visa", "paramset_layout"), ("visa", "rm_lazy"),
               ("system", "setup"), ("system", "decomposition"), ("system", "output"))


def kernels_stamp(cfg: dict) -> Path:
    kind = json.dumps([cfg.get(s, {}).get(k) for s, k in KERNEL_KEYS], default=str)
    h = hashlib.sha1(f"{_sources_stamp()}|{kind}".encode()).hexdigest()[:20]
    return Path(tempfile.gettempdir()) / f"mannavisa-kernels-{os.getuid()}-{h}.ok"


# ------------------------------------------------------------------ what the user waited
def process_start() -> float:
    """When the command started (time.time()): the launcher's start for its
    ranks, else this process's own (from /proc: before the interpreter and
    the imports)."""
    env = os.environ.get(START_ENV)
    if env:
        try:
            return float(env)
        except ValueError:
            pass
    try:
        with open("/proc/self/stat") as f:
            ticks = int(f.read().rsplit(")", 1)[1].split()[19])
        with open("/proc/uptime") as f:
            up = float(f.read().split()[0])
        return time.time() - (up - ticks / os.sysconf("SC_CLK_TCK"))
    except (OSError, ValueError, IndexError):
        return _T_IMPORT


_T_IMPORT = time.time()          # no /proc: this module's import, a little late


def launched_compile_s() -> float:
    """Seconds the launcher spent compiling before it started this rank."""
    try:
        return float(os.environ.get(COMPILED_ENV, "0") or 0)
    except ValueError:
        return 0.0


def wall_row(frames_s: float, writing_s: float, virtual_s: float, compile_s: float) -> tuple[str, str]:
    """The summary's wall-time row: what the user waited, from the
    command's start to now, in parts that add up to it (start-up: the
    interpreter, imports, mpiexec, loading the kernels, setting up the
    run; compile; frames: the run, whose wall/virtual is given; writing:
    the outputs after the frames)."""
    waited = time.time() - process_start()
    start_up = max(waited - compile_s - frames_s - writing_s, 0.0)
    waited = start_up + compile_s + frames_s + writing_s
    ratio = f" (wall/virtual {frames_s / virtual_s:.2f})" if virtual_s > 0 else ""
    parts = [f"start-up {start_up:.3f} s"] + ([f"compile {compile_s:.3f} s"] if compile_s > 0 else []) \
        + [f"frames {frames_s:.3f} s{ratio}", f"writing {writing_s:.3f} s"]
    return "wall time", f"{waited:.3f} s  = " + " + ".join(parts)
