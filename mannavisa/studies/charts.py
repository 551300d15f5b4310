"""The studies' charts (matplotlib, imported when a chart is drawn): the
bandwidth sweep's throughput chart, the accuracy study's Pareto and
envelope charts and the paper's Figure 7.  Each is written atomically."""
from __future__ import annotations

import math
import textwrap
from pathlib import Path

try:
    import tomllib
except ModuleNotFoundError:  # Python < 3.11
    import tomli as tomllib

from visa import paramset


from ..output import atomic_write
from .paper import PAPER_LINK_BANDWIDTH, PAPER_POLYGONS_PER_S, PAPER_VISA_MAX, fmt_rate

def _typed(text: str):
    """The value a --set text stands for (number, bool, ...), else the text."""
    try:
        doc = tomllib.loads(f"v = {text}\n")
        return doc["v"]
    except Exception:
        return text


# --- chart -------------------------------------------------------------------

AXES = {   # key -> (axis label, scale factor for display, unit of the scaled value)
    "system.link_bandwidth": ("MANNA \u2192 VISA link bandwidth per direction", 1e-6, "MB/s"),
    "system.manna_nodes": ("MANNA nodes", 1.0, ""),
    "system.channels": ("VISA channels (each on its own link)", 1.0, ""),
    "scene.polygon_pixels": ("mean polygon size", 1.0, "pixels"),
    "visa.paramset_layout": ("parameter set size on the link", 1.0, "bytes"),
    "system.rm_every_frame": ("reflectance map recomputed every frame", 1.0, ""),
    "system.topology": ("crossbar topology", 1.0, ""),
    "system.batch_size": ("parameter sets per message", 1.0, ""),
    "system.batch_timeout": ("partial-batch timeout", 1e6, "\u00b5s"),
    "system.link_latency": ("link latency per hop", 1e6, "\u00b5s"),
    "visa.t_fb_write": ("image-bus write displacement", 1e9, "ns"),
    "visa.t_pixel": ("pipeline clock per pixel", 1e9, "ns"),
    "visa.t_triangle": ("parameter-set load per triangle", 1e9, "ns"),
    "manna.clock_hz": ("MANNA CPU clock", 1e-6, "MHz"),
    "camera.fov_y": ("vertical field of view", 1.0, "\u00b0"),
    "system.setup": ("setup (MANNA nodes or a dedicated processor per VISA)", 1.0, ""),
    "system.decomposition": ("image decomposition over the VISA", 1.0, ""),
}
#: bottleneck -> (marker, colour); the legend names the ones a chart uses,
#: in this order ("setup": a dedicated setup processor in front of each
#: VISA, "compositing": the depth compositing links)
STYLE = {"link": ("o", "tab:blue"), "visa": ("s", "tab:green"), "manna": ("^", "tab:orange"),
         "frame-buffer": ("D", "tab:purple"), "setup": ("v", "teal"),
         "compositing": ("P", "yellow"), "none": ("X", "0.5")}


def axis_label(key: str) -> str:
    label, _, unit = AXES.get(key, (key, 1.0, ""))
    return f"{label} ({unit})" if unit else label


def fmt_value(key: str, text: str) -> str:
    """A swept value as a reader reads it: 50e6 -> '50 MB/s', 1e-6 -> '1 \u00b5s'."""
    v = _typed(text)
    label, scale, unit = AXES.get(key, (key, 1.0, ""))
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return str(v)
    return f"{float(v) * scale:g}" + (f" {unit}" if unit else "")


def _describe_base(cfg: dict, config, swept) -> str:
    """The fixed part of the sweep's config, one line: what is swept is
    left out (its base value does not hold for the points)."""
    s, d, sc = cfg["system"], cfg["display"], cfg["scene"]
    name = Path(config).name if config else "defaults"
    mesh = Path(sc["mesh"]).name
    parts = [
        (("system.manna_nodes",), f"{s['manna_nodes']} MANNA nodes"),
        (("system.channels", "system.output"), f"{s['channels']} VISA ({s['output']})"),
        (("display.width", "display.height"), f"{d['width']}\u00d7{d['height']}"),
        (("scene.mesh",), mesh),
        (("scene.polygon_pixels", "scene.mesh"),
         f"{sc['polygon_pixels']:g} px/polygon" if sc["mesh"] in ("sphere", "torus", "spheres") else ""),
        (("system.link_bandwidth",), f"{s['link_bandwidth'] / 1e6:g} MB/s links"),
        (("visa.shading",), cfg["visa"]["shading"]),
    ]
    kept = [t for keys, t in parts if t and not set(keys) & set(swept)]
    return f"{name}: " + ", ".join(kept)


