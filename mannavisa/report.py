"""``mannavisa report DIR``: one self-contained DIR/report.html of a
finished ``mannavisa run`` (it needs no network to view: the images are
PNG data URIs, the charts matplotlib PNGs, the topology inline SVG).

It shows the bottleneck in one sentence naming the key that would move
it, with the gain of the suggested change measured by timing-only runs of
the model (never estimated); the last frame's images (stereo: the eyes
side by side, then the anaglyph); each frame's virtual time stacked by
resource (stats.json ``time_by_resource_s``); the utilisation of every
resource (a table of the links where they are too many to label); each
MANNA node's load with the reason for an imbalance; the topology, each
link coloured by its utilisation; the keys that differ from the defaults,
then the whole config."""
from __future__ import annotations

import base64
import html
import io
import json
from pathlib import Path

from manna.costmodel import MannaCost
from network.host.transport import InprocTransport
from network.model.topology import Topology, natural_key, split_link

from .config import SCHEMA, load_config
from .errors import INPUT_ERRORS, UserError, user_message
from .output import write_text
from .studies.charts import STYLE
from .stats import RENDER, SPLIT_KEYS
from .system.frames import frame_files, image_name
from .system.model import SystemModel
from .system.run import run

# keys of stats.json the report reads (stats.TOP_KEYS)
RUN_KEYS = ("frames", "virtual_time_s", "bottleneck", "utilization", "links", "visa", "manna", "per_frame")

#: why stats.json's time_by_resource_s and the utilisations differ (docs/outputs.md says it too)
SPLIT_VS_UTILISATION = ("These shares follow the critical path, not busy time: MANNA computing while the "
                        "VISA is still rendering earlier batches does not show here, so a resource can "
                        "be busy most of the time (its utilisation) yet hold up the frames little "
                        "(its share here).")

SPLIT_LABEL = {"manna": "waiting for MANNA", "link": "waiting on the links",
               "setup": "waiting in the setup processor", "visa": "VISA rendering",
               "frame-buffer": "VISA frame-buffer stalls", "compositing": "depth compositing"}


class RunDir:
    """A finished run's directory, checked: stats.json, config.toml and
    every frame's images (UserError naming what is missing)."""

    def __init__(self, path):
        d = Path(path)
        if not d.is_dir():
            raise UserError(f"report {path}: no such directory")
        self.dir = d
        sp = d / "stats.json"
        temps = sorted(p.name for p in d.glob(".*.tmp"))
        pngs = sorted(p.name for p in d.glob("frame*.png"))
        if not sp.is_file():
            if pngs or temps or (d / "config.toml").exists():
                raise UserError(f"{d}: a half-written run: no stats.json (the run did not finish)")
            raise UserError(f"{d}: holds no run (no stats.json)")
        if temps:
            raise UserError(f"{d}: a half-written run: {temps[0]} (a write in progress or interrupted)")
        try:
            stats = json.loads(sp.read_text())
        except (json.JSONDecodeError, UnicodeDecodeError) as e:
            raise UserError(f"{sp}: not valid JSON ({getattr(e, 'msg', e)}, line "
                            f"{getattr(e, 'lineno', '?')})") from None
        if not isinstance(stats, dict):
            raise UserError(f"{sp}: not the statistics of a run (a JSON {type(stats).__name__})")
        if stats.get("command") == RENDER or ("command" not in stats and "totals" in stats):
            raise UserError(f"{sp}: written by `mannavisa render`, which models no MANNA or network; "
                            "report reads the directory of a `mannavisa run`")
        missing = [k for k in RUN_KEYS if k not in stats]
        if missing:
            raise UserError(f"{sp}: not the statistics of a run (no {missing[0]!r})")
        n = stats["frames"]
        if not (isinstance(n, int) and n >= 1 and isinstance(stats["per_frame"], list)
                and len(stats["per_frame"]) == n and len(stats["virtual_time_s"]) == n):
            raise UserError(f"{sp}: frames does not match its per-frame records")
        cp = d / "config.toml"
        if not cp.is_file():
            raise UserError(f"{d}: a half-written run: no config.toml")
        self.config_text = cp.read_text()
        self.cfg = load_config(str(cp))
        for f in range(n):
            for name in frame_files(self.cfg):
                if not (d / image_name(f, name)).is_file():
                    raise UserError(f"{d}: a half-written run: {image_name(f, name)} missing")
        self.stats = stats
        self.frames = n

    def image(self, f: int, name: str) -> bytes:
        return (self.dir / image_name(f, name)).read_bytes()


