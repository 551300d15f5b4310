"""Mutation check: does the default test suite catch small slips?

A curated list of small slips (one operator, one bound, one index) across
the VISA stages (scanline initializer, normal vector shader and RM
address, HLS->RGB, Z-filter with its frame counter, frame-buffer bank
model), MANNA's setup (scalar and numba), the network's arbitration and
the wire checks.  Each mutant is (file, exact original snippet,
replacement).  For each one the tracked files of this tree are copied to a
fresh directory (numba's cache lives in __pycache__ next to the sources,
so the copy compiles its kernels anew and never sees a stale cache), the
snippet is replaced, and the default suite runs there.  To save the
compile time of ~40 copies, each copy starts from a warmed copy of the
unmutated tree (sources with their times, numba's cache files) and drops
the cache of the mutated module and of every module that imports it,
directly or not (a jitted function inlines its callees and captures
module constants, and numba checks only its own file's time stamp): what
the mutation can reach is compiled anew, the rest is the cache the
unmutated tree compiled.  Then:

    python -m pytest -q -x -p no:cacheprovider <every test file>

with the copy first on PYTHONPATH (so the subprocesses the tests start,
MPI ranks included, import the mutated copy, not the installed tree).
The test files most likely to catch a mutant run first (the whole suite
still runs if they do not), and -x stops at the first failure, so killed
mutants are quick.  A mutant is killed when the suite fails (which test
first), crashes or times out; it survives when the suite passes.  Row 0 is
the unmutated copy: it must pass, or the harness proves nothing.

    python benchmarks/mutants.py --list          # the mutants
    python benchmarks/mutants.py --check         # every snippet occurs once (also a test)
    python benchmarks/mutants.py --only 3,17     # some of them
    python benchmarks/mutants.py                 # all: the table into docs/testing.md
    python benchmarks/mutants.py --out m.csv     # ... and a CSV
    python benchmarks/mutants.py --table-from a.csv b.csv   # the table from runs in parts
    python benchmarks/mutants.py --only 39-72 --tests test_pin_setup.py --per-test-timeout 120
                                                 # some test files only, each test time-limited
    python benchmarks/mutants.py --table-from a.csv --only 0,39-72 --section issue27
                                                 # a table of some rows, between other markers

The full run takes one to two hours of CPU on the 2-core machine.
"""
from __future__ import annotations

import argparse
import ast
import csv
import functools
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "testing.md"
BEGIN, END = "<!-- mutants:begin -->", "<!-- mutants:end -->"


@dataclass(frozen=True)
class Mutant:
    area: str
    file: str
    old: str
    new: str
    what: str
    first: tuple[str, ...] = ()       # test files to run before the rest
    equiv: str = ""                   # why a survivor changes nothing observable (one line)


M = Mutant
SCAN = ("test_reference.py", "test_framebuffer.py", "test_raster.py", "test_hardening_props.py")
SHADER = ("test_rm_addressing.py", "test_reference.py", "test_lazy_rm.py")
ZF = ("test_zfilter.py", "test_reference.py", "test_stability_frame_counter.py")
FB = ("test_framebuffer.py", "test_reference.py")
SETUP = ("test_fastpath.py", "test_hardening_props.py", "test_raster.py")
NET = ("test_network_links.py",)
WIRE = ("test_network_wire.py", "test_protocol.py", "test_fuzz_inputs.py")
# issue 27: the new tests that pin each area (tests/test_pin_*.py) first
DEDICATED = ("test_pin_setup.py", "test_pin_trace.py", "test_architectures.py")
TILES = ("test_pin_tiles.py", "test_pin_setup.py", "test_architectures.py")
DEPTH = ("test_pin_depth.py", "test_architectures.py")
CKPT = ("test_pin_checkpoint.py", "test_checkpoint.py")
RMPLAN = ("test_pin_scenes.py", "test_scenes.py", "test_checkpoint.py")
DOOR = ("test_pin_scenes.py", "test_screendoor.py")
CAMPATH = ("test_pin_scenes.py", "test_scenes.py")
SIFIFO = ("test_pin_sififo.py", "test_xyz_pipeline.py")
TRACE = ("test_pin_trace.py", "test_trace.py", "test_architectures.py")