def _values(rows: list[dict], key: str) -> list[str]:
    """The key's values in the rows, each once, in the rows' order."""
    out = []
    for r in rows:
        if key in r and r[key] not in out:
            out.append(r[key])
    return out


def chart_keys(keys: list[str], rows: list[dict]) -> list[str]:
    """The sweep keys in the chart's order: [x key] or [x key, series key].

    When exactly one of two keys has a numeric axis (every value a number,
    or visa.paramset_layout's bytes: _x_positions) and the other has not
    (text or true/false values, e.g. system.setup = manna, dedicated), the
    numeric key is the x axis and the other names the series (one curve
    per architecture), whatever order the sweep gave them in.  Otherwise
    (one key, two numeric keys, two non-numeric keys) the sweep's order:
    x = the first key, one series per value of the second."""
    keys = list(keys)
    if len(keys) != 2:
        return keys
    numeric = [_x_positions(k, _values(rows, k))[1] if _values(rows, k) else False for k in keys]
    if numeric == [False, True]:
        return keys[::-1]
    return keys


def series_of(rows: list[dict], keys: list[str]) -> dict:
    """{value of the series key (None for one key): its rows, in order};
    the keys in the chart's order (chart_keys), as plot_sweep draws them."""
    keys = chart_keys(keys, rows)
    out: dict = {}
    for r in rows:
        out.setdefault(r.get(keys[1]) if len(keys) > 1 else None, []).append(r)
    return out


def changes(rows: list[dict], keys: list[str], field: str) -> list[tuple]:
    """Neighbouring points along the x key (failed points left out) whose
    `field` differs, per value of the series key (chart_keys: a numeric
    key is x when the other key is text): (series value, a, b)."""
    out = []
    for sk, rs in series_of(rows, keys).items():
        ok = [r for r in rs if not r.get("error") and r.get(field)]
        out += [(sk, a, b) for a, b in zip(ok, ok[1:]) if a[field] != b[field]]
    return out


def knees(rows: list[dict], keys: list[str]) -> list[tuple]:
    """Every change of bottleneck between neighbouring points."""
    return changes(rows, keys, "bottleneck")


def topology_changes(rows: list[dict], keys: list[str]) -> list[tuple]:
    """Neighbouring points whose run built another topology
    (system.topology = auto: one crossbar while the MANNA nodes and VISA fit
    its 16 ports, then clusters)."""
    return changes(rows, keys, "topology")


def _x_positions(k1: str, vals1: list[str]):
    """(x of each value, numeric axis, log axis, tick labels)."""
    if k1 == "visa.paramset_layout":
        # x = bytes per parameter set (of the layout), names on the ticks
        xpos = {}
        for v in vals1:
            try:
                xpos[v] = float(paramset.record_size(v))
            except KeyError:
                xpos[v] = None
        good = sorted(x for x in xpos.values() if x is not None)
        fail_x = (good[-1] + 16.0) if good else 0.0
        for v in vals1:
            if xpos[v] is None:
                xpos[v] = fail_x
                fail_x += 16.0
        ticks = {x: f"{x:g} B\n{v}" for v, x in xpos.items()}
        return xpos, True, False, ticks
    typed = [_typed(v) for v in vals1]
    if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in typed):
        scale = AXES.get(k1, (k1, 1.0, ""))[1]
        xpos = {v: float(t) * scale for v, t in zip(vals1, typed)}
        lo, hi = min(xpos.values()), max(xpos.values())
        logx = k1 == "system.link_bandwidth" or (lo > 0 and hi / lo >= 20)
        return xpos, True, logx, {x: f"{x:g}" for x in xpos.values()}
    xpos = {v: float(i) for i, v in enumerate(vals1)}
    return xpos, False, False, {x: str(v) for v, x in xpos.items()}


