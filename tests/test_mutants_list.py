"""benchmarks/mutants.py's curated slips still apply to the tree: every
original snippet occurs exactly once in its file (a refactor that moves
one would silently drop the mutant from the mutation check), and the
dependency rule that decides which numba caches a copy drops reaches the
kernel from its inline stages."""
from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

import mutants  # noqa: E402


def test_every_snippet_occurs_once():
    assert mutants.check(ROOT) == []
    assert len(mutants.MUTANTS) >= 25


def test_a_mutated_stage_drops_the_kernels_cache():
    for stage in ("visa/fast/scanline.py", "visa/fast/normal_shader.py", "visa/fast/framebuffer.py",
                  "visa/fixedpoint.py"):
        assert "visa/fast/kernel.py" in mutants.dependents(ROOT, stage), stage
    assert "manna/fast/setup.py" in mutants.dependents(ROOT, "visa/fixedpoint.py")
    assert "network/model/links.py" not in mutants.dependents(ROOT, "visa/zfilter.py")
