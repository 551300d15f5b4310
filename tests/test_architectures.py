"""What-if architectures (docs/architectures.md): the dedicated setup
processor (system.setup) and one view rendered by several VISA
(system.decomposition = tiles | depth).

* the setup processor's FIFO server against its closed form, and its
  record sizes from the fixed-point widths;
* images: the same parameter sets computed in another place, or the same
  view split over VISAs, give the single-VISA image byte for byte (depth:
  equal z excepted; a scene with coincident faces shows the tie rule);
* throughput: the dedicated path and the tiles lift the link-bound figure
  and move the bottleneck; tiles report their overlap, depth its
  compositing traffic;
* time_by_resource_s still sums to each frame's time;
* bad layouts and rates are one-line errors naming the keys.
"""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import runutil as U
from mannavisa.cli import main as cli_main
from mannavisa.config import load_config
from mannavisa.errors import ConfigError
from mannavisa.system.records import DepthPart
from mannavisa.system.run import run
from mannavisa.system.units import assemble, build_units
from network.host.transport import InprocTransport
from visa import fixedpoint as fx
from visa import setupproc

SMALL = ("display.width=192", "display.height=160", "scene.polygon_pixels=15")


def go(name, *sets, frames=1, shade=True):
    cfg = load_config(U.config(name), [*SMALL, *sets])
    st_, r = run(cfg, InprocTransport(), frames=frames, shade=shade)
    return st_, r


# -- the setup processor alone ---------------------------------------------------

@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 10 ** 6), st.integers(0, 200)), max_size=40),
       st.integers(1, 5000))
def test_setup_schedule_is_a_fifo_server(batches, t_set):
    arr = np.sort(np.array([a for a, _ in batches], np.int64))
    cnt = np.array([c for _, c in batches], np.int64)
    s, e = setupproc.schedule(arr, cnt, t_set)
    rs, re = setupproc.reference_schedule(arr, cnt, t_set)
    assert (s == rs).all() and (e == re).all()
    assert (s >= arr).all() and (e - s == cnt * t_set).all()
    assert (s[1:] >= e[:-1]).all()          # one batch at a time, in order


def test_record_sizes_follow_the_widths():
    # x, y 3 bytes (22 bits: 0 .. 8192 px, 8 sub-pixel bits), z 4, values 2 each
    assert setupproc.vertex_bytes("reflectance-map", False) == 6 + 4 + 3 * 2
    assert setupproc.vertex_bytes("gouraud", False) == 6 + 4 + 2
    assert setupproc.vertex_bytes("gouraud", True) == 6 + 4 + 6
    assert setupproc.vertex_bytes("polar-angle", False) == 6 + 4 + 4
    # the x, y fields hold a vertex on the right or bottom edge of the
    # largest display the config takes, at sub-pixel resolution
    big = 8192
    load_config(U.config("mono"), [f"display.width={big}", f"display.height={big}"])
    with pytest.raises(ConfigError):
        load_config(U.config("mono"), [f"display.width={big + 1}"])
    assert (big << fx.SUBPIXEL_BITS).bit_length() <= fx.VREC_XY_BITS <= 8 * fx.VREC_XY_BYTES
    assert setupproc.triangle_bytes(256) == 4 and setupproc.triangle_bytes(257) == 7
    assert setupproc.triangle_bytes(1 << 17) == 10
    b = setupproc.batch_bytes([10, 0], [20, 5], [1, 2], 16, 0, 1000)
    assert b.tolist() == [4 + 8 + 160 + 20 * 7, 4 + 16 + 5 * 7]


# -- dedicated setup: same image, fewer bytes, the link no longer the limit -----------

@pytest.mark.parametrize("name", ["mono", "stereo"])
def test_dedicated_setup_gives_the_same_images(name):
    a, ra = go(name)
    b, rb = go(name, "system.setup=dedicated")
    assert set(ra.images) == set(rb.images)
    for k in ra.images:
        assert np.array_equal(ra.images[k], rb.images[k]), k
    assert a["parameter_sets"] == b["parameter_sets"]
    assert b["architecture"]["setup"] == "dedicated"
    assert a["utilization"]["setup"] is None and b["utilization"]["setup"] > 0
    # vertex and index records cost less than a 96-byte parameter set
    assert b["architecture"]["link_bytes_per_triangle"] < 0.5 * a["architecture"]["link_bytes_per_triangle"]


