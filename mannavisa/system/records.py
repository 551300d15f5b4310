"""The system model's frame tables, with named fields.

A frame of the model moves four kinds of record between its roles:
the MANNA nodes' link messages (`LinkMessages`), the network model's
schedule (`Schedule`), what reaches one VISA (`Delivery`) and what a VISA
reports back (`UnitResult`); the frame ends in one `FrameRecord`.  The
executor (system/run.py) carries them between processes in the envelopes
of system/protocol.py, which name the same fields.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from visa import paramset, texture

#: the columns of a link-message table on the wire (protocol "descriptors")
MESSAGE_COLUMNS = ("node", "seq", "unit", "nbytes", "count", "is_rm", "wire_bytes")


@dataclass
class LinkMessages:
    """A frame's link messages, one row each (sorted by node, then seq:
    the order the network model takes them in)."""
    node: np.ndarray        # int64, the sending MANNA node
    seq: np.ndarray         # int64, its send order (< 2**24)
    unit: np.ndarray        # int64, the VISA it goes to
    nbytes: np.ndarray      # int64, bytes charged on the link
    count: np.ndarray       # int64, parameter sets (a batch) or RM entries (a map block)
    is_rm: np.ndarray       # bool, a reflectance-map block
    wire_bytes: np.ndarray  # int64, bytes of the envelope that carried it (host side)
    ready_ticks: np.ndarray  # int64, virtual time from the frame's start (simtime ticks)

    @classmethod
    def from_table(cls, rows: np.ndarray, ready_ticks: np.ndarray) -> "LinkMessages":
        c = {n: rows[:, i] for i, n in enumerate(MESSAGE_COLUMNS)}
        c["is_rm"] = c["is_rm"] != 0
        return cls(**c, ready_ticks=ready_ticks)

    @classmethod
    def empty(cls) -> "LinkMessages":
        return cls.from_table(np.zeros((0, len(MESSAGE_COLUMNS)), np.int64), np.zeros(0, np.int64))

    def table(self) -> np.ndarray:
        """(N, 7) int64 in MESSAGE_COLUMNS order."""
        return np.stack([self.node, self.seq, self.unit, self.nbytes, self.count,
                         self.is_rm.astype(np.int64), self.wire_bytes], 1).astype(np.int64, copy=False) \
            if len(self.node) else np.zeros((0, len(MESSAGE_COLUMNS)), np.int64)

    def __len__(self) -> int:
        return len(self.node)

    @property
    def ids(self) -> np.ndarray:
        """node << 24 | seq: a message's id, unique in the frame."""
        return (self.node << 24) | self.seq

    def sorted(self) -> "LinkMessages":
        order = np.lexsort((self.seq, self.node))
        return LinkMessages(*(getattr(self, n)[order] for n in (*MESSAGE_COLUMNS, "ready_ticks")))

    def to_unit(self, c: int) -> np.ndarray:
        """Row indices of the messages for VISA c, in table order."""
        return np.nonzero(self.unit == c)[0]


@dataclass
class NodeFinish:
    """A MANNA node's frame: when its compute ended (virtual s from the
    frame's start), the parameter sets it made for each view and where
    each view's triangles went (culled, clipped, sent, ...)."""
    node: int
    finish_s: float
    view_sets: list
    triangles: list = field(default_factory=list)   # per view: its counts of stats.TRIANGLE_KEYS


@dataclass
class Schedule:
    """The network model's answer for a frame: per VISA, the ids of its
    messages (LinkMessages.ids) and when each reaches it (after the
    dedicated setup processor, if any); per link, bytes and busy time.
    Times in integer ticks (simtime), as the network model keeps them."""
    arrivals: list          # per unit: (ids int64, arrival int64 ticks)
    links: list             # [(name, bytes, busy ticks)]
    net_end_ticks: int      # when the last message left the network


@dataclass
class Delivery:
    """What reaches one VISA in a frame, as columns in schedule order."""
    arrival: np.ndarray     # int64 ticks
    is_rm: np.ndarray       # bool
    stream: np.ndarray      # int64, index into streams (batches)
    start: np.ndarray       # int64, first parameter set of a batch in its stream
    count: np.ndarray       # int64
    streams: list           # protocol.PsetStream
    maps: dict              # delivery index -> RM maps
    phase: np.ndarray       # int64, a batch's RM phase
    rm_order: dict          # delivery index -> the RM block's place in its node's send order


@dataclass
class DepthPart:
    """What a depth-compositing VISA sends towards its view's first VISA:
    the pixels it wrote (and their scanline runs), and for the image
    their mask and z."""
    pixels: int
    runs: int
    z: np.ndarray | None = None         # (H*W,) uint32 z-memory
    written: np.ndarray | None = None   # (H*W,) bool


