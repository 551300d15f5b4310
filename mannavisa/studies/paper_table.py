"""The table of ``mannavisa study paper``: each figure the paper states
as a row (its role: calibration, prediction or consistency; the band
of a prediction), measured by paper.py's runs (``paper_rows``), and
the text table (``format_table``)."""
from __future__ import annotations

import math

from tqdm import tqdm

from network.model.topology import Topology

from . import bands
from .paper import (FB_LARGE_SETS, OUTPUTS, PAPER_FIGURES, PIXEL_BYTES, READINGS, RM_LARGE_SETS, RM_LAYERS,
                    RM_SMALL_SETS, RM_STAGE, VisaPoints, _cfg, _swept, fmt_rate, machine_figures,
                    machine_topology, measure_machine, measure_overall, measure_rm, measure_visa,
                    render_packed, rm_update, sampled, visa_rates)


ROLES = ("calibration", "prediction", "consistency")


def _row(name, emulator, paper, unit, note="", role=None, calibrated=None, band=None, follows=None,
         envelope=None, samples=None, share=None):
    """One table row.  paper: None or the name of the figure in
    PAPER_FIGURES (the paper states it; anything else is a ValueError).  A
    row with a paper value has a role: "calibration" (`calibrated`: the
    constant set from this figure, and how), "prediction" (`band`: the 5-95
    % quantiles (lo < hi) of the figure over `samples` joint samples of the
    priors, `envelope`: the corners' range beside it; share: (k, n) of the
    samples in which a bound the paper states holds) or "consistency" (a
    figure that follows from a calibration by arithmetic: `follows` names
    the calibration row, no band)."""
    if emulator is not None:
        emulator = float(emulator) if not isinstance(emulator, int) else emulator
        if isinstance(emulator, float) and not math.isfinite(emulator):
            emulator = None                      # JSON has no NaN
    source = None
    if paper is not None:
        if not isinstance(paper, str) or paper not in PAPER_FIGURES:
            raise ValueError(f"{name}: paper value {paper!r} is not a figure the paper states (PAPER_FIGURES)")
        paper, source, _ = PAPER_FIGURES[paper]
    ratio = None
    if paper is not None and emulator is not None and paper != 0:
        ratio = emulator / paper
    r = {"name": name, "emulator": emulator, "paper": paper, "ratio": ratio, "unit": unit, "note": note}
    if paper is not None:
        r["paper_source"] = source
        if role not in ROLES:
            raise ValueError(f"{name}: a row with a paper value needs a role ({', '.join(ROLES)})")
        r["role"] = role
        if role == "calibration":
            if not calibrated:
                raise ValueError(f"{name}: a calibration names the constant set from it")
            r["calibrated"] = calibrated
        elif role == "consistency":
            if not follows or band is not None:
                raise ValueError(f"{name}: a consistency check names the calibration it follows from "
                                 "and has no band")
            r["follows"] = follows
        else:
            if band is None or band[0] is None or not band[0] < band[1]:
                raise ValueError(f"{name}: a prediction needs its band (lo < hi), got {band!r}")
            r["band_lo"], r["band_hi"] = (float(band[0]), float(band[1]))
            if envelope is not None:
                r["envelope_lo"], r["envelope_hi"] = (float(envelope[0]), float(envelope[1]))
            if samples is not None:
                r["samples"] = int(samples)
            if share is not None:
                k, n = share
                r["holds"], r["holds_share"] = int(k), k / n
                r["holds_ci"] = list(bands.wilson(int(k), int(n)))
    elif role is not None:
        raise ValueError(f"{name}: a row without a paper value has no role")
    return r


