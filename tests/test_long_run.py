"""Hardening, part 4: long runs.

`stereo` with a spinning model (scene.spin_deg_per_frame), reflectance
maps recomputed and sent every frame (system.rm_every_frame: the VISA's
two RM banks alternate every frame) and the frame counter wrapping (FC has
visa.fcm_bits bits: it wraps every 2^bits frames), through the in-process
API `mannavisa.system.run.run(cfg, transport, frames, out_dir)`:

* resident memory does not grow: the transport samples the process's RSS
  (/proc/self/statm) every few frames and a least-squares slope is fitted
  after the warm-up; what legitimately grows is the per-frame statistics
  the run keeps for stats.json (about 2 KiB per frame), far below one
  frame buffer (W x H x 3 bytes per channel); objects that pile up frame
  after frame are counted directly (the PNG writer's Futures did, until
  the run driver dropped the finished ones);
* nothing carries over wrongly.  State that carries over from frame to
  frame: FC and the FCM segments (one re-initialised per frame), the RM
  bank in use, the front/back buffer, the spin angle.  Two checks:
  (a) everything is deterministic, so frame N of the long run equals (every
  image) the last frame of a fresh run of N + 1 frames, and the per-frame
  statistics of frames 0..N-1 are identical (frame N itself differs only in
  the next frame's RM traffic, which the fresh run's last frame does not
  send);  (b) stronger: frame N equals frame 0 of a fresh run whose model
  is already at frame N's pose (scene.transform = the spin of N frames,
  no spin) -- a fresh VISA with FC = 1 and a clear FCM must draw exactly
  what the long-lived one, N frames and several FC wraps later, draws.
  The scene is a torus (it hides parts of itself: the Z-filter matters).

Default run: 64x48, fcm_bits = 2 (FC wraps every 4 frames), 40 frames.
Slow: 300 frames at 160x128 with fcm_bits = 8 (FC wraps at 256): frames
254-256 reproducible; the RSS slope.  benchmarks/long_run.py: 2,000 frames (FC wraps 7 times).
"""
from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np
import pytest

import runutil as U

#: the torus tilted by 60 degrees about x and spun about y: it tumbles,
#: pixels are uncovered and covered again (what the FCM segments are for)
STEREO = ("scene.spin_deg_per_frame=13.7", "system.rm_every_frame=true", "system.manna_nodes=4",
          "scene.transform=[[1, 0, 0, 0], [0, 0.5, -0.8660254037844386, 0], [0, 0.8660254037844386, 0.5, 0], "
          "[0, 0, 0, 1]]")
#: RSS slope bound of the 300-frame run (KiB/frame): between the fixed run (2.6 to 2.8) and bug 19 (8.3 to 9.5)
MEMORY_SLOPE_KIB = 5.0
#: per-frame stats keys that depend on wall-clock time
WALL_KEYS = ("wall_s", "wall_time_s")


def rss_kib() -> int:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") // 1024


def live_objects() -> dict[str, int]:
    """Live (gc-tracked) objects of the kinds a per-frame leak would pile
    up (numpy arrays are not gc-tracked: the RSS slope covers them)."""
    import concurrent.futures
    import gc
    gc.collect()
    kinds = {"Future": concurrent.futures.Future}
    out = dict.fromkeys(kinds, 0)
    for o in gc.get_objects():
        for k, t in kinds.items():
            # type(), not isinstance(): isinstance() of a weak proxy whose
            # object is gone raises ReferenceError
            if issubclass(type(o), t):
                out[k] += 1
    return out


def _sampling_transport(every: int, objects: bool = False):
    from network.host.transport import InprocTransport
    from network.host.wire import decode_envelope

    class Sampling(InprocTransport):
        """In-process transport that samples RSS (and, with `objects`,
        live Futures and arrays) once every `every` frames (a frame = one
        broadcast schedule)."""

        def __init__(self):
            self.frames = 0
            self.samples: list[tuple[int, int, float]] = []     # (frame, KiB, wall s)
            self.objects: list[tuple[int, dict]] = []
            self.t0 = time.perf_counter()

        def bcast_bytes(self, data, root=0):
            out = super().bcast_bytes(data, root)
            try:
                is_schedule = decode_envelope(out).kind == "schedule"
            except Exception:
                is_schedule = True
            if is_schedule:
                if self.frames % every == 0:
                    self.samples.append((self.frames, rss_kib(), time.perf_counter() - self.t0))
                    if objects:
                        self.objects.append((self.frames, live_objects()))
                self.frames += 1
            return out

    return Sampling()