MUTANTS: list[Mutant] = [
    # ---- scanline initializer, PCC
    M("SI", "visa/fast/scanline.py", "a = (xl - X_HALF + X_ONE - 1) >> X_FRAC",
      "a = (xl - X_HALF + X_ONE) >> X_FRAC",
      "kernel span: a centre exactly on the left edge left out (top-left rule broken)", SCAN),
    M("SI", "visa/fast/scanline.py", "        return xl, xm, dxl, dxrl",
      "        return xl, xm, dxl, dxll",
      "kernel: the lower short edge takes the wrong slope register", SCAN),
    M("PCC", "visa/fast/scanline.py", "zi = (z + (1 << (Z_FRAC - 1))) >> Z_FRAC",
      "zi = z >> Z_FRAC", "kernel PCC z truncated instead of rounded to 24 bits", SCAN),
    M("SI", "visa/scanline.py", 'xr, dxr = p["xm"], p["dxrl"]', 'xr, dxr = p["xm"], p["dxru"]',
      "reference SI: lower part keeps the upper right slope", SCAN),
    # ---- normal vector shader, Z-divider, RM address
    M("shader", "visa/fast/normal_shader.py", "    v = acc >> N_SHIFT",
      "    v = (acc + (1 << (N_SHIFT - 1))) >> N_SHIFT",
      "kernel 16-bit shader path rounds instead of taking the top bits", SHADER),
    M("shader", "visa/fast/kernel.py", "zlo = ((ax if ax > ay else ay) * zn_k) >> 16",
      "zlo = ((ax if ax < ay else ay) * zn_k) >> 16",
      "kernel rim clamp from min(|xn|, |yn|) instead of the max", SHADER),
    M("shader", "visa/fast/kernel.py", "rm_touch[i2, i1] = 1", "rm_touch[i1, i2] = 1",
      "kernel: lazy-RM touch map transposed", ("test_lazy_rm.py",) + SHADER,
      equiv="rm_touch is read only as its sum (rm_cells_addressed, visa/renderer.py end_frame) and a "
            "transpose maps the touched cells of the square map one to one: same count, same images"),
    M("shader", "visa/fast/normal_shader.py", "        return a >= ((q * zn) << sh)",
      "        return a > ((q * zn) << sh)",
      "cell cache: a quotient exactly on a cell boundary kept in the old cell", SHADER),
    M("shader", "visa/fast/normal_shader.py", "    if q * zn > nn:\n        q -= 1",
      "    if q * zn >= nn:\n        q -= 1",
      "Z-divider: an exact quotient rounded one mantissa step down", SHADER),
    M("shader", "visa/normal_shader.py", "idx = np.floor((np.arctan(q) / np.pi + 0.5) * rm_size)",
      "idx = np.rint((np.arctan(q) / np.pi + 0.5) * rm_size)",
      "arctan table rounds to the nearest cell instead of the cell containing the angle", SHADER),
    M("shader", "visa/fast/kernel.py", "cg = hls[col, min(rms[rmi + 1, i2, i1], RM_ONE), 1]",
      "cg = hls[col, min(rms[rmi + 2, i2, i1], RM_ONE), 1]",
      "coloured light: green read from the blue RM", SHADER),
    # ---- HLS -> RGB
    M("HLS", "visa/hls.py", "    r = _value(m1, m2, h + 120.0)", "    r = _value(m1, m2, h - 120.0)",
      "HLS->RGB: red computed at blue's hue offset", ("test_hls.py", "test_zfilter.py", "test_methods.py")),
    M("HLS", "visa/hls.py", "    l = np.arange(fx.RM_ONE + 1) / fx.RM_ONE",
      "    l = np.arange(fx.RM_ONE + 1) / (fx.RM_ONE + 1)",
      "HLS table: 12-bit lightness scaled by 1/4096 instead of 1/4095", ("test_hls.py", "test_zfilter.py", "test_methods.py")),
    # ---- Z-filter, frame counter memory
    M("Z-filter", "visa/fast/kernel.py", "                                if zi >= zmem[p]:",
      "                                if zi > zmem[p]:",
      "kernel z test LESS turned into LESS-OR-EQUAL", ZF),
    M("Z-filter", "visa/fast/kernel.py",
      "                                zmem[p] = zi\n                                fcm[p] = fc",
      "                                zmem[p] = zi", "kernel: a z write does not store FC in the FCM", ZF),
    M("Z-filter", "visa/zfilter.py", "        if z < self.zmem[p]:", "        if z <= self.zmem[p]:",
      "scalar Z-filter: LESS-OR-EQUAL", ZF),
    M("FCM", "visa/zfilter.py", "        self.fc = (self.fc + 1) & ((1 << self.bits) - 1)",
      "        self.fc = ((self.fc + 1) & ((1 << self.bits) - 1)) or 1",
      "frame counter skips 0 after the wrap (only 2^bits - 1 values)", ZF),
    M("FCM", "visa/fixedpoint.py", "    return (1 << fcm_bits) - 1", "    return 1 << fcm_bits",
      "2^bits FCM segments: an entry can be as old as FC's period (stale z after the wrap)", ZF),
    # ---- frame buffer, eight banks
    M("banks", "visa/fast/framebuffer.py", "bk = (x + 4 * (row & 1)) & 7", "bk = (x + 3 * (row & 1)) & 7",
      "kernel bank of an odd line 3 banks on instead of 4", FB),
    M("banks", "visa/fast/framebuffer.py", "    bank_last[8] = t + t_fbw", "    bank_last[8] = t",
      "image bus: no 25 ns displacement between writes", FB),
    M("banks", "visa/fast/framebuffer.py", "    if hd == bank_ring.shape[1]:",
      "    if hd >= bank_ring.shape[1] - 1:", "bank controller queue one write shorter", FB),
    M("banks", "visa/framebuffer.py", "        self._fill(self.back)",
      "        self._fill(self.front)", "frame-buffer clear wipes the shown half", FB),
    # ---- MANNA setup (scalar)
    M("setup", "manna/setup.py", "    ok = area2 < 0\n", "    ok = area2 <= 0\n",
      "setup keeps zero-area triangles", SETUP),
    M("setup", "manna/setup.py", "    return -((-(ys - (fx.SUBPIXEL >> 1))) >> SP)",
      "    return (ys - (fx.SUBPIXEL >> 1)) >> SP", "first row by floor instead of ceil", SETUP),
    M("setup", "manna/setup.py", "    slope = (2 * num + safe) // (2 * safe)",
      "    slope = num // safe", "edge slope truncated instead of rounded to nearest", SETUP),
    M("setup", "manna/setup.py", "    over = (v < lo) | (v > hi)", "    over = v < lo",
      "saturation to the top of a register not counted", SETUP),
    # ---- MANNA setup (numba)
    M("setup", "manna/fast/setup.py", "    return -((HALF_SUB - ys) >> SP)",
      "    return -((HALF_SUB - ys + 1) >> SP)", "fast setup: a vertex on a row centre starts a row late",
      SETUP),
    M("setup", "manna/fast/setup.py", "        elif r >= b:\n            q += 1", "        elif r > b:\n            q += 1",
      "fast setup floor division: remainder equal to the divisor not corrected", SETUP,
      equiv="dead branch: below 2^52 division rounds monotonically and q + 1 is a float, so a / b >= q + 1 "
            "gives fl(a / b) >= q + 1, i.e. r = a - q b < b always"),
    M("setup", "manna/fast/setup.py", "            if kk > 0:\n                nresc += 1",
      "            if kk > 1:\n                nresc += 1",
      "fast setup: normal planes up to 2x over s1.30 not rescaled", SETUP),
    M("setup", "manna/fast/setup.py", "                cs += (v & 0xFFFF) + (v >> 16)",
      "                cs += v & 0xFFFF", "fast pack: checksum over the low halfwords only", SETUP),
    # ---- network arbitration
    M("network", "network/model/arbiter.py",
      "            tail[p] = -1\n        waiting -= 1\n        ptr = p + 1 if p + 1 < nports else 0",
      "            tail[p] = -1\n        waiting -= 1\n        ptr = p", "numba round robin: the granted port keeps priority", NET),
    M("network", "network/model/arbiter.py", "    end = S + np.maximum.accumulate(arrive - (S - dur))",
      "    end = S + np.maximum.accumulate(arrive - S)", "FIFO link: a message's own duration dropped", NET),
    M("network", "network/model/links.py", "            rr[L] = (p + 1) % n", "            rr[L] = p",
      "event solver: round-robin pointer not advanced", NET),
    M("network", "network/model/links.py",
      "arr[(r, k + 1)] = np.maximum(st + lat, st + d_here + lat - d_next)",
      "arr[(r, k + 1)] = st + lat", "sweep solver: cut-through ignores a slower upstream hop", NET),
    # ---- wire checks
    M("wire", "network/host/wire.py", "    if pos != n:\n", "    if pos > n:\n",
      "decoder: trailing bytes after the envelope accepted", WIRE),
    M("wire", "network/host/wire.py", '            raise _Bad(f"{kind}: unexpected field {f!r}")',
      "            pass", "decoder: unknown body fields accepted", WIRE),
    M("wire", "mannavisa/system/protocol.py", "    if type(k) is int and k not in (1, 3):",
      "    if type(k) is int and k not in (1, 2, 3):", "rm_block: two maps (neither L nor RGB) accepted", WIRE),
    M("wire", "mannavisa/system/protocol.py",
      "            if b[\"side\"] is None and b[\"n\"] and (paramset.mode_of(ctrl) == MODE_PHONG).any():",
      "            if False:", "phong sets without side data accepted (bug 8 back)", WIRE),
    # ---- issue 27: the architectures, scenes, checkpoints and traces
    # dedicated setup processor, MANNA's cost with it
    M("dedicated", "visa/setupproc.py",
      "end = np.maximum.accumulate(np.asarray(arrival_ps, np.int64) - before) + c if len(c) else c",
      "end = np.asarray(arrival_ps, np.int64) + cnt * np.int64(t_set_ps)",
      "setup server: a batch starts on arrival, never queued behind the one before", DEDICATED),
    M("dedicated", "visa/setupproc.py", "return max(int(round(TICKS_PER_S / float(sets_per_s))), 1)",
      "return max(int(TICKS_PER_S / float(sets_per_s)), 1)", "time per set truncated instead of rounded to a ps",
      DEDICATED),
    M("dedicated", "visa/setupproc.py", "width = 1 if table <= 1 << 8 else 2 if table <= 1 << 16 else 3",
      "width = 1 if table <= 1 << 8 else 2 if table < 1 << 16 else 3",
      "triangle record: a 65,536-entry vertex table takes 3-byte indices", DEDICATED),
    M("dedicated", "visa/setupproc.py",
      "return 2 * fx.VREC_XY_BYTES + fx.VREC_Z_BYTES + n * fx.VREC_VALUE_BYTES",
      "return fx.VREC_XY_BYTES + fx.VREC_Z_BYTES + n * fx.VREC_VALUE_BYTES",
      "vertex record: x and y counted as one field", DEDICATED),
    M("dedicated", "manna/node.py", "per_vertex = c.transform + (c.vertex_record if self.dedicated else 0.0)",
      "per_vertex = c.transform", "MANNA cost: the vertex record's cycles not charged", DEDICATED),
    M("dedicated", "manna/node.py", "per_set = c.tri_record if self.dedicated else c.setup",
      "per_set = c.setup", "MANNA cost: dedicated still charged MANNA's setup per set", DEDICATED),
    M("dedicated", "manna/node.py", "runs = 1 + np.bincount(bid[change], minlength=nb)",
      "runs = np.bincount(bid[change], minlength=nb)",
      "record bytes: a batch's first object run carries no attribute header", DEDICATED),
    # tiles
    M("tiles", "manna/node.py", "(hi[:, 0] >= x0 - 1)", "(hi[:, 0] > x0 - 1)",
      "overlap: a triangle ending exactly one pixel before a region not sent to it", TILES),
    M("tiles", "manna/node.py", "(lo[:, 1] <= y1 + 1)", "(lo[:, 1] <= y1)",
      "overlap: the band below a region left out", TILES),
    M("tiles", "manna/node.py", "(c.sort if ci in tiled else 0.0)", "(c.sort if ci not in tiled else 0.0)",
      "MANNA cost: the region sort charged to the views that are not tiled", TILES),
    # checkpoints
    M("checkpoint", "mannavisa/system/checkpoint.py",
      "return self.every > 0 and (f + 1) % self.every == 0 and f + 1 < self.frames",
      "return self.every > 0 and (f + 1) % self.every == 0 and f + 1 <= self.frames",
      "a checkpoint after the last frame too", CKPT),
    M("checkpoint", "mannavisa/system/checkpoint.py",
      "return self.every > 0 and (f + 1) % self.every == 0 and f + 1 < self.frames",
      "return self.every > 0 and f % self.every == 0 and f + 1 < self.frames",
      "checkpoint interval off by one frame", CKPT),
    M("checkpoint", "visa/zfilter.py",
      'self.next_segment = as_int(s["next_segment"], "FCM segment") % self.segments',
      "self.next_segment = 0", "restore: the FCM's next segment to initialise not restored", CKPT),
    M("checkpoint", "mannavisa/system/checkpoint.py", '"frame": f + 1, "config_sha256"',
      '"frame": f, "config_sha256"', "checkpoint names the frame it ended as the next one", CKPT),
    # RM slot planning
    M("RM plan", "manna/rmplan.py", "double = need <= HALF and (first or self.prev_need <= HALF)",
      "double = need < HALF and (first or self.prev_need <= HALF)",
      "exactly half the slots no longer double-buffered", RMPLAN),
    M("RM plan", "manna/rmplan.py", "double = need <= HALF and (first or self.prev_need <= HALF)",
      "double = need <= HALF", "double-buffered after a frame that used more than half the slots",
      RMPLAN),
    M("RM plan", "manna/rmplan.py", "        if s + k > SLOTS:", "        if s + k >= SLOTS:",
      "phases: a set filling the last slot opens a new phase", RMPLAN),
    M("RM plan", "manna/rmplan.py", "            if self.content[slot:slot + k] != want:",
      "            if True:", "a slot holding the map is loaded again", RMPLAN),
    # screen door
    M("screen door", "visa/screendoor.py", "return BAYER4[(y & 3) * 4 + (x & 3)] < lvl",
      "return BAYER4[(x & 3) * 4 + (y & 3)] < lvl", "mask transposed", DOOR),
    M("screen door", "visa/screendoor.py", "return (transp * LEVELS + 127) // 255",
      "return (transp * LEVELS + 128) // 255", "mask level rounds 15.5 - 1/255 up", DOOR),
    M("screen door", "visa/fast/kernel.py", "if door and screened(door, x, row):",
      "if door and screened(door, x - x0, row - y0):", "kernel: the mask fixed to the tile, not the screen",
      DOOR),
    # camera paths
    M("camera path", "manna/camerapath.py",
      "    vel[1:-1] = (vals[2:] - vals[:-2]) / (frames[2:] - frames[:-2])[:, None, None]",
      "    vel[1:-1] = (vals[2:] - vals[:-2]) / 2.0",
      "inner key velocity per key step, not per frame (unequal spacing ignored)", CAMPATH),
    M("camera path", "manna/camerapath.py",
      "    out[..., 2, :] = np.where(n > 0, lin / np.where(n > 0, n, 1.0), lin)", "    pass",
      "up follows the Hermite curve of eye and target instead of the normalised line", CAMPATH),
    # the SI -> PCC FIFO over a frame
    M("SI FIFO", "visa/renderer.py", "        self.si_ring[:] = 0", "        pass",
      "a frame starts with the FIFO entries of the frame before", SIFIFO),
    M("SI FIFO", "visa/renderer.py", "        self.si_state[0] = max(int(self.si_state[0]), self.t)",
      "        self.si_state[0] = int(self.si_state[0])", "an RM load does not hold the SI's input", SIFIFO),
    M("SI FIFO", "visa/fast/kernel.py", "        if g > si_t:\n            si_t = g",
      "        if False:\n            si_t = g", "kernel: the SI starts a batch's spans before it arrives",
      SIFIFO),
    # the trace and the split of a frame's time
    M("trace", "mannavisa/system/trace.py", 'out["manna" if self.manna_end >= self.net_end else "link"] += tail',
      'out["link" if self.manna_end >= self.net_end else "manna"] += tail',
      "split: the tail after the VISA given to the wrong resource", TRACE),
    M("trace", "mannavisa/system/trace.py", '"messages": last - first + 1', '"messages": last - first',
      "link busy period: one message short", TRACE),
    M("trace", "mannavisa/system/trace.py", "busy = int((tl[~wait, 2] - tl[~wait, 1]).sum())",
      "busy = int((tl[:, 2] - tl[:, 1]).sum())", "split: the VISA's waits counted as its busy time", TRACE),
    M("trace", "mannavisa/system/trace.py", "first = np.nonzero(np.append(True, s[1:] != e[:-1]))[0]",
      "first = np.nonzero(np.append(True, s[1:] >= e[:-1]))[0]",
      "link busy periods: grants back to back not merged", TRACE),
    # in mannavisa/system/run.py (depth compositing, the setup schedule's use):
    # to be re-anchored when issue 22 moves that code
    M("depth", "mannavisa/system/units.py", 'out["end_ps"] = int(dl.max()) + t_pix_ps',
      'out["end_ps"] = int(dl.max())',
      "compositing: the merge of the last arriving pixel takes no pixel clock", DEPTH),
    M("depth", "mannavisa/system/units.py",
      "runs = int(np.count_nonzero(m[:, 0])) + int(np.count_nonzero(m[:, 1:] & ~m[:, :-1]))",
      "runs = int(np.count_nonzero(m[:, 1:] & ~m[:, :-1]))",
      "compositing runs: a run starting at column 0 not counted", DEPTH),
    M("depth", "mannavisa/system/units.py", "rdy.append(max(end_ps[c], end_ps[c0], free))",
      "rdy.append(max(end_ps[c], free))",
      "compositing: a sender does not wait for the compositing VISA to finish its own triangles", DEPTH),
    M("dedicated", "mannavisa/system/model.py", "arrive[sel] = en_ps",
      "arrive[sel] = st_ps",
      "the VISA takes a batch when its setup starts, not when it ends", DEDICATED),
]