def machine_rows(reading: str, topo: Topology) -> list[dict]:
    """The rows of one reading: a calibration for each figure its config
    is built from, a consistency check for each that follows."""
    rd = READINGS[reading]
    f = machine_figures(topo)
    cfgname = f"configs/{rd['config']}"
    labels = {"nodes": ("computation units (nodes + VISAs on cluster ports)", "units"),
              "clusters": ("cluster crossbars", "crossbars"),
              "units_per_cluster": ("computation units per cluster", "units"),
              "joining": ("joining crossbars", "crossbars"), "crossbars": ("crossbars in all", "crossbars")}
    arith = {"nodes": "clusters x units per cluster", "clusters": "computation units / units per cluster",
             "crossbars": "clusters + joining crossbars"}
    out = []
    for k, (label, unit) in labels.items():
        name = f"{reading}-node reading: {label}"
        note = f"{topo.describe()}; {f['free_joining_ports']} free ports left on the joining crossbars"
        if k in rd["built_from"]:
            out.append(_row(name, f[k], k, unit, note, role="calibration",
                            calibrated=f"{cfgname}: built from the paper's words (honours {rd['honours']}; "
                                       f"breaks {rd['breaks']})"))
        else:
            out.append(_row(name, f[k], k, unit, note, role="consistency",
                            follows=f"{cfgname}'s layout by arithmetic ({arith[k]})"))
    return out