def torus_obj(path: Path, res: int = 14) -> Path:
    """The built-in torus as an OBJ file (a file mesh: no tessellation
    calibration that could depend on the model pose)."""
    from manna.mesh import make_builtin_fixed
    m = make_builtin_fixed("torus", res)
    lines = [f"v {x!r} {y!r} {z!r}" for x, y, z in m.positions.tolist()]
    lines += [f"vn {x!r} {y!r} {z!r}" for x, y, z in m.normals.tolist()]
    lines += [f"f {a}//{a} {b}//{b} {c}//{c}" for a, b, c in (m.faces + 1).tolist()]
    path.write_text("\n".join(lines) + "\n")
    return path


def config(mesh: Path, *extra, width=160, height=128):
    from mannavisa.config import load_config
    return load_config(U.config("stereo"), [f"display.width={width}", f"display.height={height}",
                                            f"scene.mesh={mesh}", "camera.eye=[0.0, 1.2, 2.6]", *STEREO, *extra])


def posed(cfg, n: int):
    """cfg with the model already at frame n's pose and no spin."""
    import copy
    from manna.scene import model_at
    c = copy.deepcopy(cfg)
    c["scene"]["transform"] = model_at(cfg, n).tolist()
    c["scene"]["spin_deg_per_frame"] = 0.0
    return c


def long_run(cfg, frames: int, out: Path, every: int = 10):
    """run() over `frames` frames into `out`; (stats, RSS samples, wall s)."""
    from mannavisa.system.run import run
    out.mkdir(parents=True, exist_ok=True)
    tp = _sampling_transport(every)
    t0 = time.perf_counter()
    stats, _ = run(cfg, tp, frames=frames, out_dir=out)
    wall = time.perf_counter() - t0
    tp.samples.append((frames, rss_kib(), wall))
    return stats, tp.samples, wall


def deep_kib(obj) -> float:
    """Python memory held by a JSON-like value (KiB, shared objects once)."""
    import sys
    seen, todo, total = set(), [obj], 0
    while todo:
        x = todo.pop()
        if id(x) in seen:
            continue
        seen.add(id(x))
        total += sys.getsizeof(x)
        if isinstance(x, dict):
            todo += list(x.keys()) + list(x.values())
        elif isinstance(x, (list, tuple)):
            todo += list(x)
    return total / 1024


def kept_kib_per_frame(stats) -> float:
    """What the run must keep per frame for stats.json (its per-frame
    statistics and frame times), in Python objects."""
    n = max(len(stats["per_frame"]), 1)
    return (deep_kib(stats["per_frame"]) + deep_kib(stats.get("virtual_time_s", []))) / n


def slope(samples, skip_frames: int):
    """Least-squares RSS slope (KiB per frame) after `skip_frames`, and the
    RSS range (KiB) over the same samples."""
    pts = np.array([(f, k) for f, k, _ in samples if f >= skip_frames], float)
    if len(pts) < 3:
        return float("nan"), float("nan")
    a, _ = np.polyfit(pts[:, 0], pts[:, 1], 1)
    return float(a), float(pts[:, 1].max() - pts[:, 1].min())


def _images(out: Path, f: int) -> dict:
    from PIL import Image
    res = {}
    for p in sorted(out.glob(f"frame{f:04d}-*.png")):
        with Image.open(p) as im:
            res[p.name] = np.asarray(im.convert("RGB")).copy()
    return res


def _drop_wall(x):
    if isinstance(x, dict):
        return {k: _drop_wall(v) for k, v in x.items() if k not in WALL_KEYS}
    if isinstance(x, list):
        return [_drop_wall(v) for v in x]
    return x