# ----------------------------------------------------------------------
def bottleneck_sentence(stats: dict, cfg: dict) -> str:
    """The bottleneck in one sentence, naming the key that would move it."""
    b = stats["bottleneck"]
    s, v = cfg["system"], cfg["visa"]
    if b == "none":
        return ("Nothing limits this run: no parameter set was rendered (the scene is outside the view "
                "or culled); camera.fit = \"auto\" frames the scene.")
    if b == "link":
        top = max(stats["links"], key=lambda l: l["utilization"])
        return (f"The links limit this run: {top['name']} is busy {top['utilization']:.1%} of the "
                f"virtual time; more link bandwidth, system.link_bandwidth (now "
                f"{s['link_bandwidth'] / 1e6:g} MB/s), would move it.")
    if b == "manna":
        top = max(stats["manna"], key=lambda m: m["busy"])
        return (f"The MANNA nodes limit this run: node {top['node']} computes {top['busy']:.1%} of the "
                f"virtual time; more nodes, system.manna_nodes (now {s['manna_nodes']}), would move it.")
    if b == "setup":
        a = stats["architecture"]
        return (f"The dedicated setup processors limit this run: the busiest is busy "
                f"{max(a['setup_busy']):.1%} of the virtual time; a faster one, setup.sets_per_s (now "
                f"{cfg['setup']['sets_per_s'] / 1e6:g} M/s), would move it.")
    if b == "compositing":
        top = max(stats["architecture"]["compositing_links"], key=lambda l: l["utilization"])
        return (f"Depth compositing limits this run: {top['name']} carries pixels "
                f"{top['utilization']:.1%} of the virtual time; more link bandwidth, "
                f"system.link_bandwidth (now {s['link_bandwidth'] / 1e6:g} MB/s), or tiles "
                f"(system.decomposition) would move it.")
    top = max(stats["visa"], key=lambda x: x["busy"])
    if b == "frame-buffer":
        return (f"The frame buffer limits this run: VISA {top['channel']} stalls on its banks for "
                f"{top['fb_stall']:.1%} of the virtual time; deeper bank controllers, visa.bank_fifo "
                f"(now {v['bank_fifo']}), would move it.")
    return (f"The VISA renderers limit this run: VISA {top['channel']} is busy {top['busy']:.1%} of the "
            f"virtual time; a faster pipeline clock, visa.t_pixel (now {v['t_pixel'] * 1e9:g} ns), "
            f"would move it.")


#: the change the headline suggests for each bottleneck: (key, factor, what it is)
SUGGESTION = {"link": ("system.link_bandwidth", 2, "2x link bandwidth"),
              "compositing": ("system.link_bandwidth", 2, "2x link bandwidth"),
              "manna": ("system.manna_nodes", 2, "2x MANNA nodes"),
              "setup": ("setup.sets_per_s", 2, "2x setup processor rate"),
              "frame-buffer": ("visa.bank_fifo", 2, "2x bank FIFO depth"),
              "visa": ("visa.t_pixel", 0.5, "2x VISA pixel rate")}
#: frames the gain is measured over (the run's first ones): a long run's
#: report stays quick, and both sides are measured over the same frames
GAIN_FRAMES = 8


def timing_fps(cfg: dict, frames: int) -> float:
    """Frames per second of virtual time of a timing-only run (the VISA
    computes no colour; its timing is the same: system/run.py)."""
    stats, _ = run(cfg, InprocTransport(), frames=frames, shade=False)
    vt = float(sum(stats["virtual_time_s"]))
    return frames / vt if vt > 0 else 0.0


