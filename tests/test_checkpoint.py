"""Checkpoints and --resume of `mannavisa run` (mannavisa/system/checkpoint.py).

A run stopped after a checkpoint and resumed, on the same or another
process count, must leave DIR exactly as an uninterrupted run does (every
image byte, config.toml, stats.json but for the wall time and the process
count); a checkpoint that is truncated, corrupt, of another version or of
another config is refused in one line naming the file, exit 2, DIR
unchanged; a finished run is said to be finished and left alone; at most
two checkpoints are kept.  benchmarks/resume_campaign.py does the same
with real kills, 50 times.
"""
from __future__ import annotations

import json
import shutil
import struct

import pytest

import runutil as U
from mannavisa import cli
from mannavisa.config import load_config
from mannavisa.system import checkpoint as ck
from mannavisa.system.run import Run
from network.host.transport import InprocTransport

#: small stereo with every kind of cross-frame state changing every frame:
#: maps recomputed and sent (RM banks flip), the sphere spun
SCENE = ("display.width=48", "display.height=32", "system.manna_nodes=3", "visa.rm_size=45",
         "system.rm_every_frame=true", "scene.spin_deg_per_frame=7")
FRAMES = 7
EVERY = 2
needs_mpiexec = pytest.mark.skipif(not U.mpiexec().exists(), reason="no mpiexec next to the Python interpreter")


def _args(out, *extra, scene=SCENE, frames=FRAMES, every=EVERY):
    return ["run", U.config("stereo"), "--out", str(out), "--frames", str(frames),
            "--checkpoint-every", str(every), *U.sets(*scene), *extra]


def _main(argv, capsys):
    rc = cli.main([str(a) for a in argv])
    c = capsys.readouterr()
    return rc, c.out, c.err


def tree(d):
    """Every file under d: relative path -> (bytes, mtime_ns)."""
    return {str(p.relative_to(d)): (p.read_bytes(), p.stat().st_mtime_ns) for p in sorted(d.rglob("*"))
            if p.is_file()}


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """An uninterrupted embedded run, and one stopped at frame 5 (an
    injected fault raises in the run loop) after its checkpoints at 2, 4."""
    d = tmp_path_factory.mktemp("ckpt")
    mp = pytest.MonkeyPatch()
    full = d / "full"
    assert cli.main(_args(full, "--embedded", "--keep-checkpoints")) == 0
    stopped = d / "stopped"
    mp.setenv("MANNAVISA_FAULT", "raise@0@5")
    with pytest.raises(RuntimeError, match="injected fault at frame 5"):
        cli.main(_args(stopped, "--embedded"))
    mp.undo()
    return {"dir": d, "full": full, "stopped": stopped}


def stopped_copy(runs, tmp_path, name="s"):
    d = tmp_path / name
    shutil.copytree(runs["stopped"], d)
    return d


def test_checkpoints_kept_are_the_newest_two(runs):
    assert [p.name for _, p in ck.listing(runs["full"] / "checkpoints")] == ["frame000004.ckpt",
                                                                             "frame000006.ckpt"]
    assert [p.name for _, p in ck.listing(runs["stopped"] / "checkpoints")] == ["frame000002.ckpt",
                                                                                "frame000004.ckpt"]
    assert not (runs["stopped"] / "stats.json").exists()
    assert not list(runs["stopped"].glob("frame0005-*"))


def test_resume_embedded_equals_uninterrupted(runs, tmp_path, capsys):
    d = stopped_copy(runs, tmp_path)
    # what a SIGKILLed --embedded run leaves: temporaries, half a frame
    (d / ".frame0005-left.png.x1.tmp").write_bytes(b"half")
    (d / "checkpoints" / ".frame000006.ckpt.x2.tmp").write_bytes(b"half")
    shutil.copy(d / "frame0004-left.png", d / "frame0005-left.png")
    rc, out, err = _main(["run", "--resume", d, "--embedded"], capsys)
    assert rc == 0, err
    U.same_run(runs["full"], d)
    assert not list(d.rglob("*.tmp"))
    st = json.loads((d / "stats.json").read_text())
    # frames 0..3 came from the checkpoint only: their figures, the totals too
    assert st["frames"] == FRAMES and st["per_frame"][0]["frame"] == 0
    assert st["provenance"]["overrides"] == list(SCENE)