def plot_sweep(path, keys: list[str], rows: list[dict], base: dict, config=None) -> None:
    """The sweep's chart: polygons/s (top) and frames/s (bottom) against the
    first key, one line per value of the second; markers name each point's
    bottleneck; the paper's limits are drawn for the channels each point
    has (y is the total over them); knees and topology changes marked.
    With one numeric and one text key (e.g. system.setup = manna, dedicated
    and the link bandwidth) the numeric key is x and each text value is a
    line, whatever order the keys were given in (chart_keys)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D
    from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

    keys = chart_keys(keys, rows)
    k1 = keys[0]
    vals1 = _values(rows, k1)
    xpos, numeric, logx, ticks = _x_positions(k1, vals1)
    series = series_of(rows, keys)
    nser = len(series)
    ok_rows = [r for r in rows if not r.get("error")]
    nch_all = sorted({int(r["channels"]) for r in ok_rows if r.get("channels")}) or [int(base["system"]["channels"])]

    fig, (ax, axf) = plt.subplots(2, 1, figsize=(10, 8.6), dpi=110, sharex=True,
                                  gridspec_kw={"height_ratios": [3, 1.25], "hspace": 0.08})
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    ymin_data = min((r["polygons_per_s"] for r in ok_rows), default=1e5) or 1e5
    fail_y = ymin_data * 0.6          # log y: failed points sit below the data
    used_res, any_fail = set(), False
    dxs = {}
    for si, (sk, rs0) in enumerate(series.items()):
        # categories: dodge the series sideways so equal values stay visible
        dx = (si - (nser - 1) / 2) * 0.06 if not numeric else 0.0
        dxs[sk] = dx
        X = lambda r, dx=dx: xpos[r[k1]] + dx  # noqa: E731
        rs = sorted(rs0, key=X)
        col = "0.25" if sk is None else colours[(si + 4) % len(colours)]
        good = [r for r in rs if not r.get("error")]
        lab = None if sk is None else fmt_value(keys[1], sk)
        if good:
            ax.plot([X(r) for r in good], [r["polygons_per_s"] for r in good], "-", color=col,
                    lw=1.8, zorder=2, label=lab)
            fps = [(X(r), r["frames_per_s"]) for r in good if r.get("frames_per_s")]
            if fps:
                axf.plot(*zip(*fps), "-", color=col, lw=1.5, zorder=2)
            lb = [(X(r), r["link_bound_polygons_per_s"]) for r in rs if r.get("link_bound_polygons_per_s")]
            if lb and (si == 0 or len(keys) > 1):
                ax.plot(*zip(*lb), ":", color=col if sk is not None else "tab:blue", lw=1.2, zorder=1)
        for r in good:
            m, c = STYLE.get(r["bottleneck"], ("o", "k"))
            used_res.add(r["bottleneck"])
            for a, y in ((ax, r["polygons_per_s"]), (axf, r.get("frames_per_s"))):
                if y:
                    a.scatter([X(r)], [y], marker=m, s=70 if a is ax else 40, color=c,
                              edgecolor="k", linewidth=0.6, zorder=4)
            if nser == 1:
                ax.annotate(fmt_rate(float(f"{r['polygons_per_s']:.3g}")), (X(r), r["polygons_per_s"]),
                            textcoords="offset points", xytext=(0, -15), ha="center", fontsize=7.5,
                            color="0.2", zorder=5)
                if r.get("frames_per_s"):
                    axf.annotate(f"{float(format(r['frames_per_s'], '.3g')):g}", (X(r), r["frames_per_s"]),
                                 textcoords="offset points", xytext=(0, 7), ha="center", fontsize=7,
                                 color="0.2", zorder=5)
        for r in rs:
            if r.get("error"):
                any_fail = True
                ax.scatter([X(r)], [fail_y], marker="x", s=90, color="red", zorder=5, linewidth=2.2)
                ax.annotate("failed", (X(r), fail_y), textcoords="offset points",
                            xytext=(0, 8), ha="center", color="red", fontsize=8)

    def between(a, b, sk):
        xa, xb = xpos[a[k1]] + dxs[sk], xpos[b[k1]] + dxs[sk]
        return math.sqrt(xa * xb) if logx and xa > 0 and xb > 0 else (xa + xb) / 2, xa, xb

    # knees: every change of bottleneck between neighbours, in each series
    for sk, a, b in knees(rows, keys):
        xm, xa, xb = between(a, b, sk)
        if nser == 1:
            ax.axvspan(xa, xb, color=STYLE.get(b["bottleneck"], ("", "0.5"))[1], alpha=0.08, zorder=0)
        ax.annotate(f"knee: {a['bottleneck']} \u2192 {b['bottleneck']}",
                    (xm, math.sqrt(a["polygons_per_s"] * b["polygons_per_s"])), textcoords="offset points",
                    xytext=(0, 16), ha="center", fontsize=8, color="0.2", zorder=6,
                    bbox=dict(boxstyle="round,pad=0.2", fc="white", ec="0.7", alpha=0.85))
    # the automatic topology switch (system.topology = auto)
    topo_marked = False
    for sk, a, b in topology_changes(rows, keys):
        xm = between(a, b, sk)[0]
        for axx in (ax, axf):
            axx.axvline(xm, color="tab:red", ls=(0, (4, 3)), lw=1.1, zorder=1)
        if not topo_marked:
            ax.annotate(f"network: {a['topology']} \u2192 {b['topology']}", (xm, 0.78),
                        xycoords=("data", "axes fraction"), textcoords="offset points", xytext=(-3, 0),
                        fontsize=8, color="tab:red", ha="right", va="center", rotation=90,
                        bbox=dict(boxstyle="square,pad=0.1", fc="white", ec="none", alpha=0.8))
        topo_marked = True

    # the paper's figures, for the channels each point has (y: their total)
    refs = []
    if len(nch_all) == 1:
        n = nch_all[0]
        times = "" if n == 1 else f" \u00d7 {n} VISA = {fmt_rate(PAPER_VISA_MAX * n)}"
        ax.axhline(PAPER_VISA_MAX * n, color="tab:green", ls="--", lw=1.2, zorder=1)
        refs.append(Line2D([], [], color="tab:green", ls="--",
                           label=f"paper: VISA maximum 2.4 M polygons/s per VISA{times} (15-pixel polygons)"))
    else:
        drawn = set()
        for sk, rs in series.items():
            pts = tuple(sorted((xpos[r[k1]] + dxs[sk], int(r["channels"])) for r in rs
                               if not r.get("error") and r.get("channels")))
            if not pts or pts in drawn:
                continue
            drawn.add(pts)
            ax.plot([x for x, _ in pts], [PAPER_VISA_MAX * n for _, n in pts], "--", color="tab:green",
                    lw=1.2, zorder=1, drawstyle="steps-mid")
            x_end, n_end = pts[-1]
            ax.annotate(f"{fmt_rate(PAPER_VISA_MAX * n_end)} ({n_end} VISA)", (x_end, PAPER_VISA_MAX * n_end),
                        textcoords="offset points", xytext=(-2, 3), ha="right", va="bottom", fontsize=7.5,
                        color="tab:green")
            if k1 == "system.link_bandwidth":    # the paper's 520 K per link, for this line's links
                n50 = [n for x, n in pts if abs(x - PAPER_LINK_BANDWIDTH * AXES[k1][1]) < 1e-9]
                if n50:
                    ax.scatter([PAPER_LINK_BANDWIDTH * AXES[k1][1] + dxs[sk]], [PAPER_POLYGONS_PER_S * n50[0]],
                               marker="*", s=380, color="gold", edgecolor="k", linewidth=0.6, alpha=0.7,
                               zorder=3)
        refs.append(Line2D([], [], color="tab:green", ls="--",
                           label="paper: VISA maximum 2.4 M polygons/s \u00d7 the point's VISA count"))
        if k1 == "system.link_bandwidth":
            refs.append(Line2D([], [], marker="*", color="gold", markeredgecolor="k", ls="", markersize=14,
                               label="paper: 520 K polygons/s per 50 MB/s link (one VISA) \u00d7 the links"))
    n0 = nch_all[0] if len(nch_all) == 1 else None
    per = "" if n0 == 1 else (f" \u00d7 {n0} links = {fmt_rate(PAPER_POLYGONS_PER_S * n0)}" if n0
                             else " \u00d7 the point's links")
    if k1 == "system.link_bandwidth" and n0:
        ax.scatter([PAPER_LINK_BANDWIDTH * AXES[k1][1]], [PAPER_POLYGONS_PER_S * n0], marker="*", s=380,
                   color="gold", edgecolor="k", linewidth=0.6, alpha=0.7, zorder=3)
        refs.append(Line2D([], [], marker="*", color="gold", markeredgecolor="k", ls="", markersize=14,
                           label=f"paper: 520 K polygons/s per 50 MB/s link (one VISA){per}"))
    elif n0:
        ax.axhline(PAPER_POLYGONS_PER_S * n0, color="goldenrod", ls="-.", lw=1.2, zorder=1)
        refs.append(Line2D([], [], color="goldenrod", ls="-.",
                           label=f"paper: 520 K polygons/s per 50 MB/s link (one VISA){per}"))
    rb = paramset.record_size(base["visa"]["paramset_layout"])
    rbs = f"{rb}-byte parameter set" if k1 != "visa.paramset_layout" else "the layout's parameter set"
    refs.append(Line2D([], [], color="tab:blue", ls=":",
                       label=f"link bound: channels \u00d7 link bandwidth / {rbs}"))
    if topo_marked:
        refs.append(Line2D([], [], color="tab:red", ls=(0, (4, 3)),
                           label="network: topology auto leaves the one crossbar (nodes + VISA > 16 ports)"))
    res_handles = [Line2D([], [], marker=STYLE[k][0], color=STYLE[k][1], markeredgecolor="k", ls="",
                          markersize=8, label=f"bottleneck: {k}") for k in STYLE if k in used_res]
    if any_fail:
        res_handles.append(Line2D([], [], marker="x", color="red", ls="", markersize=9,
                                  markeredgewidth=2, label="point failed (see results.csv)"))

    if logx:
        ax.set_xscale("log")
    for a in (ax, axf):
        a.set_yscale("log")    # the data and the limit lines both stay readable
        a.yaxis.set_major_locator(LogLocator(base=10, subs=(1.0, 2.0, 5.0)))
        a.yaxis.set_minor_formatter(NullFormatter())
        a.grid(True, which="major", alpha=0.3)
    ax.margins(y=0.07)
    axf.margins(y=0.18)                     # room for the point labels
    ax.yaxis.set_major_formatter(FuncFormatter(fmt_rate))
    axf.yaxis.set_major_formatter(FuncFormatter(lambda y, _p=None: f"{y:g}"))
    xs = sorted(set(ticks))
    axf.set_xticks(xs)
    axf.set_xticklabels([ticks[x] for x in xs])
    axf.minorticks_off() if logx else None
    if not numeric:
        axf.set_xlim(-0.5, len(xpos) - 0.5)
    axf.set_xlabel(axis_label(k1))
    chans = (f"total over the {nch_all[0]} VISA channels" if len(nch_all) == 1 and nch_all[0] > 1
             else "total over each point's channels" if len(nch_all) > 1 else "one VISA")
    ax.set_ylabel(f"polygons/s into VISA ({chans})")
    axf.set_ylabel("frames/s")
    ax.set_title(f"MANNA + VISA throughput vs {AXES.get(k1, (k1,))[0]}\n"
                 + textwrap.fill(_describe_base(base, config, keys), 110), fontsize=10)
    # legends below the plots, where they cover no point
    handles = res_handles + refs
    ser_handles, ser_labels = ax.get_legend_handles_labels()
    h_in = fig.get_size_inches()[1]
    row = 0.19 / h_in                       # one legend line at 7.5 pt, as a fraction of the figure
    n_rows = (len(handles) + 1) // 2
    ser_rows = 0 if not ser_handles else 2 + (len(ser_labels) - 1) // 6
    bottom = 0.55 / h_in + row * (n_rows + ser_rows) + 0.02
    fig.subplots_adjust(left=0.1, right=0.97, top=0.91, bottom=bottom)
    fig.legend(handles=handles, loc="lower left", ncol=2, fontsize=7.5, frameon=False,
               bbox_to_anchor=(0.01, 0.005), columnspacing=1.0, handletextpad=0.5)
    if ser_handles:
        fig.legend(ser_handles, ser_labels, loc="lower left", ncol=min(len(ser_labels), 6), fontsize=8,
                   title=axis_label(keys[1]), title_fontsize=8, frameon=False,
                   bbox_to_anchor=(0.03, 0.005 + row * n_rows))
    atomic_write(Path(path), lambda f: fig.savefig(f, format="png"))
    plt.close(fig)


# --- the accuracy study ------------------------------------------------------

METHOD_STYLE = {"reflectance-map": ("tab:blue", "o"), "gouraud": ("tab:gray", "s"),
                "dirty-phong": ("tab:orange", "D"), "fast-phong": ("tab:green", "^"),
                "polar-angle": ("tab:purple", "v"), "phong": ("black", "*"),
                "screen-door": ("tab:red", "X"), "texture": ("tab:brown", "P"),
                "bump": ("tab:olive", "h")}


def chart_pareto(rows: list[dict], path: Path, viewers=("local", "infinite")):
    """PSNR against modeled hardware cost and against emulator wall time,
    one row of two panels per viewer; the Pareto front is drawn as a step
    line through ringed points; exact phong sits on the top edge."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker  # noqa: F401
    fig, axes = plt.subplots(len(viewers), 2, figsize=(11, 4.2 * len(viewers)), squeeze=False)
    for vi, viewer in enumerate(viewers):
        sel = [r for r in rows if r["viewer"] == viewer]
        fin = [r["psnr_db"] for r in sel if math.isfinite(r["psnr_db"])]
        top = (max(fin) if fin else 40.0) + 6.0
        for ci, (key, col, label) in enumerate((("hw_ops_per_frame", "pareto_hw", "modeled hardware cost (operations / frame)"),
                                                 ("wall_s_per_frame", "pareto_wall", "emulator wall time (s / frame)"))):
            ax = axes[vi, ci]

            def yv(r):
                return r["psnr_db"] if math.isfinite(r["psnr_db"]) else top
            for meth, (colr, mk) in METHOD_STYLE.items():
                pts = [(r[key], yv(r)) for r in sel if r["method"] == meth]
                if pts:
                    xs, ys = zip(*pts)
                    ax.scatter(xs, ys, c=colr, marker=mk, s=60 if meth == "phong" else 30, zorder=3)
            ring = [(r[key], yv(r)) for r in sel if r.get(col)]
            if ring:
                xs, ys = zip(*ring)
                ax.scatter(xs, ys, s=150, facecolors="none", edgecolors="red", linewidths=1.2, zorder=4)
            for r in sel:
                lab = r["knob"].replace("rm_size=", "").replace(" atan_bits=", "/").replace("budget=", "")
                if r["method"] == "screen-door":
                    ax.annotate(r["knob"].split(" ")[0] + " vs blended", (r[key], yv(r)), fontsize=6,
                                xytext=(3, -8), textcoords="offset points")
                if r["method"] in ("reflectance-map", "dirty-phong", "texture", "bump"):
                    ax.annotate(lab, (r[key], yv(r)), fontsize=6, xytext=(3, 3), textcoords="offset points")
            front = sorted((r[key], r["psnr_db"] if math.isfinite(r["psnr_db"]) else top)
                           for r in sel if r.get(col))
            if front:
                xs, ys = zip(*front)
                ax.step(xs, ys, where="post", color="red", lw=0.8, alpha=0.6, zorder=2)
            ax.axhline(top, color="k", lw=0.5, ls=":")
            ax.set_xscale("log")
            ax.xaxis.set_major_locator(matplotlib.ticker.LogLocator(base=10, subs=(1.0, 2.0, 5.0)))
            ax.xaxis.set_major_formatter(matplotlib.ticker.LogFormatterSciNotation(labelOnlyBase=False))
            ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
            ax.set_xlabel(label)
            ax.set_ylabel("PSNR vs phong (dB; screen door: vs blended phong)")
            ax.set_title(f"viewer {'local (per-pixel V)' if viewer == 'local' else 'at infinity'}; "
                         f"phong = reference, drawn at the top", fontsize=9)
            ax.grid(True, which="both", alpha=0.3)
    handles = [plt.Line2D([], [], color=c, marker=m, ls="", label=k) for k, (c, m) in METHOD_STYLE.items()]
    handles.append(plt.Line2D([], [], color="red", marker="o", mfc="none", ls="-", lw=0.8, label="Pareto front"))
    fig.legend(handles=handles, loc="lower center", ncol=7, fontsize=8)
    fig.subplots_adjust(left=0.07, right=0.98, top=0.95, bottom=0.1 if len(viewers) == 2 else 0.18,
                        hspace=0.32, wspace=0.18)
    atomic_write(path, lambda f: fig.savefig(f, format="png", dpi=90))
    plt.close(fig)