def tracked_files(root: Path) -> list[str]:
    out = subprocess.run(["git", "ls-files", "-z"], cwd=root, capture_output=True, check=True).stdout
    return [p for p in out.decode().split("\0") if p]


def check(root: Path = ROOT) -> list[str]:
    """Problems with the list: a snippet that does not occur exactly once."""
    probs = []
    for i, m in enumerate(MUTANTS, 1):
        p = root / m.file
        if not p.exists():
            probs.append(f"{i}: {m.file} missing")
            continue
        n = p.read_text().count(m.old)
        if n != 1:
            probs.append(f"{i}: {m.file}: snippet occurs {n} times: {m.old!r:.80}")
        if m.old == m.new:
            probs.append(f"{i}: replacement equals the original")
    return probs


def make_copy(dest: Path, mutant: Mutant | None, src_root: Path = ROOT, keep_times: bool = False) -> None:
    """The tracked files of src_root (the tree as it is, edits included) in
    dest, without any __pycache__; then the mutant applied."""
    for rel in tracked_files(ROOT):
        src = src_root / rel
        if not src.is_file():
            continue
        d = dest / rel
        d.parent.mkdir(parents=True, exist_ok=True)
        (shutil.copy2 if keep_times else shutil.copyfile)(src, d)
    if mutant is not None:
        p = dest / mutant.file
        text = p.read_text()
        assert text.count(mutant.old) == 1, mutant
        p.write_text(text.replace(mutant.old, mutant.new))


