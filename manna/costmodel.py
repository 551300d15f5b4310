"""MANNA compute-time model: i860XP at 50 MHz, two per node (sec. 2).

The paper gives no cycle counts; these are estimates from the work each
stage does, written as i860 cycles (pipelined FP: about one flop per
cycle sustained, no hardware divide: a reciprocal by Newton-Raphson costs
about 20 cycles).  All are config keys ([manna] cycles_*), so studies can
move them; docs/models.md gives the derivation.

  transform  per vertex: 4x4 position 28 flops + 3x3 normal 15 flops
             + 1/w reciprocal 20 -> 64 cycles; each vertex once per block of
             32 faces (about 0.6 vertices per triangle on a closed mesh)
  cull       homogeneous 3x3 determinant, 14 flops + branch -> 20
  clip test  6 plane tests x 3 vertices -> 40; a triangle that straddles
             a plane is clipped: + 600 (Sutherland-Hodgman, fan)
  setup      sort 10, 3 reciprocals 60, edges 15, z and 3 normal planes
             48, plane values at the reference pixel 16, 18 float->fixed
             conversions with clamps 72, packing 24 words + checksum 48
             -> 280 per parameter set
  RM entry   tan, normalise, per light N.L, R.V and a pow by table
             -> 60 + 60 per light

What-if architectures (docs/architectures.md):
  dedicated setup (system.setup): no setup on MANNA; per vertex its record
             for the setup processor, 6 conversions -> 24; per triangle
             its index record -> 20
  tiles (system.decomposition): per parameter set, the region test -> 16

The two CPUs share the node's triangles (perfect split; the 4-way
interleaved 400 MB/s DRAM is not the limit at these rates).
"""
from __future__ import annotations



class MannaCost:
    def __init__(self, cfg: dict):
        m = cfg["manna"]
        self.rate = float(m["clock_hz"]) * int(m["cpus_per_node"])     # cycles/s
        self.transform = float(m["cycles_transform"])
        self.cull = float(m["cycles_cull"])
        self.clip_test = float(m["cycles_clip"])
        self.clip = float(m["cycles_clip_straddle"])
        self.setup = float(m["cycles_setup"])
        self.rm_entry = float(m["cycles_rm_entry"])
        self.vertex_record = float(m["cycles_vertex_record"])
        self.tri_record = float(m["cycles_triangle_record"])
        self.sort = float(m["cycles_sort"])
        self.rm_light = float(m["cycles_rm_light"])

    def rm_seconds(self, entries: int, lights: int) -> float:
        return entries * (self.rm_entry + self.rm_light * max(lights, 1)) / self.rate