def paper_rows(progress: bool = False) -> list[dict]:
    """Every row of `study paper`, measured now by running the models."""
    bar = None
    if progress:
        bar = tqdm(total=13, desc="study paper", unit="run", leave=False)

    def tick(what):
        if bar is not None:
            bar.set_postfix_str(what)
            bar.update(1)

    rows = []
    # 1. overall throughput at 50 MB/s
    o = measure_overall()
    tick("overall")
    rows.append(_row("overall throughput, 8 MANNA nodes -> 1 VISA at 50 MB/s", o["polygons_per_s"],
                     "polygons_per_s", "polygons/s",
                     f"configs/mono.toml, sphere 14 px, {o['parameter_sets_per_frame']:.0f} parameter sets/frame, "
                     f"{o['frames']} frames, run --embedded path; bottleneck {o['bottleneck']}",
                     role="calibration",
                     calibrated="visa.paramset_layout: 96-byte parameter set = 50 MB/s / 520 K (sec. 2)"))
    rows.append(_row("parameter sets MANNA transfers per second", o["paramsets_per_link_s"],
                     "paramsets_per_s", "parameter sets/s",
                     f"parameter sets / busy time of {o['link']}: link busy = bytes / bandwidth, so this "
                     f"is 50 MB/s / 96 B restated (the paper's two figures imply 96.2 and 94.3 bytes)",
                     role="consistency", follows="overall throughput (the 96-byte parameter set "
                                                 "calibrated on the 520 K)"))
    # 2. VISA maximum
    v = measure_visa()
    tick("visa")
    vp_ = VisaPoints()
    vb = sampled(vp_.consts, vp_, ("polygons_per_s", "pixels_per_s"))
    tick("visa band")
    vst = v["stats"]
    nvs = len(vb["polygons_per_s"]["samples"])
    swept = f"band: 5-95 % of {nvs} joint samples of the priors of {_swept(vp_.consts)}"
    rows.append(_row("VISA maximum, 15-pixel polygons", v["polygons_per_s"], "visa_max", "polygons/s",
                     f"default sphere 15 px 1280x1024, {vst['parameter_sets']} parameter sets, "
                     f"{vst['scanlines'] / vst['parameter_sets']:.2f} scanlines and "
                     f"{vst['pixels_generated'] / vst['parameter_sets']:.2f} pixels each / VISA time "
                     f"{v['visa_time_s'] * 1e3:.3f} ms (FCM init and drain excluded); {swept}",
                     role="prediction", band=vb["polygons_per_s"]["band"],
                     envelope=vb["polygons_per_s"]["envelope"], samples=nvs))
    more = sum(x > PAPER_FIGURES["visa_more_than"][0] for x in vb["polygons_per_s"]["samples"])
    rows.append(_row("VISA 15-pixel polygons: more than 2 M (abstract)", v["polygons_per_s"], "visa_more_than",
                     "polygons/s", f"the same measurement against the abstract's lower bound; holds in "
                     f"{more} of {nvs} samples", role="prediction", band=vb["polygons_per_s"]["band"],
                     envelope=vb["polygons_per_s"]["envelope"], samples=nvs, share=(more, nvs)))
    rows.append(_row("VISA pixel rate at the same 15-pixel polygons (abstract)", v["pixels_per_s"],
                     "visa_pixels", "pixels/s",
                     f"{vst['pixels_written']} pixels written / the same VISA time; the abstract's 'nearly 40 M' "
                     f"with 'more than 2 M' polygons (2.4 M x 15 px = 36 M); {swept}", role="prediction",
                     band=vb["pixels_per_s"]["band"], envelope=vb["pixels_per_s"]["envelope"], samples=nvs))
    # one node's RM update against a frame time (sec. 4: "in real time")
    rm_consts = [c for c in bands.assumed() if c.key in RM_STAGE]
    rb = sampled(rm_consts, lambda p: rm_update(p), ("rm_update_frames",))["rm_update_frames"]
    r0 = rm_update({})
    ok = sum(x <= 1 for x in rb["samples"])
    rows.append(_row("one node's RM update / frame time (sec. 4: 'in real time')", r0["rm_update_frames"],
                     "rm_realtime", "frames",
                     f"manna.costmodel: 32,400 entries x (cycles_rm_entry + cycles_rm_light) / (2 CPUs x "
                     f"clock) = {r0['rm_update_s'] * 1e3:.1f} ms against a {r0['frame_time_s'] * 1e3:.0f} ms "
                     f"frame (study.frame_time); in real time (<= 1) in {ok} of {len(rb['samples'])} samples "
                     f"of the priors of {_swept(rm_consts)}", role="prediction", band=rb["band"],
                     envelope=rb["envelope"], samples=len(rb["samples"]), share=(ok, len(rb["samples"]))))
    # the SI and its FIFO (sec. 3.2): what the model makes of them
    cfg0 = v["cfg"]
    for label, sets in (("the SI free (si_clocks_per_scanline = 0)", ["visa.si_clocks_per_scanline=0"]),
                        ("SI FIFO of 1 span", ["visa.si_fifo_depth=1"]),
                        ("SI FIFO of 256 spans", ["visa.si_fifo_depth=256"])):
        st = render_packed(_cfg(None, sets), v["packed"])
        rows.append(_row(f"VISA 15-px polygons, {label}", visa_rates(st)["polygons_per_s"], None,
                         "polygons/s", f"the same parameter sets, --set {' '.join(sets)}"))
    # 3. frame-buffer write bandwidth
    fb = measure_visa(FB_LARGE_SETS)
    fbp = measure_visa(FB_LARGE_SETS + ["visa.bank_sequence=plain"])
    vp = measure_visa(["visa.bank_sequence=plain"])
    tick("frame buffer")
    rows.append(_row("frame-buffer writes, even/odd interleave, large polygons", fb["pixels_per_s"],
                     "fb_pixels_per_s", "pixels/s",
                     f"sphere filling 640x512 in ~5000-px triangles: {fb['stats']['pixels_written']} pixels / "
                     f"VISA time; stall {fb['stall_cycles']:.0f} cycles", role="calibration",
                     calibrated="visa.t_fb_write: 25 ns, stated with the 40 M (sec. 6); visa.bank_busy: "
                                "8 x 25 ns, derived from the 40 M with eight banks"))
    rows.append(_row("image bus traffic at that write rate", fb["pixels_per_s"] * PIXEL_BYTES / 1e6,
                     "image_bus_mb_s", "MB/s", f"{PIXEL_BYTES}-byte pixels (the image buffer's 32-bit buses, "
                     f"Figure 10a) x the large-polygon write rate", role="consistency",
                     follows="frame-buffer writes, large polygons (the 40 M calibration) x 4 bytes"))
    rows.append(_row("frame-buffer writes, plain A..H every line, large polygons", fbp["pixels_per_s"], None,
                     "pixels/s", f"stall {fbp['stall_cycles']:.0f} cycles of 20 ns"))
    rows.append(_row("15-px sphere pixel rate, even/odd", v["pixels_per_s"], None, "pixels/s",
                     f"bank/bus stall {v['stall_cycles']:.0f} cycles ({v['stall_s'] * 1e3:.3f} ms)"))
    rows.append(_row("15-px sphere pixel rate, plain A..H", vp["pixels_per_s"], None, "pixels/s",
                     f"bank/bus stall {vp['stall_cycles']:.0f} cycles ({vp['stall_s'] * 1e3:.3f} ms); "
                     f"VISA {vp['polygons_per_s'] / 1e6:.2f} M polygons/s"))
    rows.append(_row("15-px sphere extra stall cycles, plain vs even/odd",
                     int(round(vp["stall_cycles"] - v["stall_cycles"])), None, "cycles",
                     "20 ns pipeline cycles per frame lost to bank conflicts"))
    # 4. Z-filter initialisation (1280x1024, from the 15-px run)
    fcm = v["fcm_init_s"]
    npix = int(cfg0["display"]["width"]) * int(cfg0["display"]["height"])
    preload = npix * float(cfg0["visa"]["t_pixel"])
    rows.append(_row("Z-filter init per frame, 8-bit FCM, 1280x1024", fcm * 1e3, "fcm_init_ms", "ms",
                     f"{vst['fcm_init_entries']} FCM entries (1/255 of the frame) at 20 ns",
                     role="calibration", calibrated="visa.t_pixel: 20 ns, derived from this 0.1 ms on the "
                                                    "assumed 1280x1024 (study.fcm_display; 0.1 ms / 5,140 "
                                                    "entries = 19.5 ns, rounded to a 50 MHz clock)"))
    rows.append(_row("preloading the 24-bit z-memory instead", preload * 1e3, None, "ms",
                     f"{npix} words at the same 20 ns write rate"))
    rows.append(_row("z-memory preload / FCM init", preload / fcm if fcm else math.nan, None, "x", ""))
    # 5. RM speed-up
    rs = measure_rm(RM_SMALL_SETS)
    tick("RM small")
    rl = measure_rm(RM_LARGE_SETS)
    tick("RM large")
    for m, paper, what, how in ((rs, "rm_speedup_small", "0.3 M", "the sphere's camera distance (eye at 3.97)"),
                                (rl, "rm_speedup_large", "~4 M", f"{len(RM_LAYERS)} nested spheres, each "
                                                                  "covering the screen (depth complexity)")):
        rows.append(_row(f"RM speed-up S = Np/NE, {what} shaded pixels", m["S"], paper, "",
                         f"Np = {m['np']} pixels shaded on {m['display']} ({m['np_visible']} visible, "
                         f"{m['np_generated'] - m['np_visible']} hidden: the shader runs beside the Z-filter, "
                         f"sec. 3.3), NE = {m['ne']} entries computed; image memory {m['image_bytes'] / 2**20:.1f} "
                         f"of 16 MB (two 32-bit buffers, sec. 6)",
                         role="calibration",
                         calibrated=f"the scene: {how}, chosen for Np = {PAPER_FIGURES[paper][0]:g} x 32,400 pixels"))
    rows.append(_row("RM speed-up, ~4 M scene, shading only visible pixels", rl["S_visible"], None, "",
                     "the other model choice (a shader after the Z-filter, SHADE_HIDDEN = False): a 1280x1024 "
                     "frame has at most 1.31 M visible pixels, S <= 40; the paper's 120 needs the hidden ones"))
    for m, what in ((rs, "0.3 M"), (rl, "~4 M")):
        rows.append(_row(f"lazy RM: entries the frame addresses, {what} px", m["ne_lazy"], None, "entries",
                         f"of {m['ne']} in a full map: the cells the frame's {m['np']} pixels read "
                         f"(kernel rm_cells_addressed)"))
        rows.append(_row(f"lazy RM: S = Np/NE_addressed, {what} px", m["S_lazy"], None, "",
                         f"RM link traffic {m['rm_link_bytes_lazy']} instead of {m['rm_link_bytes']} bytes/frame "
                         f"(addressed entries only: a presence bit per cell + 2 B per entry)"))
    # 6. the paper's machine, both readings of sec. 2
    runs = {}
    for reading in READINGS:
        topo = machine_topology(READINGS[reading]["config"])
        rows += machine_rows(reading, topo)
        for c in (1, 2, 4):
            runs[reading, c] = measure_machine(c, config=READINGS[reading]["config"])
            tick(f"{reading}-node reading, {c} VISA")
        for c in (1, 2, 4):
            m = runs[reading, c]
            rows.append(_row(f"{reading}-node reading -> {c} VISA ({OUTPUTS[c]}) aggregate", m["polygons_per_s"],
                             None, "polygons/s",
                             f"{len(topo.nodes)} nodes ({READINGS[reading]['config']}), torus ring around the "
                             f"eye, {sum(m['per_channel'].values())} parameter sets/frame "
                             f"({', '.join(str(x) for x in m['per_channel'].values())}); bottleneck "
                             f"{m['bottleneck']}, link {m['utilization']['link']:.0%}, "
                             f"manna {m['utilization']['manna']:.0%} (the paper states no figure: only that "
                             f"up to four VISA attach easily)"))
    # 7. model no more than a scene needs
    for c in (1, 4):
        m = runs["100", c]
        rows.append(_row(f"100-node reading -> {c} VISA: switches simulated", m["switches"]["simulated"], None,
                         "crossbars", f"of {m['switches']['total']} built: switches no route crosses are not simulated"))
    for label, f in (("mono run", o["fates"]), ("100-node reading -> 4 VISA", runs["100", 4]["fates"])):
        rows.append(_row(f"{label}: triangles that never cross a link", f["never_sent"], None, "triangles",
                         f"of {f['triangles']}: culled in every channel {f['culled_everywhere']}, outside "
                         f"every channel {f['outside_everywhere']}, no pixel {f['empty']}"))
    if bar is not None:
        bar.close()
    return rows