def test_restore_matters(runs, tmp_path, capsys):
    """The check above can fail: the resumed VISA renders with the saved
    Z-filter.  An FCM entry equal to FC marks a pixel's z as this frame's;
    set every entry so, with z = 0 (nearest), and the next frame's pixels
    are all compared and hidden."""
    d = stopped_copy(runs, tmp_path)
    p = d / "checkpoints" / "frame000004.ckpt"
    body = ck.read(p)
    zf = body["roles"]["visa"]["0"]["renderer"]["zfilter"]
    zf["fcm"][:] = zf["fc"]
    zf["zmem"][:] = 0
    ck.write(p, ck._plain(body))
    assert _main(["run", "--resume", d, "--embedded"], capsys)[0] == 0
    a, b = (json.loads((x / "stats.json").read_text())["per_frame"][4]["channels"]["left"]
            for x in (runs["full"], d))
    assert a["pixels_written"] > 0 and b["pixels_written"] == 0
    assert b["z_comparisons"] == a["pixels_generated"]
    assert (d / "frame0004-left.png").read_bytes() != (runs["full"] / "frame0004-left.png").read_bytes()
    assert (d / "frame0005-left.png").read_bytes() == (runs["full"] / "frame0005-left.png").read_bytes()


def test_finished_run_is_left_alone(runs, tmp_path, capsys):
    d = tmp_path / "f"
    shutil.copytree(runs["full"], d)
    before = tree(d)
    rc, out, err = _main(["run", "--resume", d], capsys)
    assert rc == 0
    assert "the run finished" in out and str(d) in out
    assert tree(d) == before


def _refused(d, capsys, *extra):
    before = tree(d)
    rc, out, err = _main(["run", "--resume", d, "--embedded", *extra], capsys)
    assert rc == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("mannavisa: error: "), err
    assert tree(d) == before
    return lines[0]


def _newest(d):
    return d / "checkpoints" / "frame000004.ckpt"


def test_truncated_checkpoint_refused(runs, tmp_path, capsys):
    d = stopped_copy(runs, tmp_path)
    p = _newest(d)
    p.write_bytes(p.read_bytes()[:-1000])
    line = _refused(d, capsys)
    assert str(p) in line and "truncated" in line and "remove it to resume from frame000002.ckpt" in line
    p.write_bytes(p.read_bytes()[:20])
    assert "truncated" in _refused(d, capsys)