def compare_with_fresh(cfg, long_out: Path, long_stats: dict, n: int, tmp: Path) -> list[str]:
    """Frame n of the long run vs a fresh run of n + 1 frames: list of
    differences (empty: identical)."""
    from mannavisa.system.run import run
    fresh = tmp / f"fresh{n}"
    fresh.mkdir(parents=True, exist_ok=True)
    fstats, _ = run(cfg, _sampling_transport(10 ** 9), frames=n + 1, out_dir=fresh)
    diffs = []
    a, b = _images(long_out, n), _images(fresh, n)
    if not a or set(a) != set(b):
        diffs.append(f"frame {n}: image files {sorted(a)} vs fresh {sorted(b)}")
    for name in sorted(set(a) & set(b)):
        if not np.array_equal(a[name], b[name]):
            diffs.append(f"frame {n}: {name}: {int((a[name] != b[name]).any(-1).sum())} pixels differ "
                         f"from a fresh {n + 1}-frame run")
    la, lb = _drop_wall(long_stats["per_frame"][:n]), _drop_wall(fstats["per_frame"][:n])
    d = U.diff_stats(la, lb, "per_frame")
    if d:
        diffs.append(f"frames 0..{n - 1}: statistics differ from the fresh run: {d[:5]}")
    diffs += _same_frame_counters(long_stats["per_frame"][n], fstats["per_frame"][n], n, "fresh run",
                                  keys=PIXEL_KEYS + ("fcm_init_entries",))
    # (b) a fresh run posed at frame n: its frame 0 draws the same images
    posed_out = tmp / f"posed{n}"
    posed_out.mkdir(parents=True, exist_ok=True)
    pstats, _ = run(posed(cfg, n), _sampling_transport(10 ** 9), frames=1, out_dir=posed_out)
    c = {k.replace("frame0000", f"frame{n:04d}"): v for k, v in _images(posed_out, 0).items()}
    for name in sorted(a):
        if name not in c:
            diffs.append(f"frame {n}: {name} missing from the posed run")
        elif not np.array_equal(a[name], c[name]):
            diffs.append(f"frame {n}: {name}: {int((a[name] != c[name]).any(-1).sum())} pixels differ from "
                         f"frame 0 of a fresh run posed at frame {n} (FC {(1 + n) % (1 << cfg['visa']['fcm_bits'])} "
                         f"vs 1)")
    diffs += _same_frame_counters(long_stats["per_frame"][n], pstats["per_frame"][0], n, "posed run",
                                  keys=PIXEL_KEYS)
    return diffs


#: per-frame counters that do not depend on the order in which the VISA
#: gets the batches (written / hidden do: the next frame's RM block shares
#: the link and moves batch arrivals; the z-test makes the image the same)
PIXEL_KEYS = ("parameter_sets", "scanlines", "pixels_generated", "z_comparisons", "z_comparisons_skipped")


def _same_frame_counters(a, b, n, what, keys):
    out = []
    for ch in a["channels"]:
        for k in keys:
            if k in a["channels"][ch] and a["channels"][ch][k] != b["channels"].get(ch, {}).get(k):
                out.append(f"frame {n} {ch}: {k} {a['channels'][ch][k]} vs {what} "
                           f"{b['channels'].get(ch, {}).get(k)}")
    return out


# ------------------------------------------------------------ tests
def test_no_objects_pile_up_frame_after_frame(tmp_path):
    """Live Futures at frames 10 and 40 of a run: one left behind per
    image grows with the frame count."""
    from mannavisa.system.run import run
    cfg = config(torus_obj(tmp_path / "torus.obj"), "visa.fcm_bits=2", "visa.rm_size=90", width=64, height=48)
    out = tmp_path / "out"
    out.mkdir()
    tp = _sampling_transport(10, objects=True)
    run(cfg, tp, frames=41, out_dir=out)
    (f0, a), (f1, b) = tp.objects[1], tp.objects[-1]
    assert (f0, f1) == (10, 40)
    grown = {k: b[k] - a[k] for k in a if b[k] - a[k] > 8}
    assert not grown, f"live objects grew from frame {f0} to {f1}: {grown} (at frame {f1}: {b})"


