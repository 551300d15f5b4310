"""The figures of docs/architectures.md that are not a `study bandwidth`
sweep: the dedicated setup processor's link bytes per triangle for each
mesh, and what limits it next.

    python benchmarks/architectures.py [--nodes 24] [--frames 1]

Per mesh (the built-in sphere and torus at 15 px per polygon; the test
meshes of ../shared/data/meshes where they are beside the repository,
framed by camera.fit): the `manna` and `dedicated` paths of the 1280x1024
mono config at 50 MB/s, timing only: link bytes per triangle, polygons/s,
bottleneck and the utilisations.  Then the sphere with the VISA's assumed
constants at the top of their bands (the VISA near the paper's 2.4 M/s),
to show the next limit.  Every figure comes from running the models.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from mannavisa.config import load_config  # noqa: E402
from mannavisa.system.run import run  # noqa: E402
from network.host.transport import InprocTransport  # noqa: E402

MESHES = ROOT.parent / "shared" / "data" / "meshes"
#: the VISA's assumed constants at the ends of their plausible ranges that
#: make it fastest (docs/validation.md: the band's top, about 2.48 M/s)
FAST_VISA = ("visa.bank_fifo=8", "visa.si_clocks_per_scanline=1", "visa.si_fifo_depth=256")


def point(sets, frames):
    cfg = load_config(ROOT / "configs" / "mono.toml", list(sets))
    st, _ = run(cfg, InprocTransport(), frames=frames, shade=False)
    u = st["utilization"]
    return {"polygons": st["architecture"]["polygons"] // frames, "pps": st["polygons_per_s"],
            "bytes": st["architecture"]["link_bytes_per_triangle"], "bottleneck": st["bottleneck"],
            "util": {k: v for k, v in u.items() if v is not None}}


def row(name, r):
    util = "  ".join(f"{k} {v:.0%}" for k, v in r["util"].items())
    return (f"| {name} | {r['polygons']} | {r['bytes']:.1f} | {r['pps'] / 1e3:.0f} K | "
            f"{r['bottleneck']} | {util} |")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--nodes", type=int, default=24)
    ap.add_argument("--frames", type=int, default=1)
    a = ap.parse_args(argv)
    meshes = [("sphere", ("scene.mesh='sphere'",)), ("torus", ("scene.mesh='torus'",))]
    for f in ("stanford-bunny.obj", "teapot.obj", "spot.obj", "suzanne.obj"):
        if (MESHES / f).exists():
            meshes.append((f[:-4], (f"scene.mesh='{MESHES / f}'", "camera.fit='auto'")))
    base = (f"system.manna_nodes={a.nodes}",)
    print(f"mono 1280x1024, 50 MB/s, {a.nodes} MANNA nodes, {a.frames} frame(s), timing only\n")
    print("| mesh, setup | triangles set up per frame | link bytes / triangle | polygons/s | bottleneck | "
          "utilisation |")
    print("|---|---|---|---|---|---|")
    for name, sets in meshes:
        for setup in ("manna", "dedicated"):
            print(row(f"{name}, {setup}", point((*base, *sets, f"system.setup={setup}"), a.frames)),
                  flush=True)
    print("\nthe sphere with the VISA at the top of its band (" + ", ".join(FAST_VISA) + "):\n")
    print("| setup, setup.sets_per_s | triangles | link bytes / triangle | polygons/s | bottleneck | "
          "utilisation |")
    print("|---|---|---|---|---|---|")
    for setup, rate in (("manna", None), ("dedicated", "2.4e6"), ("dedicated", "4.8e6")):
        sets = (*base, *FAST_VISA, f"system.setup={setup}") + ((f"setup.sets_per_s={rate}",) if rate else ())
        print(row(f"{setup}" + (f", {float(rate) / 1e6:g} M/s" if rate else ""), point(sets, a.frames)),
              flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
