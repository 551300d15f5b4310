"""The studies' charts (matplotlib, imported when a chart is drawn): the
bandwidth sweep's throughput chart, the accuracy study's Pareto and
envelope charts and the paper's Figure 7.  Each is written atomically."""
from __future__ import annotations

import math
from pathlib import Path

try:
    import tomllib
except ModuleNotFoundError:  # Python < 3.11
    import tomli as tomllib

from visa import paramset


from ..output import atomic_write
from .paper import PAPER_LINK_BANDWIDTH, PAPER_POLYGONS_PER_S, PAPER_VISA_MAX, fmt_rate

RESOURCES = ("link", "visa", "manna", "frame-buffer")


def _typed(text: str):
    """The value a --set text stands for (number, bool, ...), else the text."""
    try:
        doc = tomllib.loads(f"v = {text}\n")
        return doc["v"]
    except Exception:
        return text


# --- chart -------------------------------------------------------------------

AXES = {   # key -> (axis label, scale factor for display)
    "system.link_bandwidth": ("MANNA \u2192 VISA link bandwidth per direction (MB/s)", 1e-6),
    "system.manna_nodes": ("MANNA nodes", 1.0),
    "system.channels": ("VISA channels (each on its own link)", 1.0),
    "scene.polygon_pixels": ("mean polygon size (pixels)", 1.0),
    "visa.paramset_layout": ("parameter set size on the link (bytes)", 1.0),
    "system.rm_every_frame": ("reflectance map recomputed every frame", 1.0),
    "system.topology": ("crossbar topology", 1.0),
    "system.batch_size": ("parameter sets per message", 1.0),
    "system.link_latency": ("link latency per hop (\u00b5s)", 1e6),
    "visa.t_fb_write": ("image-bus write displacement (ns)", 1e9),
    "visa.t_pixel": ("pipeline clock per pixel (ns)", 1e9),
}
STYLE = {"link": ("o", "tab:blue"), "visa": ("s", "tab:green"), "manna": ("^", "tab:orange"),
         "frame-buffer": ("D", "tab:purple")}


def _describe_base(cfg: dict, config) -> str:
    s, d = cfg["system"], cfg["display"]
    name = Path(config).name if config else "defaults"
    return (f"{name}: {s['manna_nodes']} MANNA nodes, {s['channels']} VISA ({s['output']}), "
            f"{d['width']}\u00d7{d['height']}, {cfg['scene']['mesh']} "
            f"{cfg['scene']['polygon_pixels']:g} px/polygon, {s['link_bandwidth'] / 1e6:g} MB/s")


