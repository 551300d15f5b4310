"""Wall time against virtual time of `mannavisa run` (issue "Emulator
speed", target 2: wall <= virtual).

Runs the README's stereo demo (1 frame), 10 frames of it with the sphere
spinning ("stereo": the steady-state stereo frame, `frame` and
`fr/virt` below) and 10 frames of the Stanford bunny in stereo (its mesh
beside the repository), each --embedded and with --np 2 and 3, `--repeat` times,
and prints per case (medians over the repeats):

  process   wall time of the whole command (interpreter start to exit)
  run       stats.json wall_time_s (Run construction + frames)
  virtual   the emulated machine's time (sum of frame times)
  ratio     run / virtual
  start     command start to the first frame's last image on disk
  frame     median wall time per frame after the first (intervals
            between the frames' images appearing: start-up excluded)

    python benchmarks/realtime.py [--repeat 3] [--cases demo,stereo,bunny] [--how emb,np2,np3]
                                  [--tree OTHER_CHECKOUT --label before]

--tree runs another checkout of the repository (e.g. `git worktree add
/tmp/old <commit>`) the same way, for before/after figures in one run;
the machine is shared and noisy: compare ratios within one run.
"""
from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BUNNY_MESH = "shared/data/meshes/stanford-bunny.obj"     # relative to the repo root's parent

CASES = {
    "demo": ("configs/stereo.toml", []),
    "bunny": ("configs/stereo.toml", ["--frames", "10",
                                      "--set", "camera.eye=[0,0.1,0.3]",
                                      "--set", "camera.target=[-0.02,0.1,0]",
                                      "--set", "camera.near=0.01", "--set", "stereo.convergence=0.3",
                                      "--set", "stereo.eye_separation=0.01",
                                      "--set", "scene.spin_deg_per_frame=2"]),
}
# the steady-state stereo frame (issue 23): the README's demo config, 10
# frames, the sphere spinning (maps re-sent), no file outside the repo
CASES["stereo"] = ("configs/stereo.toml", ["--frames", "10", "--set", "scene.spin_deg_per_frame=2"])
HOWS = {"emb": ["--embedded"], "np2": ["--np", "2"], "np3": ["--np", "3"]}


def _args(case: str, tree: Path) -> list[str]:
    cfg, extra = CASES[case]
    if case == "bunny":
        extra = [*extra, "--set", f"scene.mesh={tree.parent / BUNNY_MESH}"]
    return [cfg, *extra]


def run_once(case: str, how: str, tree: Path) -> dict:
    with tempfile.TemporaryDirectory(prefix="mv-realtime-") as tmp:
        out = Path(tmp) / "out"
        cmd = [sys.executable, "-m", "mannavisa.cli", "run", *_args(case, tree), "--out", str(out),
               *HOWS[how]]
        t0 = time.time()
        p = subprocess.run(cmd, cwd=tree, capture_output=True, text=True, stdin=subprocess.DEVNULL)
        wall = time.time() - t0
        if p.returncode != 0:
            raise SystemExit(f"{case} {how}: exit {p.returncode}\n{p.stdout}\n{p.stderr}")
        st = json.loads((out / "stats.json").read_text())
        # a frame is done when its last image is on disk
        done = {}
        for f in out.glob("frame*.png"):
            k = int(f.name[5:9])
            done[k] = max(done.get(k, 0.0), f.stat().st_mtime)
        times = [done[k] for k in sorted(done)]
        steps = [b - a for a, b in zip(times, times[1:])]
        return {"process": wall, "run": float(st["wall_time_s"]), "virtual": float(sum(st["virtual_time_s"])),
                "frames": int(st["frames"]), "start": (times[0] - t0) if times else float("nan"),
                "frame": statistics.median(steps) if steps else float("nan")}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--cases", default="demo,stereo,bunny")
    ap.add_argument("--how", default="emb,np2,np3")
    ap.add_argument("--tree", action="append", default=[], help="another checkout to run as well")
    ap.add_argument("--label", action="append", default=[], help="label of each --tree")
    ap.add_argument("--json", help="write the medians to this file")
    a = ap.parse_args(argv)
    trees = [("this", ROOT)] + [(a.label[i] if i < len(a.label) else f"tree{i}", Path(t).resolve())
                                for i, t in enumerate(a.tree)]
    rows = []
    print(f"{'case':6s} {'how':4s} {'tree':7s} {'process':>8s} {'run':>7s} {'virtual':>8s} {'ratio':>6s} "
          f"{'start':>6s} {'frame':>7s} {'fr/virt':>7s}")
    for case in a.cases.split(","):
        for how in a.how.split(","):
            for label, tree in trees:
                rs = []
                for _ in range(a.repeat):
                    rs.append(run_once(case, how, tree))
                med = {k: statistics.median(r[k] for r in rs) for k in rs[0]}
                per_frame_virtual = med["virtual"] / med["frames"]
                row = {"case": case, "how": how, "tree": label, **med,
                       "ratio": med["run"] / med["virtual"],
                       "frame_ratio": med["frame"] / per_frame_virtual}
                rows.append(row)
                print(f"{case:6s} {how:4s} {label:7s} {med['process']:7.2f}s {med['run']:6.2f}s "
                      f"{med['virtual'] * 1e3:6.1f}ms {row['ratio']:6.1f} {med['start']:5.2f}s "
                      f"{med['frame'] * 1e3:5.0f}ms {row['frame_ratio']:7.2f}", flush=True)
    if a.json:
        Path(a.json).write_text(json.dumps(rows, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