def measure_gain(rd: "RunDir") -> dict | None:
    """The headline's suggestion, measured: timing-only runs of the run's
    first GAIN_FRAMES frames at the config as run and at the suggested
    value.  None when nothing limits the run (nothing rendered)."""
    b = rd.stats["bottleneck"]
    if b not in SUGGESTION:
        return None
    key, factor, what = SUGGESTION[b]
    sec, k = key.split(".")
    now = rd.cfg[sec][k]
    new = int(now * factor) if isinstance(now, int) else float(now) * factor
    n = min(rd.frames, GAIN_FRAMES)
    out = {"key": key, "what": what, "now": now, "new": new, "frames": n}
    try:
        cfg2 = load_config(str(rd.dir / "config.toml"), [f"{key}={new!r}"])
        out["base_fps"] = timing_fps(rd.cfg, n)
        out["new_fps"] = timing_fps(cfg2, n)
    except INPUT_ERRORS as e:      # the suggested value does not fit this config
        out["error"] = user_message(e)
    return out


def _value(key: str, v) -> str:
    """A suggested key's value in its unit."""
    if key == "system.link_bandwidth":
        return f"{v / 1e6:g} MB/s"
    if key == "visa.t_pixel":
        return f"{v * 1e9:g} ns"
    if key == "setup.sets_per_s":
        return f"{v / 1e6:g} M/s"
    return f"{v:g}"


def _pct_range(vals) -> str:
    a, b = f"{min(vals):.0%}", f"{max(vals):.0%}"
    return a if a == b else f"{a}-{b}"


def gain_sentence(g: dict | None) -> str:
    if g is None:
        return ""
    span = "frame 0" if g["frames"] == 1 else f"frames 0-{g['frames'] - 1}"
    if "error" in g:
        return f" ({g['what']}, {g['key']} = {_value(g['key'], g['new'])}, could not be measured: {g['error']})"
    gain = g["new_fps"] / g["base_fps"] - 1 if g["base_fps"] > 0 else 0.0
    return (f" {g['what']} ({g['key']} {_value(g['key'], g['now'])} -> {_value(g['key'], g['new'])}): "
            f"{g['base_fps']:.1f} -> "
            f"{g['new_fps']:.1f} frames/s ({gain:+.0%}), measured by timing-only runs of {span}.")


# -- MANNA load per node ---------------------------------------------------
def _ranges(ids: list[int]) -> str:
    """[0, 1, 2, 5] -> "0-2, 5"."""
    out, run_ = [], []
    for i in sorted(ids):
        if run_ and i == run_[-1] + 1:
            run_.append(i)
        else:
            if run_:
                out.append(run_)
            run_ = [i]
    if run_:
        out.append(run_)
    return ", ".join(f"{r[0]}-{r[-1]}" if len(r) > 1 else f"{r[0]}" for r in out)