def chart_figure7(res: list[dict], path: Path, flip: bool):
    """Figure 7: exact local-viewer Phong (top) and RM-based Phong (bottom)
    per visual angle, the measured highlight displacement under each."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(2, len(res), figsize=(3.0 * len(res), 6.6), squeeze=False)
    for i, r in enumerate(res):
        for j, (img, title) in enumerate(((r["ref_image"], "exact Phong (local viewer)"),
                                          (r["test_image"], "RM-based Phong"))):
            ax = axes[j, i]
            ax.imshow(img, interpolation="nearest")
            ax.set_xticks([])
            ax.set_yticks([])
            hc = r["highlight_ref"] if j == 0 else r["highlight_test"]
            if hc is not None:
                ax.plot(hc[0] - 0.5, hc[1] - 0.5, "+", color="cyan", ms=8)
            ax.set_title(f"{chr(ord('a') + i + 3 * j)}) {title}, {r['angle_deg']:g} deg", fontsize=8)
        axes[1, i].set_xlabel(f"highlight displacement {r['displacement_px']:.1f} px\n"
                              f"PSNR {r['psnr_db']:.1f} dB" + (f", FLIP {r['flip']:.3f}" if flip else ""),
                              fontsize=9)
    fig.suptitle("Figure 7 (reproduced): exact vs RM-based Phong, unit sphere", fontsize=10)
    fig.subplots_adjust(left=0.02, right=0.98, top=0.91, bottom=0.09, hspace=0.16, wspace=0.05)
    atomic_write(path, lambda f: fig.savefig(f, format="png", dpi=80))
    plt.close(fig)


def chart_envelope(rows: list[dict], path: Path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.6))
    for ax, sweep, xl in zip(axes, ("polygon_pixels", "shininess", "visual_angle"),
                             ("mean polygon area (pixels)", "shininess n", "visual angle (deg)")):
        sel = [r for r in rows if r["sweep"] == sweep]
        keys = sorted({(r["method"], r.get("knob", "")) for r in sel})
        yk = "peak_deficit" if sweep == "shininess" else "psnr_db"
        for ki, (m, kn) in enumerate(keys):
            rr = sorted((r for r in sel if r["method"] == m and r.get("knob", "") == kn), key=lambda r: r["x"])
            colr, mk = METHOD_STYLE.get(m, ("k", "x"))
            if sweep == "shininess":
                colr = ("tab:red", "tab:blue", "tab:green", "tab:purple")[ki % 4]
                ax.plot([r["x"] for r in rr], [r["bound"] for r in rr], ls="--", color=colr, lw=0.8)
            ax.plot([r["x"] for r in rr], [r[yk] for r in rr], marker=mk, color=colr,
                    label=f"{m if sweep != 'shininess' else 'RM'} {kn}".strip())
        ax.set_xscale("log" if sweep != "visual_angle" else "linear")
        ax.set_xlabel(xl)
        ax.set_ylabel("peak lightness lost (dashed: bound)" if sweep == "shininess" else "PSNR vs phong (dB)")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7)
    axes[2].set_title("RM vs local-viewer phong", fontsize=9)
    axes[0].set_title("viewer at infinity", fontsize=9)
    axes[1].set_title("RM highlight peak vs phong (kd = ks = 0.4), viewer at infinity", fontsize=9)
    fig.tight_layout()
    atomic_write(path, lambda f: fig.savefig(f, format="png", dpi=80))
    plt.close(fig)


# --- the sensitivity study ----------------------------------------------------

def _fmt_figure(v, unit):
    if unit == "x":
        return f"{v:.3g}"
    return fmt_rate(float(f"{v:.3g}"))


def chart_tornado(path, label: str, unit: str, baseline: float, tornado: list[dict], band, ref=None,
                  subtitle: str = "", fmt_const=lambda key, v: f"{v:g}"):
    """One bar per assumed constant, from the figure at its range's low end
    to the figure at its high end (the other constants at their defaults),
    largest swing on top; the baseline, the band over every point and a
    reference (ref: (value, legend text), e.g. the paper's figure) as
    vertical lines.  fmt_const(key, value): a constant's value as the bar
    labels show it."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import FuncFormatter

    rows = list(reversed(tornado))
    fig, ax = plt.subplots(figsize=(10, 0.42 * len(rows) + 2.4), dpi=100)
    for i, r in enumerate(rows):
        flo = baseline if r["figure_lo"] is None else r["figure_lo"]
        fhi = baseline if r["figure_hi"] is None else r["figure_hi"]
        for f, col in ((flo, "tab:blue"), (fhi, "tab:red")):
            ax.barh(i, f - baseline, left=baseline, color=col, alpha=0.75, height=0.6)
        left, right = sorted(((flo, r["lo"]), (fhi, r["hi"])), key=lambda t: t[0])
        ax.annotate(fmt_const(r["key"], left[1]), (min(left[0], baseline), i), xytext=(-4, 0),
                    textcoords="offset points", ha="right", va="center", fontsize=7)
        ax.annotate(fmt_const(r["key"], right[1]), (max(right[0], baseline), i), xytext=(4, 0),
                    textcoords="offset points", ha="left", va="center", fontsize=7)
    ax.set_yticks(range(len(rows)))
    ax.set_yticklabels([f"{r['key']} ({fmt_const(r['key'], r['value'])})" for r in rows], fontsize=8)
    ax.axvline(baseline, color="k", lw=1.0, label=f"baseline {_fmt_figure(baseline, unit)}")
    lo, hi = band
    if lo is not None:
        ax.axvspan(lo, hi, color="0.85", zorder=0,
                   label=f"band over every point {_fmt_figure(lo, unit)} .. {_fmt_figure(hi, unit)}")
    mark = None if ref is None else ref[0]
    if ref is not None:
        ax.axvline(mark, color="goldenrod", ls="--", lw=1.4, label=f"{ref[1]} {_fmt_figure(mark, unit)}")
    from matplotlib.patches import Patch
    handles, _ = ax.get_legend_handles_labels()
    handles += [Patch(color="tab:blue", alpha=0.75, label="the constant at the low end of its range"),
                Patch(color="tab:red", alpha=0.75, label="the constant at the high end")]
    ax.xaxis.set_major_formatter(FuncFormatter(lambda y, _p: _fmt_figure(y, unit)))
    xs = [baseline] + [x for x in (lo, hi, mark) if x is not None]
    xs += [r[k] for r in rows for k in ("figure_lo", "figure_hi") if r[k] is not None]
    span = (max(xs) - min(xs)) or abs(baseline) or 1.0
    ax.set_xlim(min(xs) - 0.22 * span, max(xs) + 0.22 * span)
    ax.set_xlabel(label if unit in label else f"{label} ({unit})")
    ax.set_title(f"sensitivity: {label}\n{subtitle}", fontsize=10)
    ax.grid(True, axis="x", alpha=0.3)
    ax.legend(handles=handles, loc="lower right", fontsize=7, framealpha=0.9)
    fig.tight_layout()
    atomic_write(path, lambda f: fig.savefig(f, format="png"))
    plt.close(fig)