@dataclass
class UnitResult:
    """One VISA's frame: its statistics (stats.json channel keys), the
    image planes it reports, its timeline (visa.node TIMELINE_COLUMNS) and,
    under depth compositing, its DepthPart.  ticks: the frame's times as
    the model reads them, integer ticks (visa.node.VisaNode.frame_ticks:
    end, busy, fb_stall, ...); the stats' ``_s`` are for reporting only."""
    unit: int
    stats: dict
    timeline: np.ndarray
    ticks: dict = field(default_factory=dict)
    planes: list = field(default_factory=list)
    image: np.ndarray | None = None     # (H, W, len(planes)) uint8
    depth: DepthPart | None = None
    clock_ps: tuple | None = None       # VISA alone: (start, render end, drained, frame end), unit's clock


@dataclass
class FrameRecord:
    """One frame of the system model, as the stats and the trace read it."""
    frame: int
    virtual_time_s: float
    stats: dict                          # stats.json per_frame entry
    images: dict = field(default_factory=dict)   # view name -> composed image (tiles, depth)


def split_records(arr, layout):
    """Packed records -> (base parameter sets, extension records or None)."""
    rs = paramset.record_size(layout)
    if arr.shape[1] == rs:
        return arr, None
    return np.ascontiguousarray(arr[:, :rs]), np.ascontiguousarray(arr[:, rs:])


class PsetStream:
    """One decoded, fully validated ps_batch envelope: its records as they
    travelled (base parameter sets and any extension records), unpacked
    to fields only where they are rendered."""
    __slots__ = ("n", "layout", "base", "ext", "side", "batches", "phases")

    def __init__(self, n, layout, base, ext, side, batches, phases=None):
        self.n, self.layout, self.base, self.ext = n, layout, base, ext
        self.side, self.batches, self.phases = side, batches, phases

    def fields(self) -> dict:
        f = paramset.unpack_fast(self.base, self.layout, check=False)
        if texture.is_texture_ext(self.ext):
            f.update(texture.fields_of(self.ext))
        elif self.ext is not None:
            f["ext"] = self.ext
        return f


# -- what reaches a VISA's process: the payload table ------------------------
def stream_of(out, layout: str, batches: np.ndarray, phases=None) -> PsetStream:
    """A node's stream for one unit (manna.pipeline.NodeOutput) as the
    PsetStream it decodes to on the other side, without the wire."""
    base, ext = split_records(out.packed, layout)
    side = None if out.side is None else np.ascontiguousarray(out.side, np.float64)   # as on the wire
    return PsetStream(int(out.packed.shape[0]), layout, base, ext, side,
                      np.asarray(batches, np.int64).reshape(-1, 3), phases)


def payload_table(items) -> dict:
    """items: [(node, seq, maps)] for RM blocks and [(node, PsetStream)] for
    streams, in the order received -> the table the model's deliveries()
    reads: message key node << 24 | seq (sorted, unique: a later message
    with the same key replaces an earlier one) -> stream, start, count,
    phase or RM maps."""
    streams, maps = [], []
    keys, kind, ref, start, count, phase = [], [], [], [], [], []
    for it in items:
        if len(it) == 3:
            node, seq, m = it
            key = (node << 24) | seq
            if not 0 <= key < (1 << 63):
                continue
            keys.append(np.array([key], np.int64))
            kind.append(np.ones(1, bool))
            ref.append(np.array([len(maps)], np.int64))
            start.append(np.zeros(1, np.int64))
            count.append(np.zeros(1, np.int64))
            phase.append(np.zeros(1, np.int64))
            maps.append(m)
        else:
            node, body = it
            bt = body.batches
            keys.append((node << 24) | bt[:, 0])
            kind.append(np.zeros(len(bt), bool))
            ref.append(np.full(len(bt), len(streams), np.int64))
            start.append(bt[:, 1])
            count.append(bt[:, 2])
            phase.append(np.zeros(len(bt), np.int64) if body.phases is None else body.phases)
            streams.append(body)
    cat = (lambda x, dt: np.concatenate(x) if x else np.zeros(0, dt))
    keys = cat(keys, np.int64)
    # last occurrence of each key
    uk, rev = np.unique(keys[::-1], return_index=True)
    last = len(keys) - 1 - rev
    return {"keys": uk, "entry": last, "is_rm": cat(kind, bool), "ref": cat(ref, np.int64),
            "start": cat(start, np.int64), "count": cat(count, np.int64),
            "phase": cat(phase, np.int64), "streams": streams, "maps": maps}




def local_items(tables, n_phases, layout: str) -> list:
    """The payload_table items of nodes' frames in this process, without
    the wire: tables [(MannaNode, MessageTable)]; n_phases(unit): the RM
    phases of the unit's view (a stream carries its batches' phases only
    when there are several)."""
    items = []
    for node, t in tables:
        for seq in sorted(t.rm_maps):
            items.append((node.id, seq, t.rm_maps[seq]))
        for ci in sorted(node.streams):
            items.append((node.id, stream_of(node.streams[ci], layout, t.stream_batches(ci),
                                             t.stream_phases(ci) if n_phases(ci) > 1 else None)))
    return items