PACKAGES = ("visa", "manna", "network", "mannavisa")
TREE_MARK = ".mutants-tree"         # in a warm base: the commit its snapshot was taken from


def _module_of(rel: str) -> str:
    mod = rel[:-3].replace("/", ".")
    return mod[:-9] if mod.endswith(".__init__") else mod


@functools.lru_cache(maxsize=None)
def import_graph(root: Path) -> dict[str, set[str]]:
    """module -> the project modules it imports (relative imports resolved,
    `from pkg import mod` counted as pkg.mod)."""
    mods = {_module_of(str(p.relative_to(root))): p for pkg in PACKAGES for p in (root / pkg).rglob("*.py")}
    out = {}
    for mod, path in mods.items():
        pkg = mod if path.name == "__init__.py" else mod.rsplit(".", 1)[0]
        deps = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                deps |= {a.name for a in node.names}
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    parts = pkg.split(".")
                    parts = parts[:len(parts) - node.level + 1]
                    base = ".".join(parts + ([base] if base else []))
                deps.add(base)
                deps |= {f"{base}.{a.name}" for a in node.names}
        out[mod] = {d for d in deps if d in mods and d != mod}
    return out


def dependents(root: Path, rel: str) -> set[str]:
    """Files (relative paths) of the module `rel` and of every module that
    imports it, directly or through others."""
    g = import_graph(root)
    target = _module_of(rel)
    hit, todo = {target}, [target]
    while todo:
        m = todo.pop()
        for k, deps in g.items():
            if m in deps and k not in hit:
                hit.add(k)
                todo.append(k)
    files = set()
    for m in hit:
        p = m.replace(".", "/")
        files.add(f"{p}.py" if (root / f"{p}.py").exists() else f"{p}/__init__.py")
    return files


