"""Where the VISA kernel's time goes, and how often the cell cache hits.

docs/performance.md, "Where a bunny frame's time went".  For each mesh
(the Stanford bunny and the Utah teapot at 1280 x 1024 in the
reflectance-map mode, as benchmarks/run.py renders them) this times
`FastVisa.render` of one frame's parameter sets (the unpack and the
span loop; median over --repeats frames after a warm-up) on copies of the
tree whose kernel (visa/fast/kernel.py) has one stage removed:

    full        the kernel as it is
    no-angles   the RM address (16-bit path, rim clamp, cell cache,
                Z-divider, arctan tables) replaced by the centre cell
    no-memory   the z test, z/FCM writes and colour writes switched off
                (the z, FCM and colour memory accesses)
    no-bank     the frame-buffer bank model (image bus, bank queues) removed
    no-pixels   the pixel loop emptied: what is left is per-triangle and
                per-scanline work
    count       counters added to the cell cache (not timed): misses per
                angle, pixels where either angle missed

A stage's cost is full minus the variant without it.  Each copy compiles
its own kernels (numba's cache lives next to the sources).

    python benchmarks/kernel_profile.py                # bunny and teapot, 7 frames each
    python benchmarks/kernel_profile.py --meshes bunny --repeats 11 --json
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))

import mutants  # noqa: E402  (the copy of the tracked files)
KERNEL = "visa/fast/kernel.py"

_RM_START = "                                    xn = path16(v0)\n"
_RM_END = "                                    rm_touch[i2, i1] = 1     # cells a lazy RM must fill\n"
_BANK = ("                            t, stall = bank_write(x, row, t, bank_plain, t_fbw, t_bank,\n"
         "                                                  bank_ring, bank_head, bank_last)\n")
_CTRL = "        mode, rmi, half, coloured, long_left, ztest, zwrite, rgbwrite = ctrl_bits(ctrl[k])\n"
_LOOP = "                    for x in range(a, b):\n"
_MISS1 = "                                        p1c, lo1, hi1 = cell_miss(ax, zn, atan_flat, atan_bits, runs,\n"
_MISS2 = "                                        p2c, lo2, hi2 = cell_miss(ay, zn, atan_flat, atan_bits, runs,\n"
_SG1 = "                                    sg = 1 if xn < 0 else 0\n"
_NC = "N_COUNTERS = 12\n"


def _between(src: str, start: str, end: str, new: str) -> str:
    a = src.index(start)
    b = src.index(end, a) + len(end)
    return src[:a] + new + src[b:]


def _once(src: str, old: str, new: str) -> str:
    assert src.count(old) == 1, old
    return src.replace(old, new)


def variant_source(src: str, name: str) -> str:
    """visa/fast/kernel.py with one stage removed (or counters added)."""
    ind = " " * 36
    if name == "full":
        return src
    if name == "no-angles":
        return _between(src, _RM_START, _RM_END, f"{ind}i1 = centre\n{ind}i2 = centre\n{_RM_END}")
    if name == "no-memory":
        return _once(src, _CTRL, _CTRL + "        ztest = 0\n        zwrite = 0\n        rgbwrite = 0\n")
    if name == "no-bank":
        return _once(src, _BANK, "                            stall = 0\n")
    if name == "no-pixels":
        return _once(src, _LOOP, "                    c_pix += b - a\n                    for x in range(a, a):\n")
    if name == "count":
        # slots 12, 13: misses of angle 1 and 2; 14: pixels where either
        # missed; 15: pixels the RM path shaded (after the kernel's own 12)
        s = _once(src, _NC, "N_COUNTERS = 16\n")
        s = _once(s, _SG1, f"{ind}counters[15] += 1\n{ind}mp = 0\n" + _SG1)
        s = _once(s, _MISS1, f"{ind}    counters[12] += 1\n{ind}    mp = 1\n" + _MISS1)
        s = _once(s, _MISS2, f"{ind}    counters[13] += 1\n{ind}    mp = 1\n" + _MISS2)
        return _once(s, _RM_END, _RM_END + f"{ind}counters[14] += mp\n")
    raise ValueError(name)


VARIANTS = ("full", "no-angles", "no-memory", "no-bank", "no-pixels", "count")
MESHES = {"bunny": "stanford-bunny.obj", "teapot": "teapot.obj"}


def make_copy(dest: Path, variant: str) -> None:
    """The tracked files (benchmarks/mutants.py's copy), the kernel patched."""
    mutants.make_copy(dest, None)
    k = dest / KERNEL
    k.write_text(variant_source(k.read_text(), variant))


def child(mesh: str, repeats: int, count: bool) -> dict:
    """Run in a copy: time the frame's render (or read the cache counters)."""
    sys.path.insert(0, str(Path.cwd() / "benchmarks"))
    import run as bench                       # benchmarks/run.py: the scene configs
    from mannavisa.system.driver import FrameDriver
    cfg = bench.scene_cfg(MESHES[mesh], {}, "reflectance-map", (1280, 1024))
    drv = FrameDriver(cfg)
    c = drv.chans[0]
    vr = drv.visas[c.name]
    from manna.pipeline import node_frame
    from manna.reflectance import reflectance_maps
    lighting = drv.scene.lightings[c.name]
    vr.load_rm(0, reflectance_maps(lighting, vr.rm_size))
    model = drv.scene.state(0).models[0]          # the one mesh's model matrix at frame 0
    out = node_frame(drv.mesh, cfg, lighting, model, c.view, c.proj)
    times = []
    res = {"mesh": mesh, "parameter_sets": int(len(out.packed))}
    if not count:
        # the frame's other phases (docs/performance.md's table): MANNA
        # geometry + setup, the frame-buffer clear, the parameter-set unpack
        from visa import paramset
        phases = {"manna_ms": [], "fb_clear_ms": [], "unpack_ms": []}
        for _ in range(repeats):
            t0 = time.perf_counter()
            node_frame(drv.mesh, cfg, lighting, model, c.view, c.proj)
            t1 = time.perf_counter()
            vr.begin_frame()
            t2 = time.perf_counter()
            paramset.unpack_fast(out.packed, vr.layout)
            t3 = time.perf_counter()
            for k, v in zip(phases, (t1 - t0, t2 - t1, t3 - t2)):
                phases[k].append(v)
        res.update({k: 1e3 * statistics.median(v) for k, v in phases.items()})
    for i in range(repeats + 1):
        vr.begin_frame()
        t0 = time.perf_counter()
        vr.render(out.packed, out.side)
        dt = time.perf_counter() - t0
        if count and i == 0:
            k = vr.counters
            px = int(k[15])
            res.update({"rm_pixels": px, "miss_angle1": int(k[12]), "miss_angle2": int(k[13]),
                        "pixels_missed": int(k[14])})
        vr.end_frame()
        if i:                                 # frame 0: compile and warm-up
            times.append(dt)
    res["render_ms"] = 1e3 * statistics.median(times)
    res["render_ms_all"] = [round(1e3 * t, 2) for t in times]
    return res


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--meshes", default="bunny,teapot")
    ap.add_argument("--variants", default=",".join(VARIANTS))
    ap.add_argument("--repeats", type=int, default=7, help="timed frames per variant and mesh (default 7)")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--child", help=argparse.SUPPRESS)
    ap.add_argument("--count", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        print(json.dumps(child(args.child, args.repeats, args.count)))
        return 0
    meshes = args.meshes.split(",")
    results = {}
    with tempfile.TemporaryDirectory(prefix="kernel-profile-") as d:
        shared = ROOT.parent / "shared"
        if shared.is_dir():
            (Path(d) / "shared").symlink_to(shared)       # benchmarks/run.py finds the meshes there
        for v in args.variants.split(","):
            copy = Path(d) / v
            make_copy(copy, v)
            env = dict(os.environ, PYTHONPATH=str(copy))
            for m in meshes:
                cmd = [sys.executable, str(HERE / "kernel_profile.py"), "--child", m,
                       "--repeats", str(1 if v == "count" else args.repeats)] + (["--count"] if v == "count" else [])
                p = subprocess.run(cmd, cwd=copy, env=env, capture_output=True, text=True)
                if p.returncode:
                    raise SystemExit(f"{v} {m}: {p.stderr[-2000:]}")
                results[(v, m)] = json.loads(p.stdout.strip().splitlines()[-1])
                if not args.json:
                    r = results[(v, m)]
                    print(f"# {v:9s} {m:6s} {r['render_ms']:7.2f} ms", flush=True)
    if args.json:
        print(json.dumps({f"{v}/{m}": r for (v, m), r in results.items()}, indent=2))
        return 0
    for m in meshes:
        full = results.get(("full", m))
        print(f"\n{m}: {full['parameter_sets'] if full else '?'} parameter sets, render (unpack + kernel) "
              f"{full['render_ms']:.1f} ms" if full else f"\n{m}:")
        if full and "manna_ms" in full:
            print(f"MANNA geometry + setup {full['manna_ms']:.1f} ms, frame-buffer clear "
                  f"{full['fb_clear_ms']:.2f} ms, parameter-set unpack {full['unpack_ms']:.1f} ms, "
                  f"kernel (render - unpack) {full['render_ms'] - full['unpack_ms']:.1f} ms")
        print("| stage removed | render ms | stage cost ms |")
        print("|---|---|---|")
        for v in args.variants.split(","):
            if v in ("full", "count") or (v, m) not in results:
                continue
            r = results[(v, m)]
            cost = f"{full['render_ms'] - r['render_ms']:.1f}" if full else "-"
            label = "pixel loop (left: per-triangle, per-scanline work)" if v == "no-pixels" else v[3:]
            print(f"| {label} | {r['render_ms']:.1f} | {cost} |")
        c = results.get(("count", m))
        if c:
            px = max(c["rm_pixels"], 1)
            print(f"cell cache: angle 1 hits {1 - c['miss_angle1'] / px:.1%}, angle 2 hits "
                  f"{1 - c['miss_angle2'] / px:.1%}, pixels with both angles hit "
                  f"{1 - c['pixels_missed'] / px:.1%} ({c['rm_pixels']} RM-shaded pixels)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