@pytest.mark.parametrize("shading", ["phong", "gouraud", "dirty-phong", "fast-phong", "polar-angle"])
def test_every_shading_method_survives_the_architectures(shading):
    """Other methods' parameter sets (Phong's side data, the extension
    records of fast Phong and polar angles, dirty Phong's subdivided
    faces) go through the dedicated setup and the tiles unchanged."""
    sets = (f"visa.shading={shading}", "scene.lights=[{direction=[1,1,1],color=[1,0.6,0.3]}]")
    a, ra = go("mono", *sets)
    b, rb = go("mono", *sets, "system.setup=dedicated", "system.decomposition=tiles", "system.channels=4")
    assert np.array_equal(ra.images["mono"], rb.images["mono"])
    assert b["architecture"]["polygons"] == a["parameter_sets"]
    assert b["architecture"]["link_bytes_per_triangle"] < a["parameter_set_bytes"]


def test_dedicated_lifts_the_link_bound_sphere():
    """The paper's case: the 15-pixel sphere on its 1280x1024 display at
    50 MB/s, with enough MANNA nodes (24)."""
    sets = ("display.width=1280", "display.height=1024", "system.manna_nodes=24")
    a, _ = go("mono", *sets, shade=False)
    b, _ = go("mono", *sets, "system.setup=dedicated", shade=False)
    assert a["bottleneck"] == "link"
    assert b["bottleneck"] != "link"
    assert b["polygons_per_s"] >= 1.5 * a["polygons_per_s"]


def test_a_slow_setup_processor_is_the_bottleneck():
    b, _ = go("mono", "system.setup=dedicated", "setup.sets_per_s=2e5", "system.manna_nodes=16")
    assert b["bottleneck"] == "setup"
    assert b["utilization"]["setup"] > 0.9
    # and the frames' time splits show it: the VISA waited in the setup processor
    assert sum(f["time_by_resource_s"]["setup"] for f in b["per_frame"]) > 0.5 * sum(b["virtual_time_s"])


def test_dedicated_bytes_count_shared_vertices():
    """A vertex travels once per frame: the records of a closed mesh cost
    fewer than 3 vertices per triangle."""
    b, _ = go("mono", "system.setup=dedicated")
    per = b["architecture"]["link_bytes_per_triangle"]
    vb = setupproc.vertex_bytes("reflectance-map", False)
    assert per < 2.5 * vb + setupproc.triangle_bytes(1 << 16)


@pytest.mark.parametrize("sets", [
    (),                                                       # the sphere, whole faces
    ("camera.fit='off'", "camera.eye=[0.3,0.2,1.6]"),         # close: faces cut by the clipper
    ("visa.shading=dirty-phong",),                            # faces subdivided into pieces
    ("visa.shading=polar-angle", "system.decomposition=tiles", "system.channels=4"),
])
def test_record_bytes_match_the_scalar_reference(monkeypatch, sets):
    """The link bytes of every dedicated stream, as the array code counts
    them, equal the batch-by-batch count (manna.node.reference_record_bytes)."""
    from manna import node as mn
    seen = []
    fast = mn.MannaNode._record_bytes

    def spy(self, view_out, src, cnt, rs, ch):
        got = fast(self, view_out, src, cnt, rs, ch)
        seen.append((got, mn.reference_record_bytes(self, view_out, src, cnt, rs, ch),
                     view_out.stats["fate"][src]))
        return got
    monkeypatch.setattr(mn.MannaNode, "_record_bytes", spy)
    go("mono", "system.setup=dedicated", *sets, shade=False)
    assert seen
    for got, want, _ in seen:
        assert got.tolist() == want.tolist()
    if "camera.eye=[0.3,0.2,1.6]" in sets:      # the case meant to clip does
        assert any((fate == 3).any() for _, _, fate in seen)