def warm(copy: Path, env: dict, timeout: float = 900) -> str:
    """Compile the copy's kernels (its own numba cache) with a small run."""
    try:
        w = subprocess.run([sys.executable, "-m", "mannavisa.cli", "run", "configs/stereo.toml", "--embedded",
                            "--frames", "2", "--out", str(copy / "warm"), "--set", "display.width=64",
                            "--set", "display.height=48"], cwd=copy, env=env, capture_output=True,
                           text=True, stdin=subprocess.DEVNULL, timeout=timeout)
        note = f"exit {w.returncode}\n{w.stderr[-2000:]}"
    except subprocess.TimeoutExpired:
        note = "timed out"
    shutil.rmtree(copy / "warm", ignore_errors=True)
    return note


def warm_base(base: Path, snapshot: Path) -> Path:
    """The unmutated tree with every numba cache compiled (file times kept)."""
    wb = base / "warm-base"
    if wb.exists():
        shutil.rmtree(wb)
    shutil.copytree(snapshot, wb)
    # every kernel compiles here (15 to 30 min at a load of 10 on 2 cores)
    print(f"warm-up of the unmutated copy: {warm(wb, _env(wb), timeout=3600).splitlines()[0]}", flush=True)
    return wb


def _env(copy: Path) -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(copy), *filter(None, [env.get("PYTHONPATH")])])
    env.pop("HARDENING_EXAMPLES", None)
    env.pop("NUMBA_CACHE_DIR", None)
    return env


