"""``mannavisa study bandwidth CONFIG --out DIR --sweep key=v1,v2,...``:
runs the in-process run driver (``run(cfg, InprocTransport(), frames)``,
the ``run --embedded`` path) once per point of a one- or two-key sweep of
any config key, in a process pool (studies.pool), and writes
``DIR/results.csv`` and ``DIR/throughput.png`` (studies.charts).  A point
that fails (any exception, e.g. a config error for that value) gets its
message in the ``error`` column and a red cross on the chart; the other
points still run.  Every point's config is checked before any point runs
(check_points): a bad value is a user error naming it."""
from __future__ import annotations

import difflib
import time
from pathlib import Path

from network.host.transport import InprocTransport
from visa import paramset

from ..config import SCHEMA, load_config
from .. import output
from ..errors import ConfigError, UserError, describe_error
from ..provenance import CSV_COLUMNS, csv_fields
from ..system.run import run
from .charts import chart_keys, fmt_value, knees, plot_sweep, topology_changes
from .pool import run_points

def _split_values(text: str) -> list[str]:
    """Split at commas outside brackets/quotes (so [0,0,3] stays one value)."""
    out, depth, quote, cur = [], 0, None, []
    for c in text:
        if quote:
            cur.append(c)
            if c == quote:
                quote = None
            continue
        if c in "\"'":
            quote = c
        elif c in "[{":
            depth += 1
        elif c in "]}":
            depth -= 1
        elif c == "," and depth == 0:
            out.append("".join(cur).strip())
            cur = []
            continue
        cur.append(c)
    out.append("".join(cur).strip())
    return out


def parse_sweep(spec: str) -> tuple[str, list[str]]:
    """'section.key=v1,v2,...' -> (key, ['v1', 'v2', ...]) (texts as for --set)."""
    key, sep, vals = spec.partition("=")
    key = key.strip()
    where = f"--sweep {spec}"
    if not sep or not vals.strip():
        raise UserError(f"{where}: expected section.key=v1,v2,...")
    if key not in SCHEMA:
        m = difflib.get_close_matches(key, list(SCHEMA), n=1, cutoff=0.6)
        raise UserError(f"{where}: unknown config key '{key}'" + (f"; did you mean '{m[0]}'?" if m else ""))
    values = _split_values(vals)
    if any(v == "" for v in values):
        raise UserError(f"{where}: empty value in the list")
    return key, values


def check_points(config, overrides, points: list[list[tuple[str, str]]]) -> None:
    """Load every point's config (the schema, the cross-key checks, the
    camera framing) before any point runs: a UserError naming the sweep
    value (or the pair of values) that fails, and why."""
    base = list(overrides)

    def fail(what: str, point, e: ConfigError):
        msg = str(e)
        for k, v in point:                  # the message's own "--set K=V: " is the sweep's
            msg = msg.removeprefix(f"--set {k}={v}: ")
        raise UserError(f"{what}: {msg}") from None

    for point in points:
        try:
            load_config(config, base + [f"{k}={v}" for k, v in point])
        except ConfigError as e:
            if len(point) == 1:
                fail(f"--sweep {point[0][0]}=...: value {point[0][1]!r}", point, e)
            fail("--sweep: point " + ", ".join(f"{k}={v}" for k, v in point), point, e)


def _channels_stats(stats: dict) -> tuple[int, float]:
    """(channels, max over channels of pixels written) of a run's stats."""
    best = {}
    for fr in stats["per_frame"]:
        for name, ch in fr["channels"].items():
            best[name] = best.get(name, 0) + int(ch.get("pixels_written", 0))
    return len(best), max(best.values(), default=0)