def test_record_bytes_of_a_scene_of_objects(monkeypatch):
    """Several objects: object runs open where a batch changes object."""
    from manna import node as mn
    seen = []
    fast = mn.MannaNode._record_bytes

    def spy(self, *a):
        got = fast(self, *a)
        seen.append((got, mn.reference_record_bytes(self, *a), len(self.parts)))
        return got
    monkeypatch.setattr(mn.MannaNode, "_record_bytes", spy)
    cfg = load_config(U.config("showroom"), ("display.width=160", "display.height=128",
                                             "system.setup=dedicated"))
    run(cfg, InprocTransport(), frames=1, shade=False)
    assert seen and any(parts > 1 for _, _, parts in seen)
    for got, want, _ in seen:
        assert got.tolist() == want.tolist()


# -- tiles and depth: the composed image equals one VISA's -------------------------

@pytest.mark.parametrize("name,dec,n", [("mono", "tiles", 2), ("mono", "tiles", 3), ("mono", "tiles", 4),
                                        ("stereo", "tiles", 4), ("mono", "depth", 2),
                                        ("mono", "depth", 4), ("stereo", "depth", 4)])
def test_decomposed_view_equals_one_visa(name, dec, n):
    a, ra = go(name, "scene.spin_deg_per_frame=7", frames=2)
    b, rb = go(name, "scene.spin_deg_per_frame=7", f"system.decomposition={dec}", f"system.channels={n}",
               frames=2)
    assert set(rb.images) == set(ra.images)
    for k in ra.images:
        assert np.array_equal(ra.images[k], rb.images[k]), k
    assert len(b["visa"]) == n
    arch = b["architecture"]
    assert arch["decomposition"] == dec and arch["visas_per_view"] * len(arch["views"]) == n
    assert arch["polygons"] == a["parameter_sets"]
    if dec == "tiles":
        assert arch["overlap"] > 1.0 and b["parameter_sets"] > a["parameter_sets"]
    else:
        assert arch["overlap"] == 1.0 and b["parameter_sets"] == a["parameter_sets"]
        # the others' pixels leave each on its own link and enter each
        # view's first VISA on its input link (crossbar links of the model)
        per = n // len(arch["views"])
        comp = {l["name"]: l["bytes"] for l in arch["compositing_links"]}
        links = {l["name"]: l["bytes"] for l in b["links"]}
        assert all(comp[k] > 0 and k in links for k in comp)
        into = [k for k in comp if k.endswith(tuple(f"->visa{v * per}" for v in range(len(arch["views"]))))]
        assert len(into) == len(arch["views"])
        for v in range(len(arch["views"])):
            out = [k for k in comp if k.startswith(tuple(f"visa{v * per + i}->" for i in range(1, per)))]
            assert len(out) == per - 1
            assert comp[f"{U.link_into(b, f'visa{v * per}')['name']}"] == sum(comp[k] for k in out)
    for f in b["per_frame"]:
        assert sum(f["time_by_resource_s"].values()) == pytest.approx(f["virtual_time_s"], rel=1e-9, abs=1e-12)


@pytest.mark.parametrize("dec", ["tiles", "depth"])
def test_scene_of_objects_composes_like_one_visa(dec):
    """The showroom (issue 13): several objects and materials, RM reloads
    between material phases, a screen-door object, stereo over 4 VISA."""
    sets = ("display.width=160", "display.height=128")
    cfg = load_config(U.config("showroom"), sets)
    _, ra = run(cfg, InprocTransport(), frames=2)
    cfg = load_config(U.config("showroom"), (*sets, f"system.decomposition={dec}", "system.channels=4"))
    _, rb = run(cfg, InprocTransport(), frames=2)
    assert set(ra.images) == set(rb.images) == {"left", "right"}
    for k in ra.images:
        assert np.array_equal(ra.images[k], rb.images[k]), k


def test_tile_regions_cover_the_screen_once():
    cfg = load_config(U.config("mono"), [*SMALL, "system.decomposition=tiles", "system.channels=4"])
    units, names = build_units(cfg, ["mono"])
    cover = np.zeros((160, 192), np.int64)
    for u in units:
        x0, y0, x1, y1 = u.region
        cover[y0:y1, x0:x1] += 1
    assert (cover == 1).all()
    assert names == ["mono.0", "mono.1", "mono.2", "mono.3"]