def copy_from_warm(dest: Path, wb: Path, mutant: Mutant | None) -> list[str]:
    """dest = the warm tree, the mutant applied, the numba cache of every
    module the mutation can reach removed; returns those modules' files."""
    shutil.copytree(wb, dest, symlinks=True)
    if mutant is None:
        return []
    reach = dependents(dest, mutant.file)
    for rel in reach:
        stem = Path(rel).stem
        for c in (dest / rel).parent.glob(f"__pycache__/{stem}.*.nb[ic]"):
            c.unlink()
    p = dest / mutant.file
    text = p.read_text()
    assert text.count(mutant.old) == 1, mutant
    p.write_text(text.replace(mutant.old, mutant.new))
    return sorted(reach)


#: checks of this list against the tree, not of the code: in a mutated copy
#: the mutant's own snippet is gone, so it would "kill" every mutant
HARNESS_TESTS = {"test_mutants_list.py"}


def test_order(copy: Path, first=(), only=None) -> list[str]:
    """The copy's test files, the mutant's likeliest first; only: the
    file names to run (with the mutant's first files), else all."""
    files = sorted(p.name for p in (copy / "tests").glob("test_*.py") if p.name not in HARNESS_TESTS)
    head = [f for f in first if f in files]
    rest = [f for f in files if f not in head and (only is None or f in only)]
    return [f"tests/{f}" for f in head + rest]


_FAILED = re.compile(r"^(?:FAILED|ERROR) (tests/\S+?)(?: - |$)", re.M)
_CRASH = re.compile(r'File "[^"]*/(tests/test_\w+\.py)", line \d+ in (test_\w+)')
_PASSED = re.compile(r"^=*\s*(\d+) passed", re.M)
#: tests that failed on the unmutated copy (row 0) at a load average of 15
#: to 19 on the two cores and pass alone: a failure there is no verdict
#: (deselected and the suite run again, noted in the row).  SIGINT during
#: a slowed write: the run exited 0 instead of 130 (embedded three times,
#: distributed once).  The scripted launcher's race of a rank's SIGKILL at
#: 0.3 s against rank 0's MPI error at 0.6 s: rank 0 first at a load of 20.
#: A faulty job's whole wall time (start-up included) under 10 s: 18 to 27 s
#: at a load of 20 (every parameter, the test alone too).
LOAD_FLAKY = {"tests/test_run_faults.py::test_failing_rank_ends_job",
              "tests/test_output_safety.py::test_interrupted_embedded_run_leaves_no_partial_file",
              "tests/test_output_safety.py::test_interrupted_distributed_run_leaves_no_partial_file",
              "tests/test_fault_injection.py::test_survivor_mpi_error_does_not_hide_the_lost_rank"}
_ROW = re.compile(r"^\s*(\d+) (killed|survived|equivalent)\s+([\d.]+) s  (.*?)  \[(.*)\]$")
_TREE = re.compile(r"^tree (\S+?)( \+ uncommitted edits)?;")


def no_verdict(by: str) -> bool:
    """A kill an older harness counted that this one does not: the first
    failing test is load-flaky (LOAD_FLAKY) or a check of the list itself."""
    test = by.split(" ")[0]
    return test.split("[")[0] in LOAD_FLAKY or test.split("::")[0].split("/")[-1] in HARNESS_TESTS


_DEADLINE = re.compile(r"hypothesis\.errors\.(DeadlineExceeded|FlakyFailure)")