def plot_sweep(path, keys: list[str], rows: list[dict], base: dict, config=None) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D
    from matplotlib.ticker import FuncFormatter

    k1 = keys[0]
    label, scale = AXES.get(k1, (k1, 1.0))
    vals1 = []
    for r in rows:
        if r[k1] not in vals1:
            vals1.append(r[k1])
    layout_x = k1 == "visa.paramset_layout"
    typed = [_typed(v) for v in vals1]
    numeric = (not layout_x and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in typed))
    if layout_x:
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
        numeric = True
        scale = 1.0
    elif numeric:
        xpos = {v: float(t) * scale for v, t in zip(vals1, typed)}
    else:
        xpos = {v: float(i) for i, v in enumerate(vals1)}
    logx = numeric and (k1 == "system.link_bandwidth" or (
        min(xpos.values()) > 0 and max(xpos.values()) / min(xpos.values()) >= 20))

    series = {}
    for r in rows:
        sk = r[keys[1]] if len(keys) > 1 else None
        series.setdefault(sk, []).append(r)

    fig, ax = plt.subplots(figsize=(10, 6.4), dpi=110)
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    ok_y = [r["polygons_per_s"] for r in rows if not r.get("error")]
    ymin_data = min(ok_y) if ok_y else 1e5
    fail_y = ymin_data * 0.6          # log y: failed points sit below the data
    used_res = set()
    any_fail = False
    nser = len(series)
    for si, (sk, rs0) in enumerate(series.items()):
        # categories: dodge the series sideways so equal values stay visible
        dx = (si - (nser - 1) / 2) * 0.06 if not numeric else 0.0
        X = lambda r: xpos[r[k1]] + dx  # noqa: E731
        rs = sorted(rs0, key=X)
        col = "0.25" if sk is None else colours[(si + 4) % len(colours)]
        good = [r for r in rs if not r.get("error")]
        if good:
            ax.plot([X(r) for r in good], [r["polygons_per_s"] for r in good], "-", color=col,
                    lw=1.8, zorder=2, label=None if sk is None else str(sk))
            lb = [(X(r), r["link_bound_polygons_per_s"]) for r in rs
                  if r.get("link_bound_polygons_per_s")]
            if lb and (si == 0 or len(keys) > 1):
                ax.plot(*zip(*lb), ":", color=col if sk is not None else "tab:blue", lw=1.2, zorder=1)
        for r in good:
            m, c = STYLE.get(r["bottleneck"], ("o", "k"))
            used_res.add(r["bottleneck"])
            ax.scatter([X(r)], [r["polygons_per_s"]], marker=m, s=70, color=c,
                       edgecolor="k", linewidth=0.6, zorder=4)
            if nser == 1:
                ax.annotate(fmt_rate(float(f"{r['polygons_per_s']:.3g}")), (X(r), r["polygons_per_s"]),
                            textcoords="offset points", xytext=(0, -15), ha="center", fontsize=7.5,
                            color="0.2", zorder=5)
        # the knee: where the bottleneck leaves the link
        for a, b in (zip(good, good[1:]) if numeric and nser == 1 else ()):
            if a["bottleneck"] == "link" and b["bottleneck"] != "link":
                ax.axvspan(xpos[a[k1]], xpos[b[k1]], color=STYLE.get(b["bottleneck"], ("", "0.5"))[1],
                           alpha=0.08, zorder=0)
                ax.annotate(f"knee: bottleneck\nlink \u2192 {b['bottleneck']}",
                            (math.sqrt(xpos[a[k1]] * xpos[b[k1]]) if logx else (xpos[a[k1]] + xpos[b[k1]]) / 2,
                             b["polygons_per_s"]), textcoords="offset points", xytext=(0, 18), ha="center",
                            fontsize=8, color="0.25")
                break
        for r in rs:
            if r.get("error"):
                any_fail = True
                ax.scatter([X(r)], [fail_y], marker="x", s=90, color="red", zorder=5,
                           linewidth=2.2)
                ax.annotate("failed", (X(r), fail_y), textcoords="offset points",
                            xytext=(0, 8), ha="center", color="red", fontsize=8)

    # the paper's figures
    refs = []
    ax.axhline(PAPER_VISA_MAX, color="tab:green", ls="--", lw=1.2, zorder=1)
    refs.append(Line2D([], [], color="tab:green", ls="--",
                       label="paper: VISA maximum 2.4 M polygons/s (15-pixel polygons)"))
    if k1 == "system.link_bandwidth":
        ax.scatter([PAPER_LINK_BANDWIDTH * scale], [PAPER_POLYGONS_PER_S], marker="*", s=520,
                   color="gold", edgecolor="k", linewidth=0.6, alpha=0.8, zorder=3)
        refs.append(Line2D([], [], marker="*", color="gold", markeredgecolor="k", ls="", markersize=14,
                           label="paper: 520 K polygons/s measured at 50 MB/s"))
    else:
        ax.axhline(PAPER_POLYGONS_PER_S, color="goldenrod", ls="-.", lw=1.2, zorder=1)
        refs.append(Line2D([], [], color="goldenrod", ls="-.",
                           label="paper: 520 K polygons/s (1 VISA at 50 MB/s)"))
    rb = paramset.record_size(base["visa"]["paramset_layout"])
    rbs = f"{rb} B" if not layout_x else "bytes of the layout"
    refs.append(Line2D([], [], color="tab:blue", ls=":",
                       label=f"link bound: channels \u00d7 link bandwidth / parameter-set size ({rbs})"))
    res_handles = [Line2D([], [], marker=STYLE[k][0], color=STYLE[k][1], markeredgecolor="k", ls="",
                          markersize=8, label=f"bottleneck: {k}") for k in RESOURCES if k in used_res]
    if any_fail:
        res_handles.append(Line2D([], [], marker="x", color="red", ls="", markersize=9,
                                  markeredgewidth=2, label="point failed (see results.csv)"))

    if logx:
        ax.set_xscale("log")
    ax.set_yscale("log")       # the data and the 2.4 M line both stay readable
    if numeric:
        xs = sorted(set(xpos.values()))
        ax.set_xticks(xs)
        if layout_x:
            names = {x: v for v, x in xpos.items()}
            ax.set_xticklabels([f"{x:g} B\n{names[x]}" for x in xs])
        else:
            ax.set_xticklabels([f"{x:g}" for x in xs])
        ax.minorticks_off() if logx else None
    else:
        ax.set_xticks(list(xpos.values()))
        ax.set_xticklabels([str(v) for v in xpos])
        ax.set_xlim(-0.5, len(xpos) - 0.5)
    from matplotlib.ticker import LogLocator, NullFormatter
    ax.yaxis.set_major_locator(LogLocator(base=10, subs=(1.0, 2.0, 5.0)))
    ax.yaxis.set_minor_formatter(NullFormatter())
    ax.yaxis.set_major_formatter(FuncFormatter(fmt_rate))
    ax.set_xlabel(label)
    ax.set_ylabel("throughput, polygons/s (= parameter sets/s into VISA), log scale")
    what = AXES.get(k1, (k1,))[0].split(" (")[0]
    ax.set_title(f"MANNA + VISA throughput vs {what}\n{_describe_base(base, config)}", fontsize=11)
    ax.grid(True, which="major", alpha=0.3)
    leg1 = ax.legend(handles=res_handles + refs, loc="upper left", fontsize=8, framealpha=0.9)
    if len(keys) > 1:
        ax.add_artist(leg1)
        ax.legend(loc="lower right", fontsize=8, title=keys[1], framealpha=0.9)
    fig.tight_layout()
    path = Path(path)
    tmp = path.with_name("." + path.name + ".tmp.png")
    fig.savefig(tmp)
    plt.close(fig)
    tmp.replace(path)


# --- the accuracy study ------------------------------------------------------

METHOD_STYLE = {"reflectance-map": ("tab:blue", "o"), "gouraud": ("tab:gray", "s"),
                "dirty-phong": ("tab:orange", "D"), "fast-phong": ("tab:green", "^"),
                "polar-angle": ("tab:purple", "v"), "phong": ("black", "*"),
                "screen-door": ("tab:red", "X")}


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
                if r["method"] in ("reflectance-map", "dirty-phong"):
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