def _fmt_value(v, unit):
    if v is None:
        return ""
    if isinstance(v, float) and not math.isfinite(v):
        return "nan"
    if unit.endswith("/s") and abs(v) >= 1e3:
        return fmt_rate(float(f"{v:.4g}"))
    if isinstance(v, int) or float(v).is_integer():
        return f"{int(v)}"
    return f"{v:.4g}"


def _role(r) -> str:
    if r.get("role") == "prediction":
        t = "prediction " + _fmt_value(r["band_lo"], r["unit"]) + " .. " + _fmt_value(r["band_hi"], r["unit"])
        if "envelope_lo" in r:
            t += (" (corners " + _fmt_value(r["envelope_lo"], r["unit"]) + " .. "
                  + _fmt_value(r["envelope_hi"], r["unit"]) + ")")
        if "holds_share" in r:
            lo, hi = r["holds_ci"]
            t += f"; holds in {r['holds_share']:.0%} [{lo:.0%}, {hi:.0%}] of {r['samples']}"
        return t
    return r.get("role", "")


def format_table(rows: list[dict]) -> str:
    head = ["figure", "emulator", "paper", "ratio", "unit", "role (prediction: band 5-95 %)"]
    body = []
    for r in rows:
        body.append([r["name"], _fmt_value(r["emulator"], r["unit"]), _fmt_value(r["paper"], r["unit"]),
                     "" if r["ratio"] is None else f"{r['ratio']:.3f}", r["unit"], _role(r)])
    w = [max(len(h), *(len(b[i]) for b in body)) for i, h in enumerate(head)]
    right = {1, 2, 3}
    fmt = lambda cells: "  ".join(c.rjust(w[i]) if i in right else c.ljust(w[i]) for i, c in enumerate(cells)).rstrip()
    lines = [fmt(head), fmt(["-" * x for x in w])] + [fmt(b) for b in body]
    notes = []
    for i, r in enumerate(rows):
        text = r.get("note", "")
        if r.get("paper_source"):
            text = f"paper: {r['paper_source']}; " + text
        if r.get("role") == "calibration":
            text = (text + "; " if text else "") + "calibrates " + r["calibrated"]
        if r.get("role") == "consistency":
            text = (text + "; " if text else "") + "follows from " + r["follows"]
        if text:
            notes.append(f"  {i + 1:>2}. {text}")
    return "\n".join(lines) + "\n\nnotes (row: how it was measured)\n" + "\n".join(notes)