def run_one(idx: int, mutant: Mutant | None, base: Path, timeout: float, wb: Path, only=None,
            per_test: float | None = None) -> dict:
    """only: the test files to run (with the mutant's first), else the
    whole suite; per_test: pytest-timeout's limit per test, s (a hang is
    then a failure with the test's name)."""
    copy = base / f"m{idx:02d}"
    if copy.exists():
        shutil.rmtree(copy)
    copy_from_warm(copy, wb, mutant)
    env = _env(copy)
    cmd = [sys.executable, "-m", "pytest", "-q", "-x", "-p", "no:cacheprovider",
           *([f"--timeout={per_test:g}"] if per_test else []),
           *test_order(copy, mutant.first if mutant else (), only)]
    t0 = time.monotonic()
    # compile what the mutation reaches before the tests, as a developer's
    # tree has it: timing-sensitive tests (signals sent mid-write) then see
    # the start-up they were written for
    warm_note = warm(copy, env, timeout)
    flaky: list[str] = []
    for attempt in range(5):
        proc = subprocess.Popen(cmd + [a for t in flaky for a in ("--deselect", t)], cwd=copy, env=env,
                                stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                text=True, stdin=subprocess.DEVNULL, start_new_session=True)
        try:
            out, _ = proc.communicate(timeout=timeout)
            rc = proc.returncode
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            out, _ = proc.communicate()
            rc = None
        # a hypothesis deadline missed on a loaded machine is not a verdict:
        # that test is deselected and the suite runs again (noted in the row)
        f = _FAILED.search(out or "")
        if f and rc not in (0, None) and (_DEADLINE.search(out) or f.group(1).split("[")[0] in LOAD_FLAKY) and len(flaky) < 3:
            flaky.append(f.group(1))
            continue
        # pytest itself ended by a signal from outside (SIGTERM, SIGKILL),
        # before any test failed: not a verdict, run it again once
        if not (rc in (-signal.SIGTERM, -signal.SIGKILL) and not _FAILED.search(out)
                and not _CRASH.search(out)) or attempt:
            break
    wall = time.monotonic() - t0
    out = f"[warm-up: {warm_note}]\n{out}"
    (base / f"m{idx:02d}.log").write_text(out)
    if rc == 0:
        verdict, by = "survived", ""
        m = _PASSED.search(out)
        by = f"{m.group(1)} passed" if m else ""
    elif rc is None:
        verdict, by = "killed", f"timeout after {timeout:.0f} s"
    else:
        f = _FAILED.search(out)
        c = _CRASH.findall(out)
        if f:
            verdict, by = "killed", f.group(1)
        elif c:
            verdict, by = "killed", f"{c[-1][0]}::{c[-1][1]} (crash, exit {rc})"
        else:
            verdict, by = "killed", f"exit {rc} (no failing test named: see the log)"
    if flaky:
        by += f" (failed under load, deselected: {', '.join(t.split('::')[-1] for t in flaky)})"
    if verdict == "survived" and mutant is not None and mutant.equiv:
        verdict = "equivalent"
    shutil.rmtree(copy, ignore_errors=True)
    return {"id": idx, "area": mutant.area if mutant else "-", "file": mutant.file if mutant else "-",
            "what": mutant.what if mutant else "unmutated copy (must pass)",
            "verdict": verdict, "by": by, "wall_s": round(wall, 1)}