def test_a_slow_png_writer_holds_frames_back_not_futures(tmp_path, monkeypatch):
    """The cause of the intermittent {'Future': 10} above: on a loaded
    machine the PNG writer falls behind the frames and every image waiting
    for it is a live Future (and a frame buffer copy).  A writer made slow
    on purpose must hold the frames back: the images queued stay bounded
    (writer.MAX_PENDING_WRITES) whatever the frame count, and every image is
    still written."""
    import mannavisa.system.run as runmod
    import mannavisa.system.writer as writer
    def write_png_slowly(path, img):
        time.sleep(0.02)         # a writer 20 ms behind per image
        return write_png(path, img)

    write_png = writer.write_png
    monkeypatch.setattr(writer, "write_png", write_png_slowly)
    cfg = config(torus_obj(tmp_path / "torus.obj"), "visa.rm_size=90", width=32, height=24)
    out = tmp_path / "out"
    out.mkdir()
    tp = _sampling_transport(10, objects=True)
    runmod.run(cfg, tp, frames=21, out_dir=out)
    counts = [o["Future"] for _, o in tp.objects]
    # at most two stereo frames' images queued (+1: the one being handed
    # over), as the pile-up test above allows 8 more Futures
    assert len(counts) == 3 and max(counts) <= 7, f"live Futures at frames 0, 10, 20: {counts}"
    assert len(list(out.glob("frame*.png"))) == 21 * 3


def test_state_carried_over_reproduces_a_fresh_run(tmp_path):
    """40 frames with FC wrapping every 4 frames: frames 3, 4, 5 (around a
    wrap), 13 and 39 equal fresh runs and posed fresh runs."""
    cfg = config(torus_obj(tmp_path / "torus.obj"), "visa.fcm_bits=2", "visa.rm_size=90", width=64, height=48)
    out = tmp_path / "long"
    stats, samples, wall = long_run(cfg, 40, out, every=5)
    assert stats["frames"] == 40 and len(list(out.glob("frame*-anaglyph.png"))) == 40
    # the model really moves and the maps really are resent every frame
    imgs = [_images(out, f)["frame%04d-left.png" % f] for f in (10, 11)]
    assert not np.array_equal(*imgs)
    assert all(fr["rm_entries"] > 0 for fr in stats["per_frame"][:-1])
    assert sum(ch["pixels_hidden"] for fr in stats["per_frame"] for ch in fr["channels"].values()) > 100
    diffs = []
    for n in (3, 4, 5, 13, 39):
        diffs += compare_with_fresh(cfg, out, stats, n, tmp_path)
    assert not diffs, "\n".join(diffs)


@pytest.mark.slow
def test_300_frames_reproducible_across_the_fc_wrap(tmp_path):
    """Frames 254, 255, 256 of a 300-frame run (FC = (1 + f) mod 256: 255,
    then 0, then 1) vs fresh and posed runs."""
    cfg = config(torus_obj(tmp_path / "torus.obj"))
    out = tmp_path / "long"
    stats, samples, wall = long_run(cfg, 300, out, every=50)
    diffs = []
    for n in (254, 255, 256):
        diffs += compare_with_fresh(cfg, out, stats, n, tmp_path)
    assert not diffs, "\n".join(diffs)


@pytest.mark.slow
def test_300_frames_memory_flat(tmp_path):
    """RSS slope after the warm-up at most MEMORY_SLOPE_KIB per frame: half
    the 8.27 KiB/frame of bug 19 (the PNG writer's Futures kept, 3 per
    stereo frame: 8.5 KiB/frame over these 300 frames), above the
    2.77 KiB/frame of the fixed run over 2,000 frames (benchmarks/long_run.py;
    0.0 over these 300).  Objects that pile up are also counted directly
    (test_no_objects_pile_up_frame_after_frame)."""
    cfg = config(torus_obj(tmp_path / "torus.obj"))
    out = tmp_path / "long"
    frames = 300
    stats, samples, wall = long_run(cfg, frames, out, every=10)
    a, rng = slope(samples, skip_frames=50)
    kept = kept_kib_per_frame(stats)
    print(f"{frames} frames in {wall:.1f} s; RSS {samples[0][1]} -> {samples[-1][1]} KiB, slope after "
          f"frame 50: {a:.2f} KiB/frame (range {rng:.0f} KiB); statistics kept for stats.json: "
          f"{kept:.2f} KiB/frame")
    assert a <= MEMORY_SLOPE_KIB, (f"RSS grows {a:.2f} KiB/frame (bound {MEMORY_SLOPE_KIB}; bug 19 leaked "
                                   f"8.27 KiB/frame)")
