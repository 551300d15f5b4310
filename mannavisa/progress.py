"""What a run tells a person at a terminal, on stderr: a progress bar for
a long run (frames done, the virtual time emulated so far, wall time
against it) and, once, that numba is compiling the kernels.  Nothing of
it when stderr is not a terminal.

Under the bundled launcher the ranks' stderr is a pipe; the launcher sets
TERMINAL_ENV when its own stderr is a terminal, rank 0 reports each frame
to it (launch.report_progress) and the launcher draws the bar.

The compile notice comes from numba's own compile event ("numba:compile"),
which numba fires only when it compiles: when the kernel's cache index next
to the source (``__pycache__/*.nbi``) is missing or stale for the types the
run calls it with.  A run whose kernels load from the cache says nothing.
Kernels compile lazily, at their first call, so a run compiles only the
kernels it calls."""
from __future__ import annotations

import os
import sys

from numba.core import event
from tqdm import tqdm

#: set (by the launcher) in a rank's environment: the job's stderr is a terminal
TERMINAL_ENV = "MANNAVISA_TERMINAL"
#: a run of more frames than this shows a bar
FEW_FRAMES = 3
NOTICE = "mannavisa: compiling kernels, first run only"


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


class _CompileNotice(event.Listener):
    def __init__(self, stream):
        self.stream = stream
        self.said = False

    def on_start(self, ev):
        stream = sys.stderr if self.stream is None else self.stream
        if not self.said and terminal(stream):
            self.said = True
            print(NOTICE, file=stream, flush=True)

    def on_end(self, ev):
        pass


_NOTICES: list[_CompileNotice] = []


def announce_compiles(stream=None) -> _CompileNotice:
    """Print NOTICE once on stderr (or stream), if it is a terminal, when
    numba first compiles in this process; installing it again changes
    nothing."""
    if not _NOTICES:
        n = _CompileNotice(stream)
        event.register("numba:compile", n)
        _NOTICES.append(n)
    return _NOTICES[0]
