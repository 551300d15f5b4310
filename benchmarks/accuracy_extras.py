"""The figures of docs/accuracy.md's envelope section that `mannavisa study
accuracy` does not write (envelope.csv has the polygon-size, shininess
and visual-angle sweeps), computed with the stability tests' own scenes:

* fast-Phong drift on the 2048-px span (tests/test_stability_long_spans.py:
  fast_phong_span): the bound fp_drift_bound and the measured |kernel -
  exact quadratic| at the pixel farthest from the reference pixel;
* one z LSB in eye-space depth at depth 100, near 0.1, far 1000 (z_resolution);
* close perspective at 50 degrees (the Figure 7 scene, 256 px, and the
  160 px of test_stability_perspective.py): highlight displacement and
  PSNR of fast Phong, polar angle, Gouraud and the RM against
  local-viewer phong;
* the sliver fan (test_stability_clipping.py: sliver_fan): every method's
  PSNR against phong.

    python benchmarks/accuracy_extras.py
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

import test_stability_clipping as TC  # noqa: E402
import test_stability_long_spans as TL  # noqa: E402

from manna import extend as mext  # noqa: E402
from mannavisa.config import load_config  # noqa: E402
from mannavisa.studies import accuracy as A  # noqa: E402
from visa import fixedpoint as fx  # noqa: E402


def main() -> int:
    X, Y, err, tol, lt, st = TL.fast_phong_span(0.0)
    i = int(np.argmax(X))
    print(f"fast-Phong drift, {int(X[i])} px from the reference pixel: bound "
          f"{mext.fp_drift_bound(X[i], Y[i]):.2g}, measured {err[i] / fx.RM_ONE:.2g} "
          f"({err[i]:.1f} steps of the 12-bit lightness); worst pixel of the span {err.max() / fx.RM_ONE:.2g}")
    print(f"one z LSB at depth 100 (near 0.1, far 1000): {float(A.z_resolution(100.0, 0.1, 1000.0)):.2g}")
    cfg = load_config(None)
    for size in (256, 160):
        for m in ("reflectance-map", "fast-phong", "polar-angle", "gouraud"):
            r = A.visual_angle_errors(cfg, (50.0,), size=size, method=m)[0]
            print(f"50 degrees, {size} px, {m}: displacement {r['displacement_px']:.2f} px, "
                  f"PSNR {r['psnr_db']:.1f} dB", flush=True)
    c = load_config(None, ["display.width=160", "display.height=128", "visa.local_viewer=false"])
    mesh = TC.sliver_fan()
    for m in ("gouraud", "fast-phong", "polar-angle", "reflectance-map"):
        print(f"sliver fan, {m}: PSNR {A.method_error(c, m, mesh=mesh)['psnr']:.1f} dB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