def manna_load(rd: "RunDir") -> tuple[list[dict], str]:
    """Each MANNA node's faces, busy share and the share of it spent
    computing reflectance maps, and a sentence on any imbalance.  The
    faces and the maps each node computes are the run's own: the run's
    face split (manna.node.split_faces) and its map plan replayed frame by
    frame (SystemModel.rm_jobs: the k-th distinct map of a frame is computed by
    node k mod N), charged with the node's cost model as the run charges
    them (MannaNode.frame_table)."""
    st = rd.stats
    vt = float(sum(st["virtual_time_s"]))
    sm = SystemModel(rd.cfg, shade=False, frames=rd.frames)
    sm.startup_rm({})
    cost = MannaCost(rd.cfg)
    rm = {k: 0.0 for k in range(sm.n_nodes)}
    maps = 0
    for f in range(rd.frames):
        sm.scene.state(f)
        jobs, _ = sm.rm_jobs(f)
        for k, js in jobs.items():
            done = set()
            for j in js:
                ci, m, nl, key = j[:4]
                if (j[4] if len(j) > 4 else True) and key not in done:
                    done.add(key)
                    rm[k] += cost.rm_seconds(int(m.size), nl)
                    maps += 1
    rows = [{"node": m["node"], "faces": len(sm.ranges[m["node"]]), "busy": float(m["busy"]),
             "rm": rm[m["node"]] / vt if vt > 0 else 0.0} for m in st["manna"]]
    if not rows:
        return rows, ""
    busy = [x["busy"] for x in rows]
    faces = [x["faces"] for x in rows]
    spread = max(busy) - min(busy)
    fr = f"{min(faces):,}-{max(faces):,} faces per node" if min(faces) != max(faces) else f"{faces[0]:,} faces each"
    if spread < 0.10:
        return rows, (f"The MANNA nodes are evenly loaded: busy {_pct_range(busy)} of the virtual "
                      f"time ({fr}).")
    rm_spread = max(x["rm"] for x in rows) - min(x["rm"] for x in rows)
    if rm_spread >= 0.5 * spread:
        with_rm = [x["node"] for x in rows if x["rm"] > 0]
        without = [x["node"] for x in rows if x["rm"] == 0]
        hi = [x["busy"] for x in rows if x["rm"] > 0]
        lo = [x["busy"] for x in rows if x["rm"] == 0]
        return rows, (
            f"The MANNA nodes are unevenly loaded because of the reflectance maps: nodes {_ranges(with_rm)} "
            f"compute them ({maps} map computations in {rd.frames} frame(s), the k-th distinct map of a frame "
            f"on node k mod {len(rows)}: {_pct_range([x['rm'] for x in rows if x['rm'] > 0])} of the virtual "
            f"time) and are busy {_pct_range(hi)}"
            + (f", nodes {_ranges(without)} compute none and are busy {_pct_range(lo)}" if lo else "")
            + f"; the triangles are dealt evenly ({fr}).")
    geo = [x["busy"] - x["rm"] for x in rows]
    return rows, (f"The MANNA nodes' triangles cost them unevenly: busy {_pct_range(busy)} "
                  f"({fr}); a node's share of culled and clipped triangles, which cost less than a set-up "
                  f"one, sets its load (triangles alone: {_pct_range(geo)}).")


# -- the config against the defaults ---------------------------------------
def changed_keys(cfg: dict) -> list[tuple[str, object, object]]:
    """(key, value, default) of every schema key whose value is not its
    default, in schema order."""
    out = []
    for path, key in SCHEMA.items():
        node = cfg
        for part in path.split("."):
            if not isinstance(node, dict) or part not in node:
                node = None
                break
            node = node[part]
        d = key.default
        if node is not None and node != d and not (isinstance(d, float) and isinstance(node, (int, float))
                                                   and float(node) == d):
            out.append((path, node, d))
    return out


def _short(v) -> str:
    t = json.dumps(v) if not isinstance(v, str) else repr(v)
    return t if len(t) <= 80 else t[:77] + "..."


def _png_uri(data: bytes) -> str:
    return "data:image/png;base64," + base64.b64encode(data).decode()


def _figure_uri(fig) -> str:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100, bbox_inches="tight", metadata={"Software": None})
    return _png_uri(buf.getvalue())


def _frame_chart(stats: dict) -> str | None:
    """Each frame's virtual time, stacked by resource."""
    pf = stats["per_frame"]
    if not all("time_by_resource_s" in r for r in pf):
        return None
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(8, 3.2))
    x = [r["frame"] for r in pf]
    bottom = [0.0] * len(pf)
    for k in chart_keys(stats):  # the legend lists what this run has
        h = [r["time_by_resource_s"].get(k, 0.0) * 1e3 for r in pf]
        ax.bar(x, h, bottom=bottom, color=STYLE[k][1], label=SPLIT_LABEL[k], width=0.8)
        bottom = [a + b for a, b in zip(bottom, h)]
    ax.set_xlabel("frame")
    ax.set_ylabel("virtual time (ms)")
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    if len(x) <= 20:
        ax.set_xticks(x)
    uri = _figure_uri(fig)
    plt.close(fig)
    return uri


#: at this many bars (links, nodes) the chart's labels cannot be read: a table instead
LABEL_MAX = 50


def links_table(stats: dict) -> str:
    """The links that carry traffic as a table, busiest first, where they
    are LABEL_MAX or more (too many to label in the chart); else ""."""
    links = sorted((l for l in stats["links"] if l["bytes"]),
                   key=lambda l: (-l["utilization"], natural_key(l["name"])))
    if len(links) < LABEL_MAX:
        return ""
    return (f'<p class="note" id="links-table">{len(links)} links carry traffic, too many to label in the '
            'chart: here they are, busiest first.</p>'
            + _table([("link", "bytes", "busy")] + [(l["name"], f"{l['bytes']:,}", f"{l['utilization']:.1%}")
                                                   for l in links]))