def run_point(config: str | None, overrides: list[str], point: list[tuple[str, str]],
              frames: int) -> dict:
    """One sweep point: load the config with the point's values as --set
    overrides, run the emulation, return a result row (never raises)."""
    row: dict = {k: v for k, v in point}
    cfg = None
    try:
        cfg = load_config(config, list(overrides) + [f"{k}={v}" for k, v in point])
        rs = paramset.record_size(cfg["visa"]["paramset_layout"])
        nch = int(cfg["system"]["channels"])
        row["parameter_set_bytes"] = rs
        row["channels"] = nch
        t0 = time.perf_counter()
        stats, _ = run(cfg, InprocTransport(), frames)
        u = stats["utilization"]
        arch = stats["architecture"]
        lbpt = arch["link_bytes_per_triangle"] or float(rs)
        ov = arch["overlap"] or 1.0
        row["link_bound_polygons_per_s"] = nch * float(cfg["system"]["link_bandwidth"]) / (lbpt * ov)
        vt = float(sum(stats["virtual_time_s"]))
        _, px = _channels_stats(stats)
        row.update({
            "polygons_per_s": float(stats["polygons_per_s"]),
            "bottleneck": stats["bottleneck"],
            "utilization_link": float(u["link"]),
            "utilization_visa": float(u["visa"]),
            "utilization_manna": float(u["manna"]),
            "utilization_setup": "" if u["setup"] is None else float(u["setup"]),
            "utilization_compositing": "" if u["compositing"] is None else float(u["compositing"]),
            "link_bytes_per_triangle": float(lbpt),
            "overlap": float(ov),
            # image-bus occupancy of the busiest channel: one write per t_fb_write
            "utilization_frame_buffer": (px * float(cfg["visa"]["t_fb_write"]) / vt) if vt > 0 else 0.0,
            "fb_stall": max((v["fb_stall"] for v in stats["visa"]), default=0.0),
            "parameter_sets": int(stats["parameter_sets"]),
            "virtual_time_s": vt,
            "frames_per_s": float(stats["frames"]) / vt if vt > 0 else 0.0,
            "topology": stats["switches"]["topology"],
            "switches_simulated": int(stats["switches"]["simulated"]),
            "switches_total": int(stats["switches"]["total"]),
            "wall_s": time.perf_counter() - t0,
            "error": "",
        })
    except BaseException as e:  # a failed point is data, not the end of the study
        if isinstance(e, KeyboardInterrupt):
            raise
        row["error"] = " ".join(describe_error(e).split()) or type(e).__name__
    row.update(csv_fields(cfg))
    return row


#: results.csv after the swept keys: column -> meaning (docs/outputs.md)
RESULT_DOC = {
    "polygons_per_s": "polygons (parameter sets, each view's once) per second of virtual time, all "
                      "channels together",
    "bottleneck": "the busiest resource: link, manna, setup, compositing, visa, frame-buffer, or none "
                  "(no work)",
    "utilization_link": "busy fraction of the busiest link",
    "utilization_visa": "busy fraction of the busiest VISA",
    "utilization_manna": "busy fraction of the busiest MANNA node",
    "utilization_frame_buffer": "image-bus occupancy of the busiest channel (one write per visa.t_fb_write)",
    "fb_stall": "largest fraction of the run a VISA waited for a frame-buffer bank",
    "utilization_setup": "busy fraction of the busiest dedicated setup processor (empty: system.setup = manna)",
    "utilization_compositing": "busy fraction of the busiest depth-compositing link (empty: no depth "
                               "decomposition)",
    "parameter_set_bytes": "bytes of the layout's parameter set",
    "link_bytes_per_triangle": "bytes on the links per parameter set sent (dedicated setup: vertex and "
                               "triangle records)",
    "overlap": "parameter sets into the VISAs / polygons (tiles: > 1)",
    "link_bound_polygons_per_s": "channels x link bandwidth / (link bytes per triangle x overlap): the "
                                 "polygons/s the VISAs' input links can carry",
    "parameter_sets": "parameter sets rendered, all frames and channels",
    "virtual_time_s": "modeled time of all the frames, s",
    "frames_per_s": "frames per second of virtual time",
    "channels": "VISA channels of the point",
    "topology": "crossbar topology the run built: single or clustered",
    "switches_simulated": "crossbars on a route the run used",
    "switches_total": "crossbars of the topology",
    "wall_s": "wall-clock time of the point's run, s",
    "mannavisa": "the emulator's version",
    "commit": "git commit of the code (+modified when the checkout had changes); empty outside a git checkout",
    "config": "the point's resolved config, one line of JSON",
    "error": "why the point failed (empty when it ran)",
}
RESULT_COLUMNS = tuple(RESULT_DOC)
assert RESULT_COLUMNS[-4:] == CSV_COLUMNS + ("error",)


def csv_columns(keys: list[str]) -> list[str]:
    return list(keys) + list(RESULT_COLUMNS)


def write_csv(path, keys: list[str], rows: list[dict]) -> None:
    output.write_csv(path, csv_columns(keys), rows)


