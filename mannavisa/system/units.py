"""The VISAs of a run and how a view is put together from them.

Three different things are done to images after the VISAs draw them,
with three names:

* *assemble* (this module): one view from the units that drew it, under
  ``system.decomposition`` tiles (each unit's screen region) or depth
  (at each pixel the nearest z);
* *compositing* (this module): the depth decomposition's traffic, the
  written pixels each unit sends to its view's first VISA, and its time;
* *composite* (system/frames.py): the anaglyph or panorama shown beside
  the views.
"""
from __future__ import annotations

import numpy as np

from manna.node import Unit
from visa import fixedpoint as fx

from ..config import TILE_GRID, decomposition_layout
from .records import DepthPart


def build_units(cfg: dict, views: list[str]):
    """The VISAs of a run ([manna.node.Unit]) and their names: one per view
    (system.decomposition = channels: named as the view), or each view's
    share of system.channels VISAs (tiles: the screen regions of a
    TILE_GRID, row by row; depth: node k feeds the view's VISA k mod n),
    named view.i."""
    nv, per = decomposition_layout(cfg)
    dec = cfg["system"]["decomposition"]
    if dec == "channels":
        return [Unit(v) for v in range(len(views))], list(views)
    w, h = int(cfg["display"]["width"]), int(cfg["display"]["height"])
    units, names = [], []
    for v, name in enumerate(views):
        for i in range(per):
            if dec == "tiles":
                cols, rws = TILE_GRID[per]
                cx, cy = i % cols, i // cols
                reg = (cx * w // cols, cy * h // rws, (cx + 1) * w // cols, (cy + 1) * h // rws)
                units.append(Unit(v, region=reg))
            else:
                units.append(Unit(v, share=(i, per)))
            names.append(f"{name}.{i}")
    return units, names


def depth_part(vn, shade: bool) -> DepthPart:
    """What a depth-compositing VISA (visa.node.VisaNode) sends: the pixels
    and scanline runs it wrote this frame (the compositing traffic), and
    for the image its written mask and z."""
    m = vn.written.reshape(vn.r.height, vn.r.width)
    runs = int(np.count_nonzero(m[:, 0])) + int(np.count_nonzero(m[:, 1:] & ~m[:, :-1]))
    out = DepthPart(int(np.count_nonzero(m)), runs)
    if shade:
        out.z, out.written = vn.zmem, vn.written
    return out


def compositing_bytes(part: DepthPart) -> int:
    """Bytes a unit's written pixels take on the link: colour and z per
    pixel, a header per scanline run (visa.fixedpoint COMPOSE_*)."""
    return part.pixels * fx.COMPOSE_PIXEL_BYTES + part.runs * fx.COMPOSE_RUN_BYTES


def compositing_timing(units, end_ps: dict, depth: dict, n_views: int, bw: float,
                       latency_ps: int, t_pix_ps: int) -> dict:
    """Depth compositing (sort-last): every other VISA of a view sends the
    colour and z of the pixels it wrote (compositing_bytes) over the
    crossbar to the view's first VISA, which merges them by z as they come.
    That VISA's input link takes the senders one after the other, in the
    order they finish (ties: by VISA), once it has finished its own
    triangles; the merge (a z compare and write per pixel, t_pixel) keeps
    up with the link, so the view is done a pixel after the last byte
    arrives.  end_ps: each unit's end (ps), depth: its DepthPart;
    latency_ps: VISA -> crossbar -> VISA.  Returns {"end_ps", "links":
    {name: (bytes, busy ps)}, "sends": [(sender, receiver, start ps, end
    ps, bytes, pixels)]}; a link is named by its senders and receiver,
    e.g. visa1,visa2,visa3->visa0."""
    out = {"end_ps": 0, "links": {}, "sends": []}
    for v in range(n_views):
        us = [c for c, u in enumerate(units) if u.view == v]
        c0, senders = us[0], us[1:]
        free = end_ps[c0]
        order = sorted(senders, key=lambda c: (end_ps[c], c))
        end = free
        tot_b = busy = 0
        for c in order:
            nb = compositing_bytes(depth[c])
            start = max(end_ps[c], free)
            free = start + (latency_ps + int(round(nb / bw * 1e12)) if nb else 0)
            out["sends"].append((c, c0, start, free, nb, depth[c].pixels))
            tot_b, busy = tot_b + nb, busy + (free - start)
            end = free + (t_pix_ps if nb else 0)
        if senders:      # the compositing VISA's one input link carries them all
            out["links"][f"{','.join(f'visa{c}' for c in senders)}->visa{c0}"] = (tot_b, busy)
        out["end_ps"] = max(out["end_ps"], end if senders else 0)
    return out


def assemble(decomposition: str, units, view: int, parts: dict, depth: dict) -> np.ndarray:
    """One view's image from its units' (parts: {unit: (H, W, 3)}): tiles
    put each region together; depth takes at each pixel the nearest of the
    units that wrote it (equal z: the unit of the lower share, i.e. the
    lower index, wins; a single VISA keeps the triangle drawn first); where
    none wrote, the background."""
    us = [c for c, u in enumerate(units) if u.view == view]
    imgs = [parts[c] for c in us]
    if decomposition == "tiles":
        img = np.empty_like(imgs[0])
        for c, im in zip(us, imgs):
            x0, y0, x1, y1 = units[c].region
            img[y0:y1, x0:x1] = im[y0:y1, x0:x1]
        return img
    hw = imgs[0].shape[:2]
    z = np.stack([np.where(depth[c].written, depth[c].z, np.uint32(0xFFFFFFFF)).reshape(hw) for c in us])
    win = np.argmin(z, axis=0)           # first minimum: the lower index
    return np.take_along_axis(np.stack(imgs), win[None, :, :, None], 0)[0]