def chart_keys(stats: dict) -> list[str]:
    """The resources the per-frame chart (and its legend) shows: those that
    took some of the frames' time in this run."""
    return [k for k in SPLIT_KEYS if any(r["time_by_resource_s"].get(k, 0.0) for r in stats["per_frame"])]


def _utilisation_chart(stats: dict) -> str:
    """Busy fraction of every resource: MANNA nodes, links with traffic, VISA."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    groups = [("MANNA nodes", [(f"manna{m['node']}", m["busy"]) for m in stats["manna"]], STYLE["manna"][1]),
              ("links carrying traffic", [(l["name"], l["utilization"]) for l in stats["links"] if l["bytes"]],
               STYLE["link"][1]),
              ("VISA", [(f"visa {v['channel']}", v["busy"]) for v in stats["visa"]], STYLE["visa"][1])]
    fig, axes = plt.subplots(1, 3, figsize=(11, max(2.5, 0.16 * max(len(g[1]) for g in groups) + 1)))
    for ax, (title, items, col) in zip(axes, groups):
        names = [n for n, _ in items]
        ax.barh(range(len(items)), [u * 100 for _, u in items], color=col)
        if len(items) >= LABEL_MAX:       # unreadable as labels: the table below the chart names them
            ax.set_yticks([])
            title = f"{title} ({len(items)}: table below)"
        else:
            ax.set_yticks(range(len(items)), names, fontsize=7 if len(items) < 40 else 5)
        ax.invert_yaxis()
        ax.set_xlim(0, 100)
        ax.set_xlabel("busy (% of virtual time)")
        ax.set_title(title, fontsize=10)
    if stats["visa"] and any(v["fb_stall"] > 0 for v in stats["visa"]):
        ax = axes[2]
        ax.barh(range(len(stats["visa"])), [v["fb_stall"] * 100 for v in stats["visa"]],
                color=STYLE["frame-buffer"][1], label="of which frame-buffer stalls")
        ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    uri = _figure_uri(fig)
    plt.close(fig)
    return uri


def _colour(u: float) -> str:
    """Utilisation 0..1 -> green (idle) to red (saturated), through yellow."""
    u = min(max(u, 0.0), 1.0)
    r = int(round(255 * min(1.0, 2 * u)))
    g = int(round(200 * min(1.0, 2 * (1 - u))))
    return f"#{r:02x}{g:02x}30"


def topology_svg(stats: dict, cfg: dict) -> str:
    """The crossbars and links, each directed link coloured by its
    utilisation (two strokes per cable, one per direction)."""
    n_nodes, n_chan = len(stats["manna"]), len(stats["visa"])
    topo = Topology.build(cfg["system"]["topology"], n_nodes, n_chan,
                          nodes_per_cluster=int(cfg["system"]["nodes_per_cluster"]),
                          grow=bool(cfg["system"]["grow_clusters"]), visa_ports=cfg["system"]["visa_ports"])
    util = {l["name"]: l["utilization"] for l in stats["links"]}
    near = {sw for n in topo.nodes for sw in topo.neighbours(n)}
    cols = [topo.nodes, sorted((s for s in topo.switches if s in near), key=natural_key),
            sorted((s for s in topo.switches if s not in near), key=natural_key), topo.visas]
    cols = [c for c in cols if c]
    gap = 16 if max(len(c) for c in cols) > 40 else 28
    h = max(len(c) for c in cols) * gap + 40
    xs = [60 + i * 220 for i in range(len(cols))]
    pos = {}
    for x, col in zip(xs, cols):
        step = (h - 40) / len(col)
        for j, v in enumerate(col):
            pos[v] = (x, 20 + step * (j + 0.5))
    w = xs[-1] + 100
    out = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" viewBox="0 0 {w} {h}" '
           f'font-family="sans-serif" font-size="10">']
    done = set()
    for name in topo.links():
        a, b = split_link(name)
        if (b, a) in done:
            continue
        done.add((a, b))
        (x1, y1), (x2, y2) = pos[a], pos[b]
        for sgn, (p, q) in ((-1.5, (a, b)), (1.5, (b, a))):
            ln = f"{p}->{q}"
            u = util.get(ln, 0.0)
            out.append(f'<line x1="{x1:.1f}" y1="{y1 + sgn:.1f}" x2="{x2:.1f}" y2="{y2 + sgn:.1f}" '
                       f'stroke="{_colour(u)}" stroke-width="2.5"><title>{html.escape(ln)}: '
                       f'{u:.1%} busy</title></line>')
    for v, (x, y) in pos.items():
        if topo.is_switch(v):
            out.append(f'<rect x="{x - 28}" y="{y - 9}" width="56" height="18" rx="3" fill="#dde4ee" '
                       f'stroke="#345"/><text x="{x}" y="{y + 3.5}" text-anchor="middle">{v}</text>')
        else:
            left = v in topo.nodes
            out.append(f'<circle cx="{x}" cy="{y}" r="5" fill="{"#f3b562" if left else "#6fbf73"}" '
                       f'stroke="#333"/><text x="{x + (-9 if left else 9)}" y="{y + 3.5}" '
                       f'text-anchor="{"end" if left else "start"}">{v}</text>')
    out.append("</svg>")
    return "\n".join(out)


def _legend_svg() -> str:
    stops = "".join(f'<rect x="{i * 12}" y="0" width="12" height="10" fill="{_colour(i / 10)}"/>'
                    for i in range(11))
    return (f'<svg xmlns="http://www.w3.org/2000/svg" width="200" height="24" font-family="sans-serif" '
            f'font-size="9">{stops}<text x="0" y="21">0 %</text><text x="132" y="21" '
            f'text-anchor="end">100 % busy</text></svg>')


def _images(rd: RunDir) -> str:
    f = rd.frames - 1
    names = frame_files(rd.cfg)
    chans, comps = names[:len(rd.stats["visa"])], names[len(rd.stats["visa"]):]

    def img(name, alt):
        return (f'<figure><img alt="{html.escape(alt)}" src="{_png_uri(rd.image(f, name))}">'
                f'<figcaption>{html.escape(alt)}</figcaption></figure>')
    # the channels side by side (a stereo pair: left, right), each half the row; the
    # anaglyph or panorama below, on its own row
    row = "".join(img(n, f"{n}, frame {f}") for n in chans)
    comp = "".join(img(n, f"{n}, frame {f}") for n in comps)
    return f'<div class="row pair">{row}</div>' + (f'<div class="row">{comp}</div>' if comp else "")


def _table(rows) -> str:
    return "<table>" + "".join("<tr>" + "".join(f"<td>{html.escape(str(c))}</td>" for c in r) + "</tr>"
                               for r in rows) + "</table>"


def build_html(rd: RunDir) -> str:
    st, cfg = rd.stats, rd.cfg
    vt = sum(st["virtual_time_s"])
    idle = st["bottleneck"] == "none"     # nothing rendered: no rate, no resource busy
    summary = [("frames", st["frames"]), ("virtual time", f"{vt * 1e3:.3f} ms"),
               ("polygons/s", "- (nothing rendered)" if idle else f"{st.get('polygons_per_s', 0) / 1e3:.1f} K"),
               ("parameter sets", st.get("parameter_sets", "")),
               ("bottleneck", st["bottleneck"]),
               ("utilisation", "- (nothing rendered: no resource did work)" if idle else
                "  ".join(f"{k} {v:.1%}" for k, v in st["utilization"].items() if v is not None))]
    if "frames_per_s" in st:
        summary.insert(2, ("frames/s", "- (nothing rendered)" if idle else f"{st['frames_per_s']:.1f}  (virtual)"))
    gain = measure_gain(rd)
    load_rows, load_why = manna_load(rd)
    changed = changed_keys(cfg)
    if "processes" in st:
        summary.append(("processes", st["processes"]))
    pv = st.get("provenance")
    if isinstance(pv, dict):        # schema 1 (stats.PROVENANCE_KEYS)
        commit = pv.get("commit")
        summary += [("mannavisa", pv.get("mannavisa", "")
                     + (f" (commit {commit[:12]}{', modified' if pv.get('modified') else ''})" if commit else "")),
                    ("config file", pv.get("config_file") or "(none: every key at its default)"),
                    ("overrides", " ".join(f"--set {o}" for o in pv.get("overrides", [])) or "(none)")]
    chart = _frame_chart(st)
    frame_part = (f'<img alt="virtual time per frame, by resource" src="{chart}">'
                  '<p class="note">The time of each frame split by what the VISA that finished last was '
                  'doing: rendering, stalled on the frame-buffer banks, or waiting for a batch still being '
                  'computed by MANNA or still on the links.  ' + html.escape(SPLIT_VS_UTILISATION) + '</p>'
                  if chart else '<p class="note">This run\'s stats.json has no time_by_resource_s.</p>')
    res_rows = ([("MANNA node", f"manna{m['node']}", f"{m['busy']:.1%}") for m in st["manna"]]
                + [("link", l["name"], f"{l['utilization']:.1%}") for l in st["links"]]
                + [("VISA", v["channel"], f"{v['busy']:.1%} (frame-buffer stalls {v['fb_stall']:.1%})")
                   for v in st["visa"]])
    link_table = links_table(st)
    load_table = _table([("node", "faces", "busy", "of which reflectance maps")]
                        + [(f"manna{x['node']}", f"{x['faces']:,}", f"{x['busy']:.1%}", f"{x['rm']:.1%}")
                           for x in load_rows])
    changed_table = (_table([("key", "value", "default")] + [(k, _short(v), _short(d)) for k, v, d in changed])
                     if changed else '<p class="note">Every key is at its default.</p>')
    title = f"mannavisa run: {rd.dir.name}"
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{html.escape(title)}</title>
<style>
body {{ font-family: sans-serif; margin: 1.5em; color: #222; max-width: 1400px; }}
h2 {{ border-bottom: 1px solid #ccc; margin-top: 1.6em; }}
.bottleneck {{ font-size: 1.15em; background: #fff4e0; padding: 0.6em; border-left: 4px solid #e90; }}
.row {{ display: flex; gap: 8px; flex-wrap: wrap; margin-bottom: 8px; }}
.pair {{ flex-wrap: nowrap; }} .pair figure {{ flex: 1 1 0; min-width: 0; }}
figure {{ margin: 0; }} figure img {{ max-width: 640px; width: 100%; display: block; }}
table {{ border-collapse: collapse; font-size: 0.9em; }} td {{ padding: 1px 10px 1px 0; }}
pre {{ background: #f6f6f6; padding: 0.6em; font-size: 0.85em; }}
.note {{ font-size: 0.85em; color: #555; }}
</style></head><body>
<h1>{html.escape(title)}</h1>
<p class="bottleneck" id="bottleneck">{html.escape(bottleneck_sentence(st, cfg) + gain_sentence(gain))}</p>
{_table(summary)}
<h2>Images (frame {rd.frames - 1})</h2>
{_images(rd)}
<h2>Virtual time per frame, by resource</h2>
{frame_part}
<h2>Utilisation of every resource</h2>
<img alt="utilisation of every resource" src="{_utilisation_chart(st)}">
{link_table}
<details><summary>every resource as a table</summary>{_table(res_rows)}</details>
<h2>MANNA load per node</h2>
<p id="manna-load">{html.escape(load_why)}</p>
{load_table}
<h2>Topology</h2>
<p class="note">MANNA nodes (left), crossbars, VISA renderers (right); each cable is two directed links,
coloured by the share of the virtual time it was busy (hover for the figure).</p>
{_legend_svg()}
<div>{topology_svg(st, cfg)}</div>
<h2>Config</h2>
<h3>Keys that differ from the defaults</h3>
{changed_table}
<h3>The whole config (config.toml)</h3>
<pre>{html.escape(rd.config_text)}</pre>
</body></html>
"""


def write_report(path) -> Path:
    rd = RunDir(path)
    out = rd.dir / "report.html"
    write_text(out, build_html(rd))
    return out
