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


def compositing_sends(units, end_ps: dict, depth: dict, n_views: int, net, geometry, t_pix_ps: int):
    """Depth compositing (sort-last) over the modeled crossbar: every other
    VISA of a view sends the colour and z of the pixels it wrote
    (compositing_bytes, one message) to the view's first VISA, which merges
    them by z as they come; the merge (a z compare and write per pixel,
    t_pixel) keeps up with the link, so the view is done a pixel after the
    last byte arrives.  A sender starts once it and the receiver have
    finished their own triangles (the receiver asks when its z-buffer is
    final), and on each link of its route after the frame's geometry
    (geometry: the network model's SimResult of the MANNA messages, or
    None): the frame's geometry goes first on a link, and compositing
    never delays it.  The senders' messages then contend with each other
    through the switches' ports and round-robin arbitration (net: the
    run's network.model.links.NetworkModel).

    end_ps: each unit's end; depth: its DepthPart.  Returns ({"end_ps",
    "sends": [(sender, receiver, start ps, end ps, bytes, pixels)]}, the
    SimResult of the compositing messages or None)."""
    lat = net.latency_ticks
    last = {}
    if geometry is not None:
        for n in net.link_names:
            e = geometry.link_grants(n)[1]
            if len(e):
                last[n] = int(e.max())
    ids, src, dst, nb, rdy, px = [], [], [], [], [], []
    for v in range(n_views):
        us = [c for c, u in enumerate(units) if u.view == v]
        c0 = us[0]
        for c in us[1:]:
            b = compositing_bytes(depth[c])
            if not b:
                continue
            route = net.topology.route(f"visa{c}", f"visa{c0}")
            free = max((last.get(L, 0) - k * lat for k, L in enumerate(route)), default=0)
            ids.append(c)
            src.append(f"visa{c}")
            dst.append(f"visa{c0}")
            nb.append(b)
            rdy.append(max(end_ps[c], end_ps[c0], free))
            px.append(depth[c].pixels)
    out = {"end_ps": 0, "sends": []}
    if not ids:
        return out, None
    ids = np.asarray(ids, np.int64)
    res = net.simulate({"msg_id": ids, "src": src, "dst": dst, "nbytes": np.asarray(nb, np.int64),
                        "ready_ticks": np.asarray(rdy, np.int64), "order_key": ids[:, None],
                        "src_id": ids, "dst_id": np.asarray([int(d[4:]) for d in dst], np.int64)})
    dl = res.delivery_ticks
    for i, c in enumerate(ids.tolist()):
        out["sends"].append((c, int(dst[i][4:]), rdy[i], int(dl[i]), nb[i], px[i]))
    out["end_ps"] = int(dl.max()) + t_pix_ps
    return out, res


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