def test_depth_tie_rule_lower_visa_wins():
    """The compositing VISA's rule, pixel by pixel: the nearer written
    pixel; equal z: the lower VISA (share) of the view; none written: the
    background."""
    cfg = load_config(U.config("mono"), [*SMALL, "system.decomposition=depth", "system.channels=3"])
    units, _ = build_units(cfg, ["mono"])
    h, w = 160, 192
    rng = np.random.default_rng(5)
    imgs = [rng.integers(0, 256, (h, w, 3), dtype=np.uint8) for _ in range(3)]
    z = [rng.integers(0, 4, h * w).astype(np.uint32) for _ in range(3)]     # many ties
    wr = [rng.random(h * w) < 0.6 for _ in range(3)]
    parts = {c: imgs[c] for c in range(3)}
    depth = {c: DepthPart(int(wr[c].sum()), 0, z[c], wr[c]) for c in range(3)}
    got = assemble("depth", units, 0, parts, depth).reshape(-1, 3)
    for p in range(0, h * w, 7):
        cands = [(int(z[c][p]), c) for c in range(3) if wr[c][p]]
        c = min(cands)[1] if cands else 0        # unwritten: VISA .0's background
        assert (got[p] == imgs[c].reshape(-1, 3)[p]).all(), p


def test_depth_compositing_traffic_counts_written_pixels():
    b, r = go("mono", "system.decomposition=depth", "system.channels=2")
    link = b["architecture"]["compositing_links"][0]
    # the sender's written pixels (FCM = FC) and their runs, scanline by scanline
    m = r.visas[1].written.reshape(160, 192)
    px = runs = 0
    for row in m.tolist():
        for x, wrote in enumerate(row):
            px += wrote
            runs += wrote and (x == 0 or not row[x - 1])
    assert px == b["per_frame"][0]["channels"]["mono.1"]["pixels_written"] > 0
    # each written pixel once: colour and z, plus a header per run
    assert link["bytes"] == px * fx.COMPOSE_PIXEL_BYTES + runs * fx.COMPOSE_RUN_BYTES
    assert b["utilization"]["compositing"] > 0


def test_tiles_scale_the_link_bound_throughput():
    """4 tiles on the evenly spread sphere: more than 3x one VISA's link-bound rate."""
    sets = ("display.width=640", "display.height=512", "system.manna_nodes=32")
    a, _ = go("mono", *sets, shade=False)
    b, _ = go("mono", *sets, "system.decomposition=tiles", "system.channels=4", shade=False)
    assert a["bottleneck"] == "link"
    assert b["polygons_per_s"] >= 3.0 * a["polygons_per_s"]
    assert 1.0 < b["architecture"]["overlap"] < 1.2


# -- determinism at any process count -------------------------------------------------

needs_mpiexec = pytest.mark.skipif(not U.mpiexec().exists(), reason="no mpiexec next to the Python interpreter")


@needs_mpiexec
@pytest.mark.parametrize("sets", [("system.setup=dedicated", "system.decomposition=tiles", "system.channels=4"),
                                  # depth on 3 ranks: slow (the default run checks depth compositing in
                                  # one process, test_pin_depth, and the other layout on 3 ranks here)
                                  pytest.param(("system.decomposition=depth", "system.channels=3"),
                                               marks=pytest.mark.slow)])
def test_architectures_are_the_same_on_any_process_count(tmp_path, sets):
    outs = {}
    for how in ("embedded", 3):
        out = tmp_path / str(how)
        kw = {"embedded": True, "here": True} if how == "embedded" else {"np_": how}
        res = U.run_job("mono", out, *SMALL, "system.manna_nodes=6", "scene.spin_deg_per_frame=5", *sets,
                        frames=2, timeout=240, **kw)
        assert res.returncode == 0, res
        outs[how] = (U.comparable(U.load_stats(out)), U.read_pngs(out))
    assert U.diff_stats(outs["embedded"][0], outs[3][0]) == []
    assert outs["embedded"][1].keys() == outs[3][1].keys() == {"frame0000-mono.png", "frame0001-mono.png"}
    for k in outs[3][1]:
        assert np.array_equal(outs["embedded"][1][k], outs[3][1][k])


