"""The measured figures of docs/models.md that `mannavisa study paper` does
not print: the bank-controller queue depth sweep and MANNA's own
parameter-set rate.

* VISA triangles/s on the default 15-pixel sphere (1280 x 1024, the
  mono VISA alone: mannavisa.studies.paper.measure_visa) for
  visa.bank_fifo = 1, 2, 4, 8 with the even/odd and the plain A..H bank
  sequence;
* the parameter sets/s 8 MANNA nodes produce on the built-in sphere when
  the links are not the bottleneck (configs/mono.toml as `study paper`
  runs it, system.link_bandwidth raised to 5 GB/s; the run reports the
  bottleneck).

    python benchmarks/model_figures.py
"""
from __future__ import annotations

import sys

from mannavisa.studies import paper


def main() -> int:
    print("| visa.bank_fifo | even/odd: M triangles/s | plain A..H: M triangles/s |")
    print("|---|---|---|")
    for depth in (1, 2, 4, 8):
        r = [paper.measure_visa([f"visa.bank_fifo={depth}", f"visa.bank_sequence={seq}"])["polygons_per_s"]
             for seq in ("even-odd", "plain")]
        print(f"| {depth} | {r[0] / 1e6:.2f} | {r[1] / 1e6:.2f} |", flush=True)
    cfg = paper._cfg(str(paper._configs_dir() / "mono.toml"), [*paper.MONO_SETS, "system.link_bandwidth=5e9"])
    stats, _ = paper._run(cfg, 2)
    print(f"8 MANNA nodes, links at 5 GB/s: {stats['polygons_per_s'] / 1e6:.2f} M parameter sets/s "
          f"(bottleneck: {stats['bottleneck']})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