def table_markdown(rows: list[dict], wall: float, tree: str = "") -> str:
    lines = ["| # | area | file | slip | result | first failing test | s | tree |",
             "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        if r["id"] == 0 and r["verdict"] in ("survived", "killed"):
            r = dict(r, verdict="suite passes" if r["verdict"] == "survived" else "SUITE FAILS")
        if r["verdict"] == "equivalent" and r["id"]:
            r = dict(r, by=f"{MUTANTS[r['id'] - 1].equiv} ({r['by']})" if r["by"] else MUTANTS[r["id"] - 1].equiv)
        lines.append(f"| {r['id']} | {r['area']} | `{r['file']}` | {r['what']} | {r['verdict']} | "
                     f"{r['by'].replace('|', '/')} | {r['wall_s']:.0f} | {r.get('tree') or tree} |"
                     .replace(" | 0 |", " | - |"))
    count = {v: sum(r["verdict"] == v for r in rows if r["id"]) for v in ("killed", "equivalent", "survived")}
    ran = sum(1 for r in rows if r["id"] and r["verdict"] != "not run")
    n = sum(1 for r in rows if r["id"])
    lines.append("")
    trees = sorted({r.get("tree") or tree for r in rows if r["verdict"] != "not run"} - {""})
    lines.append(f"{ran} of the {n} mutants run: {count['killed']} killed, {count['equivalent']} equivalent "
                 f"(argued in the row), {count['survived']} survived; wall time {wall / 60:.0f} min, the rows' own "
                 f"times {sum(r['wall_s'] for r in rows) / 60:.0f} min "
                 f"(`python benchmarks/mutants.py`, tree {', '.join(trees)}, {time.strftime('%Y-%m-%d')}).")
    return "\n".join(lines)


def write_doc(md: str, section: str = "") -> None:
    """The table into docs/testing.md between the markers (section: the
    markers <!-- mutants-SECTION:begin --> ... of another table)."""
    begin, end = (BEGIN, END) if not section else (f"<!-- mutants-{section}:begin -->",
                                                   f"<!-- mutants-{section}:end -->")
    text = DOC.read_text() if DOC.exists() else f"{begin}\n{end}\n"
    if begin not in text or end not in text:
        raise SystemExit(f"{DOC} has no {begin} ... {end} markers")
    a, rest = text.split(begin, 1)
    _, b = rest.split(end, 1)
    tmp = DOC.with_suffix(".md.tmp")
    tmp.write_text(f"{a}{begin}\n{md}\n{end}{b}")
    os.replace(tmp, DOC)


def _ids(spec: str) -> list[int]:
    """--only's numbers: 3,17 or ranges 39-72."""
    out = []
    for x in spec.split(","):
        a, _, b = x.strip().partition("-")
        if a:
            out += list(range(int(a), int(b) + 1)) if b else [int(a)]
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--list", action="store_true", help="list the mutants and exit")
    ap.add_argument("--check", action="store_true", help="check every snippet occurs once and exit")
    ap.add_argument("--only", default="", help="comma-separated mutant numbers (0: the unmutated copy)")
    ap.add_argument("--no-baseline", action="store_true", help="skip row 0, the unmutated copy")
    ap.add_argument("--timeout", type=float, default=1800.0, help="seconds per mutant (default 1800)")
    ap.add_argument("--tests", default="",
                    help="comma-separated test file names: run only these (and each mutant's first "
                         "files) instead of the whole suite")
    ap.add_argument("--per-test-timeout", type=float, default=None,
                    help="pytest-timeout's limit per test, s (a hang fails with the test's name)")
    ap.add_argument("--out", help="also write the results as CSV")
    ap.add_argument("--keep", help="directory for the copies and logs (default: a temporary one)")
    ap.add_argument("--warm-base", help="reuse the warmed unmutated tree of an earlier run (DIR/warm-base)")
    ap.add_argument("--table-from", metavar="CSV", nargs="+",
                    help="write the docs/testing.md table from earlier runs' CSVs (a later file's row "
                         "replaces an earlier one's) and exit")
    ap.add_argument("--section", default="",
                    help="with --table-from: write the table between <!-- mutants-SECTION:begin/end --> "
                         "(default: the main table)")
    ap.add_argument("--wall", type=float, default=None,
                    help="with --table-from: the runs' elapsed wall time in s (default: the sum of the rows)")
    args = ap.parse_args(argv)
    if args.table_from:
        rows = {}
        for path in args.table_from:
            if path.endswith(".log"):              # a run's printed rows (one cut short)
                tree = ""
                for ln in Path(path).read_text().splitlines():
                    t = _TREE.match(ln)
                    if t:
                        tree = t.group(1) + (" + edits" if t.group(2) else "")
                    m = _ROW.match(ln)
                    if m and not (int(m.group(1)) and no_verdict(m.group(5))):   # row 0 as it came out
                        rows[int(m.group(1))] = {"id": int(m.group(1)), "verdict": m.group(2),
                                                 "wall_s": float(m.group(3)), "what": m.group(4),
                                                 "by": m.group(5), "area": "-", "file": "-", "tree": tree}
                continue
            with open(path, newline="") as f:
                for r in csv.DictReader(f):
                    r["id"], r["wall_s"] = int(r["id"]), float(r["wall_s"])
                    rows[r["id"]] = r
        want = _ids(args.only) if args.only else None     # --only: the table of these rows alone
        if want is not None:
            rows = {i: r for i, r in rows.items() if i in want}
        for i, m in enumerate(MUTANTS, 1):            # the list's text, and the ones not run
            if want is not None and i not in want:
                continue
            if i in rows:
                rows[i].update(area=m.area, file=m.file, what=m.what)
                if rows[i]["verdict"] == "survived" and m.equiv:
                    rows[i]["verdict"] = "equivalent"
            else:
                rows[i] = {"id": i, "area": m.area, "file": m.file, "what": m.what, "verdict": "not run",
                           "by": "", "wall_s": 0.0}
        if 0 in rows:
            rows[0].update(area="-", file="-", what="unmutated copy (must pass)")
        rows = [rows[k] for k in sorted(rows)]
        wall = args.wall if args.wall is not None else sum(r["wall_s"] for r in rows)
        md = table_markdown(rows, wall, tree=os.environ.get("MUTANTS_TREE", ""))
        print(md)
        write_doc(md, args.section)
        return 0
    if args.list:
        for i, m in enumerate(MUTANTS, 1):
            print(f"{i:3d}  {m.area:8s} {m.file:32s} {m.what}")
        return 0
    probs = check()
    if probs or args.check:
        print("\n".join(probs) if probs else f"{len(MUTANTS)} mutants, every snippet occurs once")
        return 1 if probs else 0
    ids = (_ids(args.only) if args.only
           else ([] if args.no_baseline else [0]) + list(range(1, len(MUTANTS) + 1)))
    base = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="mutants-"))
    base.mkdir(parents=True, exist_ok=True)
    # the tests find the shared meshes at <repo>/../shared
    shared = ROOT.parent / "shared"
    if shared.is_dir() and not (base / "shared").exists():
        (base / "shared").symlink_to(shared)
    # one snapshot of the tree at the start: edits made while the run goes
    # on do not reach later mutants
    if args.warm_base:                       # another run's warmed tree (and its tree's state)
        wb = Path(args.warm_base)
        mark = wb / TREE_MARK
        tree = mark.read_text().strip() if mark.exists() else "?"
    else:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True,
                              text=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=ROOT,
                               capture_output=True, text=True).stdout.strip()
        tree = head + (" + uncommitted edits" if dirty else "")
        snapshot = base / "snapshot"
        if snapshot.exists():
            shutil.rmtree(snapshot)
        make_copy(snapshot, None, keep_times=True)
        wb = warm_base(base, snapshot)
        (wb / TREE_MARK).write_text(tree + "\n")
    head = tree.split(" ")[0]
    dirty = tree != head
    # the tree the copies were made from (with --warm-base: that run's tree)
    print(f"tree {tree}; copies in {base}", flush=True)
    t0 = time.monotonic()
    rows = []
    for i in ids:
        only = {Path(t).name for t in args.tests.split(",") if t.strip()} or None
        r = run_one(i, MUTANTS[i - 1] if i else None, base, args.timeout, wb, only, args.per_test_timeout)
        r["tree"] = head
        rows.append(r)
        print(f"{r['id']:3d} {r['verdict']:8s} {r['wall_s']:7.1f} s  {r['what']}  [{r['by']}]", flush=True)
    wall = time.monotonic() - t0
    md = table_markdown(rows, wall, head + (" + edits" if dirty else ""))
    print(md)
    if args.out:
        with open(args.out, "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows(rows)
    full = not args.only
    if full:
        write_doc(md)
    bad = [r for r in rows if (r["id"] == 0 and r["verdict"] != "survived")
           or (r["id"] and r["verdict"] == "survived")]
    print(f"wall {wall:.0f} s; {len(bad)} row(s) need attention (baseline failing or mutant surviving)")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
