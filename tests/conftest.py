"""Shared helpers for the rendering-processor tests: small configs, scenes
rendered through the MANNA geometry process, window-space triangles."""
from __future__ import annotations

import faulthandler
import os
import sys
import tempfile

import numpy as np
import pytest

from manna.channels import channels
from manna.mesh import make_builtin_fixed
from manna.pipeline import node_frame
from manna.reflectance import Lighting, reflectance_maps
from manna.scene import model_at
from mannavisa.config import load_config


# ------------------------------------------------------------------ bytecode
#: a test run starts hundreds of interpreters; where the environment asks
#: Python to keep no bytecode (PYTHONDONTWRITEBYTECODE), each of them
#: compiles the project's sources again (0.47 s of CPU to import instead of
#: 0.34 s).  The suite's processes keep theirs instead, outside the
#: checkout, in one cache directory per user (PYTHONPYCACHEPREFIX); what
#: the tests run and check is the same
if os.environ.pop("PYTHONDONTWRITEBYTECODE", None) is not None:
    os.environ.setdefault("PYTHONPYCACHEPREFIX",
                          os.path.join(tempfile.gettempdir(), f"mannavisa-pycache-{os.getuid()}"))
    sys.pycache_prefix = os.environ["PYTHONPYCACHEPREFIX"]
    sys.dont_write_bytecode = False


# ------------------------------------------------------------------ time limits
#: after a test's time limit (pyproject: timeout, method signal) SIGALRM
#: fails the test and the suite goes on.  A test stuck in compiled code (a
#: numba kernel that loops, holding the GIL) never runs that handler, nor
#: any Python thread: this much later faulthandler's own C thread dumps
#: every thread's stack (the test function's frame names the test) on the
#: terminal and ends pytest with status 1
BACKSTOP_S = 30.0
_TERMINAL: list = []


def _terminal(config):
    """The stderr pytest had before it captured fd 2 (there the dump is
    seen; in the capture file it would be lost with the process)."""
    if not _TERMINAL:
        capman = config.pluginmanager.getplugin("capturemanager")
        err = getattr(getattr(capman, "_global_capturing", None), "err", None)
        _TERMINAL.append(os.fdopen(os.dup(getattr(err, "targetfd_save", 2)), "w"))
    return _TERMINAL[0]


#: the time limit of a test marked slow (and not given its own)
SLOW_TIMEOUT_S = 1800


def pytest_collection_modifyitems(config, items):
    for item in items:
        if item.get_closest_marker("slow") and not item.get_closest_marker("timeout"):
            item.add_marker(pytest.mark.timeout(SLOW_TIMEOUT_S))


def pytest_unconfigure(config):
    while _TERMINAL:
        _TERMINAL.pop().close()


@pytest.hookimpl(hookwrapper=True)
def pytest_timeout_set_timer(item, settings):
    yield
    faulthandler.dump_traceback_later(settings.timeout + BACKSTOP_S, exit=True, file=_terminal(item.config))


@pytest.hookimpl(hookwrapper=True)
def pytest_timeout_cancel_timer(item):
    faulthandler.cancel_dump_traceback_later()
    yield


def small_cfg(*sets: str, width: int = 96, height: int = 80) -> dict:
    """The default config at a small frame size plus --set style overrides."""
    return load_config(None, [f"display.width={width}", f"display.height={height}", *sets])


class Scene:
    """A built-in mesh seen by the config's (mono) camera, frame by frame."""

    def __init__(self, cfg: dict, mesh: str = "sphere", resolution: int = 8):
        self.cfg = cfg
        self.mesh = make_builtin_fixed(mesh, resolution)
        ch = channels(cfg)[0]
        self.view, self.proj = ch.view, ch.proj
        self.lighting = Lighting(cfg, self.view)
        self.maps = reflectance_maps(self.lighting, int(cfg["visa"]["rm_size"]))

    def frame(self, f: int):
        """NodeOutput (packed parameter sets, phong side data, stats) of frame f."""
        return node_frame(self.mesh, self.cfg, self.lighting, model_at(self.cfg, f),
                          self.view, self.proj)


def window_triangles(xy_sub: np.ndarray, depth: float | np.ndarray = 0.5) -> np.ndarray:
    """(N, 3, 2) integer vertex positions in 1/256 px -> (N, 3, 4) window
    coordinates (x, y down, depth, 1/w) that setup snaps to themselves."""
    xy_sub = np.asarray(xy_sub, np.int64)
    n = xy_sub.shape[0]
    win = np.empty((n, 3, 4))
    win[:, :, :2] = xy_sub / 256.0
    win[:, :, 2] = depth
    win[:, :, 3] = 1.0
    return win


def area2_sub(xy_sub: np.ndarray) -> np.ndarray:
    """Twice the signed area in (1/256 px)^2, y down: < 0 is what setup keeps."""
    p = np.asarray(xy_sub, np.int64)
    return ((p[:, 1, 0] - p[:, 0, 0]) * (p[:, 2, 1] - p[:, 0, 1])
            - (p[:, 2, 0] - p[:, 0, 0]) * (p[:, 1, 1] - p[:, 0, 1]))


def front(tri) -> np.ndarray:
    """(3, 2) sub-pixel vertices reordered to the winding setup keeps
    (area < 0 in y-down)."""
    t = np.asarray(tri, np.int64).reshape(1, 3, 2)
    if area2_sub(t)[0] > 0:
        t = t[:, ::-1]
    return t[0]


@pytest.fixture
def make_scene():
    return Scene


class ReadoutHLS:
    """An HLS table stub whose RGB spells the 12-bit lightness: R = L >> 4,
    G = L & 15, so tests read the shader's lightness exactly."""

    def __init__(self):
        from visa import fixedpoint as fx
        lv = np.arange(fx.RM_ONE + 1)
        self.array = np.zeros((1, fx.RM_ONE + 1, 3), np.uint8)
        self.array[0, :, 0] = lv >> 4
        self.array[0, :, 1] = lv & 15

    def index(self, hue, sat):
        return np.zeros(len(hue), np.int64)


def read12(img) -> np.ndarray:
    """The 12-bit lightness a ReadoutHLS image spells, per pixel."""
    c = img.astype(np.int64)
    return (c[..., 0] << 4) | c[..., 1]