def test_corrupt_checkpoint_refused(runs, tmp_path, capsys):
    d = stopped_copy(runs, tmp_path)
    p = _newest(d)
    data = bytearray(p.read_bytes())
    data[len(data) // 2] ^= 0x40
    p.write_bytes(bytes(data))
    line = _refused(d, capsys)
    assert str(p) in line and "checksum" in line
    p.write_bytes(b"PK\x03\x04" + bytes(data[4:]))
    assert "not a mannavisa checkpoint" in _refused(d, capsys)


def test_checkpoint_of_another_version_refused(runs, tmp_path, capsys):
    d = stopped_copy(runs, tmp_path)
    p = _newest(d)
    data = bytearray(p.read_bytes())
    struct.pack_into(">I", data, 8, ck.FORMAT_VERSION + 1)
    p.write_bytes(bytes(data))
    line = _refused(d, capsys)
    assert str(p) in line and f"version {ck.FORMAT_VERSION + 1}" in line


def test_checkpoint_of_another_config_refused(runs, tmp_path, capsys):
    other = tmp_path / "other"
    assert cli.main(_args(other, "--embedded", "--keep-checkpoints", scene=(*SCENE, "scene.hue=200"), frames=3,
                          every=1)) == 0
    capsys.readouterr()
    d = stopped_copy(runs, tmp_path)
    p = _newest(d)
    shutil.copy(other / "checkpoints" / "frame000002.ckpt", p)
    line = _refused(d, capsys)
    assert str(p) in line and "another config" in line
    # config.toml edited, or gone
    d2 = stopped_copy(runs, tmp_path, "s2")
    (d2 / "config.toml").write_text((d2 / "config.toml").read_text().replace("hue = 30.0", "hue = 31.0"))
    assert "another config" in _refused(d2, capsys)
    (d2 / "config.toml").unlink()
    assert "config.toml is missing" in _refused(d2, capsys)


def test_nothing_to_resume(tmp_path, capsys):
    d = tmp_path / "short"
    assert cli.main(["run", "--out", str(d), "--frames", "2", "--embedded", *U.sets(*SCENE)]) == 0
    capsys.readouterr()
    assert not (d / "checkpoints").exists() and (d / "config.toml").exists()
    (d / "stats.json").unlink()                 # as if killed before the end
    assert "no checkpoint" in _refused(d, capsys)
    assert "no such directory" in _refused(tmp_path / "none", capsys)


def test_resume_options_refused(runs, tmp_path, capsys):
    d = stopped_copy(runs, tmp_path)
    assert "give no CONFIG or --set" in _refused(d, capsys, "--set", "scene.hue=3")
    assert "has 7 frames" in _refused(d, capsys, "--frames", "9")
    assert "--force" in _refused(d, capsys, "--force")
    assert "continues in" in _refused(d, capsys, "--out", str(tmp_path / "elsewhere"))
    rc, _, err = _main(_args(tmp_path / "neg", "--embedded", every=-1), capsys)
    assert rc == 2 and "--checkpoint-every" in err


def test_default_interval():
    assert ck.default_every(50) == 0 and ck.default_every(51) == 50 and ck.default_every(2000) == 50


def test_checkpoints_mark_an_earlier_run(runs, tmp_path, capsys):
    d = stopped_copy(runs, tmp_path)
    for p in d.iterdir():
        if p.is_file():
            p.unlink()
    rc, _, err = _main(_args(d, "--embedded", frames=1), capsys)
    assert rc == 2 and "holds an earlier run" in err
    rc, _, err = _main(_args(d, "--embedded", "--force", frames=1, every=0), capsys)
    assert rc == 0 and not (d / "checkpoints").exists()


@pytest.mark.slow      # the default run: test_resume_outputs (a killed --np 2 run's resume line; resumed on another count)
@pytest.mark.mpi
@needs_mpiexec
def test_resume_np2_then_np3_equals_uninterrupted(runs, tmp_path):
    """A rank SIGKILLed at frame 5 of an --np 2 run; resumed on --np 3."""
    d = tmp_path / "mpi"
    r = U.run_cli(_args(d, "--np", "2"), env=U.child_env(MANNAVISA_FAULT="kill@1@5"), timeout=240)
    assert r.returncode != 0 and "rank 1" in r.stderr, r
    assert [p.name for _, p in ck.listing(d / "checkpoints")] == ["frame000002.ckpt", "frame000004.ckpt"]
    r = U.run_cli(["run", "--resume", str(d), "--np", "3"], timeout=240)
    assert r.returncode == 0, r
    U.same_run(runs["full"], d)


@pytest.mark.slow
@pytest.mark.mpi
@needs_mpiexec
def test_resume_np3_then_embedded_after_launcher_sigterm(runs, tmp_path):
    import os
    import signal
    import subprocess
    import time
    d = tmp_path / "term"
    p = subprocess.Popen(U.cli(*_args(d, "--np", "3")), env=U.child_env(), stdout=subprocess.DEVNULL,
                         stderr=subprocess.DEVNULL)
    while p.poll() is None and not (d / "frame0005-anaglyph.png").exists():
        time.sleep(0.01)
    os.kill(p.pid, signal.SIGTERM)
    assert p.wait(60) != 0
    assert len(ck.listing(d / "checkpoints")) == 2
    r = U.run_cli(["run", "--resume", str(d), "--embedded"], timeout=240)
    assert r.returncode == 0, r
    U.same_run(runs["full"], d)


def resumed_at_3_equals_uninterrupted(name, sets, tmp_path, capsys) -> dict:
    """Run `name` 5 frames (checkpoints every 2) uninterrupted, and again
    stopped at frame 3 and resumed: the two directories must agree.
    Returns the resumed run's stats.json."""
    args = ["run", U.config(name), "--frames", "5", "--checkpoint-every", "2", *U.sets(*sets), "--embedded"]
    full, stopped = tmp_path / "full", tmp_path / "stopped"
    assert cli.main(args[:1] + ["--out", str(full)] + args[1:]) == 0
    mp = pytest.MonkeyPatch()
    mp.setenv("MANNAVISA_FAULT", "raise@0@3")
    with pytest.raises(RuntimeError, match="injected fault at frame 3"):
        cli.main(args[:1] + ["--out", str(stopped)] + args[1:])
    mp.undo()
    capsys.readouterr()
    rc, out, err = _main(["run", "--resume", stopped, "--embedded"], capsys)
    assert rc == 0, err
    U.same_run(full, stopped)
    return json.loads((stopped / "stats.json").read_text())


@pytest.mark.parametrize("name", ["showroom", "nine-materials"])
def test_resume_of_a_scene_of_objects_equals_uninterrupted(name, tmp_path, capsys):
    """Scenes of several objects (issue 13): the RM slot plans, reloads
    between material phases and the map memo span frames; a run resumed
    from its checkpoint at frame 2 ends as the uninterrupted one."""
    small = ("display.width=48", "display.height=32", "visa.rm_size=45")
    st = resumed_at_3_equals_uninterrupted(name, small, tmp_path, capsys)
    assert sum(pf["channels"][c]["rm_loads"] for pf in st["per_frame"] for c in pf["channels"]) > 0


@pytest.mark.parametrize("arch", [("system.setup=dedicated", "system.decomposition=tiles", "system.channels=4"),
                                  ("system.decomposition=depth", "system.channels=4")])
def test_resume_of_a_decomposed_stereo_run_equals_uninterrupted(arch, tmp_path, capsys):
    """The architectures (docs/architectures.md): the setup processors'
    and compositing links' totals, the per-view counts and each share's
    VISA state come back; the composed views and the anaglyph end as the
    uninterrupted run's."""
    st = resumed_at_3_equals_uninterrupted("stereo", (*SCENE, *arch), tmp_path, capsys)
    assert len(st["visa"]) == 4 and st["architecture"]["polygons"] > 0


def test_restore_replays_the_scenes_rm_plans_and_memo():
    """The scene's cross-frame RM state (slot planners, which maps each
    channel had in the last frames, the map memo) after a restore is the
    uninterrupted run's at that frame; without the replay a restored run
    only holds frame 0's."""
    cfg = load_config(U.config("nine-materials"), ["display.width=48", "display.height=32", "visa.rm_size=45"])
    a = Run(cfg, InprocTransport())
    a.frames_total = 6
    for f in range(4):
        a.frame(f)
    b = Run(cfg, InprocTransport())
    b.frames_total = 6
    b.restore(a.snapshot())
    assert b.scene._have == a.scene._have and set(b.scene._memo) == set(a.scene._memo)
    for n in a.scene.names:
        pa, pb = a.scene.planners[n], b.scene.planners[n]
        assert (pb.content, pb.bank, pb.prev_need) == (pa.content, pa.bank, pa.prev_need)
    assert max(a.scene._have[a.scene.names[0]].values()) == 3     # the maps frame 3 used, not only frame 0s
