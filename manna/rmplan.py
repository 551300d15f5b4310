"""Which reflectance map is in which of VISA's eight RM slots, frame by
frame, for one channel (paper sec. 3.3: "up to eight RMs": different
surface reflection factors, walk-throughs; three per set under coloured
light, R, G, B in consecutive slots).

A frame draws some map sets (manna.objects: distinct material + lights),
each needing K = 1 (white light) or 3 (coloured) slots.  Two ways to
have them in place:

* double-buffered: when this frame's maps and the previous frame's each
  fit in half the slots (4), they live in two banks (slots 0-3 and
  4-7).  A frame whose maps differ from those in the bank in use has them
  loaded into the other bank *during the previous frame* (the VISA shades
  from one bank while the other is written) and switches at the buffer
  swap: the loads are charged to the previous frame.
* phased: otherwise the frame's sets are packed in send order into
  batches ("phases") of at most 8 slots; the slots a phase needs and does
  not already hold are loaded before its first triangle, the first
  phase's at the start of the frame and every later phase's after the
  previous phase's last triangle (a reload).  MANNA sends its triangles
  grouped by set in the same order, so a phase's triangles are all
  drawn before its slots are overwritten.

Frame 0's first loads happen at start-up, before the frame.  A slot
holding the map a phase needs (same set, same lights in eye space) is not
loaded again; with ``system.rm_every_frame`` every map counts as new
every frame.
"""
from __future__ import annotations

from dataclasses import dataclass, field

SLOTS = 8
HALF = SLOTS // 2


@dataclass(frozen=True)
class Load:
    set_id: int
    key: object          # what the maps depend on (Lighting.key())
    slot: int            # first slot
    k: int               # maps (1 or 3)
    phase: int           # phase of the frame that uses it (its own frame's; see FramePlan)


@dataclass
class FramePlan:
    frame: int
    slot: dict = field(default_factory=dict)      # set id -> first slot (the RM index)
    phase: dict = field(default_factory=dict)     # set id -> phase
    n_phases: int = 1
    double: bool = True
    #: loads before the frame starts: during the previous frame (into the
    #: other bank), or at start-up for frame 0
    early: list = field(default_factory=list)
    #: loads during the frame, phase by phase (the first phase's included)
    inframe: list = field(default_factory=list)

    @property
    def maps(self) -> int:
        return sum(l.k for l in self.early) + sum(l.k for l in self.inframe)


class RMPlanner:
    """Slot contents of one channel's VISA, frame after frame; plan()
    must be called for frames 0, 1, 2, ... in order."""

    def __init__(self, every_frame: bool = False):
        self.every = every_frame
        self.content = [None] * SLOTS
        self.bank = 0
        self.prev_need = None

    def plan(self, frame: int, sets) -> FramePlan:
        """sets: [(set id, key, k)] the frame draws, in send order."""
        sets = list(sets)
        gen = frame if self.every else 0
        need = sum(k for _, _, k in sets)
        first = self.prev_need is None
        double = need <= HALF and (first or self.prev_need <= HALF)
        fp = FramePlan(frame, double=double)
        if double:
            cur = _layout(sets, HALF * self.bank)
            if not first and self._holds(cur, gen):
                bank = self.bank
            else:
                bank = self.bank if first else 1 - self.bank
                lay = _layout(sets, HALF * bank)
                fp.early = self._loads(lay, gen, 0)
                self.bank = bank
            for sid, _, _, slot, _ in _layout(sets, HALF * self.bank):
                fp.slot[sid], fp.phase[sid] = slot, 0
        else:
            phases = _phases(sets)
            fp.n_phases = len(phases)
            for p, lay in enumerate(phases):
                loads = self._loads(lay, gen, p)
                (fp.early if (first and p == 0) else fp.inframe).extend(loads)
                for sid, _, _, slot, _ in lay:
                    fp.slot[sid], fp.phase[sid] = slot, p
            self.bank = 0
        self.prev_need = need
        return fp

    def _holds(self, lay, gen) -> bool:
        return all(self.content[slot + c] == (key, c, gen)
                   for _, key, k, slot, _ in lay for c in range(k))

    def _loads(self, lay, gen, phase) -> list:
        out = []
        for sid, key, k, slot, _ in lay:
            want = [(key, c, gen) for c in range(k)]
            if self.content[slot:slot + k] != want:
                self.content[slot:slot + k] = want
                out.append(Load(sid, key, slot, k, phase))
        return out


def _layout(sets, base: int):
    """[(set id, key, k, slot, 0)] packed from slot base."""
    out, s = [], base
    for sid, key, k in sets:
        out.append((sid, key, k, s, 0))
        s += k
    return out


def _phases(sets) -> list:
    """Greedy packing in send order into phases of at most SLOTS slots."""
    phases, cur, s = [], [], 0
    for sid, key, k in sets:
        if s + k > SLOTS:
            phases.append(cur)
            cur, s = [], 0
        cur.append((sid, key, k, s, len(phases)))
        s += k
    if cur or not phases:
        phases.append(cur)
    return phases