def sweep_points(sweeps: list[tuple[str, list[str]]]) -> list[list[tuple[str, str]]]:
    if not 1 <= len(sweeps) <= 2:
        raise UserError(f"--sweep: give one or two sweep keys, got {len(sweeps)}")
    if len(sweeps) == 2 and sweeps[0][0] == sweeps[1][0]:
        raise UserError(f"--sweep: key {sweeps[0][0]} given twice")
    (k1, v1), *rest = sweeps
    if not rest:
        return [[(k1, a)] for a in v1]
    k2, v2 = rest[0]
    return [[(k1, a), (k2, b)] for b in v2 for a in v1]


def base_config(config, overrides, points) -> dict:
    """The study's base config: as given, or with the first point's values
    when the base alone does not load but they make it (e.g. a sweep of
    system.decomposition over a base with system.channels = 2); else the
    base's own error."""
    try:
        return load_config(config, list(overrides))
    except ConfigError:
        try:
            return load_config(config, list(overrides) + [f"{k}={v}" for k, v in points[0]])
        except ConfigError:
            pass
        raise


def bandwidth_study(config, out, sweeps: list[str], overrides=(), frames: int = 2, jobs: int = 2,
                    progress: bool = False, chart: bool = True) -> list[dict]:
    """Run every sweep point (a process pool of `jobs`), write results.csv
    and throughput.png into `out`; returns the rows in sweep order."""
    parsed = [parse_sweep(s) for s in sweeps]
    points = sweep_points(parsed)
    keys = [k for k, _ in parsed]
    if frames < 1:
        raise UserError(f"--frames: must be at least 1, got {frames}")
    if jobs < 1:
        raise UserError(f"--jobs: must be at least 1, got {jobs}")
    base = base_config(config, overrides, points)     # the base must load
    check_points(config, overrides, points)           # ... and every point
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    config = None if config is None else str(config)
    rows = run_points(run_point, [(config, list(overrides), p, frames) for p in points], jobs,
                      progress, desc="sweep",
                      failed=lambda i, e: dict(points[i], error=f"{type(e).__name__}: {e}"))
    write_csv(out / "results.csv", keys, rows)
    if chart:
        plot_sweep(out / "throughput.png", keys, rows, base, config)
    return rows


def knee(rows: list[dict], keys: list[str]) -> list[str]:
    """Every change of bottleneck between neighbouring points along the
    chart's x key (per value of its series key, if any: chart_keys, the
    numeric key along when the other is text), and every change of the
    topology the runs built, one line each."""
    keys = chart_keys(keys, rows)
    k1 = keys[0]
    out = []

    def where(sk):
        return "" if sk is None else f" ({keys[1]}={fmt_value(keys[1], sk)})"
    for sk, a, b in knees(rows, keys):
        out.append(f"knee{where(sk)}: the bottleneck moves from {a['bottleneck']} to {b['bottleneck']} "
                   f"between {k1}={fmt_value(k1, a[k1])} ({a['polygons_per_s'] / 1e3:.0f} K/s) and "
                   f"{k1}={fmt_value(k1, b[k1])} ({b['polygons_per_s'] / 1e3:.0f} K/s)")
    for sk, a, b in topology_changes(rows, keys):
        out.append(f"network{where(sk)}: the runs switch from {a['topology']} to {b['topology']} "
                   f"crossbars between {k1}={fmt_value(k1, a[k1])} and {k1}={fmt_value(k1, b[k1])}"
                   + (" (system.topology = auto: one 16-port crossbar while MANNA nodes + VISA fit it)"
                      if k1 != "system.topology" else ""))
    return out


def summary(keys: list[str], rows: list[dict]) -> str:
    head = list(keys) + ["polygons/s", "frames/s", "bottleneck", "link", "visa", "manna", "fb", "error"]
    lines = []
    for r in rows:
        if r.get("error"):
            lines.append([str(r.get(k, "")) for k in keys] + ["FAILED", "", "", "", "", "", "", r["error"]])
        else:
            lines.append([str(r.get(k, "")) for k in keys] + [
                f"{r['polygons_per_s'] / 1e3:.1f} K", f"{r['frames_per_s']:.1f}", r["bottleneck"],
                f"{r['utilization_link']:.0%}", f"{r['utilization_visa']:.0%}",
                f"{r['utilization_manna']:.0%}", f"{r['utilization_frame_buffer']:.0%}", ""])
    w = [max(len(h), *(len(line[i]) for line in lines)) if lines else len(h) for i, h in enumerate(head)]

    def fmt(cells):
        return "  ".join(c.ljust(w[i]) for i, c in enumerate(cells)).rstrip()
    return "\n".join([fmt(head), fmt(["-" * x for x in w])] + [fmt(line) for line in lines])