# -- bad input -----------------------------------------------------------------------

@pytest.mark.parametrize("sets,keys", [
    (("system.decomposition=tiles",), ("system.decomposition", "system.channels")),
    (("system.decomposition=depth", "system.channels=1"), ("system.decomposition", "system.channels")),
    (("system.output='stereo'", "system.decomposition=tiles", "system.channels=3"),
     ("system.decomposition", "system.channels", "stereo")),
    (("system.output='look-around'", "system.decomposition=depth", "system.channels=4"),
     ("system.decomposition", "look-around")),
    (("system.decomposition=tiles", "system.channels=3", "display.width=2"),
     ("system.decomposition", "display")),
    (("setup.sets_per_s=0",), ("setup.sets_per_s",)),
    (("setup.sets_per_s=-1e6",), ("setup.sets_per_s",)),
    (("system.setup='fpga'",), ("system.setup",)),
])
def test_bad_architecture_is_one_line_naming_the_keys(tmp_path, capsys, sets, keys):
    with pytest.raises(ConfigError) as e:
        load_config(U.config("mono"), sets)
    msg = str(e.value)
    assert "\n" not in msg and all(k in msg for k in keys), msg
    # `mannavisa run`'s command line, in this process (test_cli_errors runs
    # bad input through a real one)
    capsys.readouterr()
    rc = cli_main(["run", U.config("mono"), "--out", str(tmp_path / "o"), *U.sets(*sets)])
    err = capsys.readouterr().err
    assert rc == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err and all(k in lines[0] for k in keys)
    assert not (tmp_path / "o").exists()


def test_trace_shows_setup_processors_and_compositing():
    import json

    from mannavisa.system.trace import Trace
    cfg = load_config(U.config("mono"), [*SMALL, "system.setup=dedicated", "system.decomposition=depth",
                                         "system.channels=2"])
    tr = Trace(range(1))
    st_, r = run(cfg, InprocTransport(), frames=1, trace=tr)
    ev = json.loads(tr.to_bytes())["traceEvents"]
    procs = {e["pid"]: e["args"]["name"] for e in ev if e["name"] == "process_name"}
    setup = [e for e in ev if e["ph"] == "X" and procs[e["pid"]] == "setup processors"]
    comp = [e for e in ev if e["ph"] == "X" and procs[e["pid"]] == "depth compositing"]
    frame = next(e for e in ev if e["ph"] == "X" and procs[e["pid"]] == "frames")
    assert sum(e["args"]["parameter_sets"] for e in setup) == st_["parameter_sets"]
    assert len(comp) == 1 and comp[0]["args"]["bytes"] == st_["architecture"]["compositing_links"][0]["bytes"]
    end = float(frame["ts"]) + float(frame["dur"])
    assert all(float(e["ts"]) + float(e["dur"]) <= end + 1e-6 for e in setup + comp)
    # the compositing ends the frame, a pixel after its last byte
    assert float(comp[0]["ts"]) + float(comp[0]["dur"]) + cfg["visa"]["t_pixel"] * 1e6 == pytest.approx(end)


def test_report_names_the_key_that_moves_a_setup_or_compositing_bottleneck():
    from mannavisa.report import bottleneck_sentence
    b, r = go("mono", "system.setup=dedicated", "setup.sets_per_s=2e5", "system.manna_nodes=16")
    assert "setup.sets_per_s" in bottleneck_sentence(b, r.cfg)
    c, r = go("mono", "system.decomposition=depth", "system.channels=4", "scene.polygon_pixels=200")
    assert c["bottleneck"] == "compositing"
    assert "system.link_bandwidth" in bottleneck_sentence(c, r.cfg) and U.link_into(c, "visa0")["name"] in \
        bottleneck_sentence(c, r.cfg)
