"""Resume ends with every output an uninterrupted run has (issue 26):
frames, stats.json (but for wall time and process count), config.toml,
animation-*.png and trace.json byte for byte, with the interrupted run's
--animate, --trace and --trace-frames taken from its directory, on another
process count than the interrupted run's; the resumed run says which
checkpoint and frame it continues from; a run that stops says how to
resume it; a finished run removes its checkpoints unless
--keep-checkpoints."""
from __future__ import annotations

import json
import shutil

import pytest

import runutil as U
from mannavisa import cli
from mannavisa.system import checkpoint as ck
from test_checkpoint import FRAMES, _args, needs_mpiexec


def _stopped(tmp_path, name, *opts):
    """A run of 7 frames (checkpoints at 2, 4) stopped at frame 5."""
    d = tmp_path / name
    mp = pytest.MonkeyPatch()
    mp.setenv("MANNAVISA_FAULT", "raise@0@5")
    with pytest.raises(RuntimeError, match="injected fault at frame 5"):
        cli.main(_args(d, "--embedded", *opts))
    mp.undo()
    assert [p.name for _, p in ck.listing(d / "checkpoints")] == ["frame000002.ckpt", "frame000004.ckpt"]
    assert not (d / "stats.json").exists() and not (d / "trace.json").exists()
    return d


@pytest.fixture(scope="module")
def full(tmp_path_factory):
    """Uninterrupted embedded runs: traced whole, and traced 1:6."""
    d = tmp_path_factory.mktemp("full")
    out = {}
    for name, opts in (("all", ("--animate", "--trace")), ("part", ("--trace-frames", "1:6"))):
        assert cli.main(_args(d / name, "--embedded", *opts)) == 0
        assert not (d / name / "checkpoints").exists()        # removed: the run finished
        out[name] = d / name
    return out


def _check_outputs(full_dir, d):
    U.same_run(full_dir, d)
    names = {p.name for p in d.iterdir() if p.is_file()}
    assert "trace.json" in names and "stats.json" in names
    tr = json.loads((d / "trace.json").read_text())
    frames = {e["name"] for e in tr["traceEvents"] if e.get("ph") == "X" and e["name"].startswith("frame ")}
    return tr, frames, names


@needs_mpiexec
@pytest.mark.mpi
def test_resume_on_another_process_count_keeps_every_output(full, tmp_path):
    d = _stopped(tmp_path, "s", "--animate", "--trace")
    # no option given again: they come from d
    r = U.run_cli(["run", "--resume", str(d), "--np", "2"], timeout=240)
    assert r.returncode == 0, r.stderr
    assert f"mannavisa: note: resuming {d} from checkpoints/frame000004.ckpt: frames 4-6 of 7 " \
           "(frames 0-3 are on disk)" in r.stderr, r.stderr
    tr, frames, names = _check_outputs(full["all"], d)
    assert tr["otherData"]["frames"] == [0, FRAMES]
    assert frames == {f"frame {f}" for f in range(FRAMES)}        # the frames before the checkpoint too
    assert {"animation-left.png", "animation-right.png", "animation-anaglyph.png"} <= names
    assert not (d / "checkpoints").exists()


def test_resume_embedded_keeps_the_partial_trace(full, tmp_path, capsys):
    d = _stopped(tmp_path, "p", "--trace-frames", "1:6")
    capsys.readouterr()
    assert cli.main(["run", "--resume", str(d), "--embedded", "--keep-checkpoints"]) == 0
    err = capsys.readouterr().err
    assert "resuming" in err and "frame000004.ckpt" in err
    tr, frames, _ = _check_outputs(full["part"], d)
    assert tr["otherData"]["frames"] == [1, 6] and frames == {f"frame {f}" for f in range(1, 6)}
    assert (d / "checkpoints").is_dir()                          # asked to keep them


def test_resume_refuses_other_output_options(tmp_path, capsys):
    d = _stopped(tmp_path, "o", "--trace")
    capsys.readouterr()
    for extra, needle in ((["--trace-frames", "2:4"], "--trace-frames: the run in"),
                          (["--animate"], "--animate: the run in")):
        d2 = tmp_path / f"c{len(extra)}{extra[0]}"
        shutil.copytree(d, d2)
        rc = cli.main(["run", "--resume", str(d2), "--embedded", *extra])
        err = capsys.readouterr().err
        assert rc == 2 and needle in err and "started with" in err and "Traceback" not in err, err
        assert not (d2 / "stats.json").exists()


@pytest.mark.slow      # two killed jobs; the default run: the interrupt's resume line, below, and a resume on another count
@needs_mpiexec
@pytest.mark.mpi
def test_a_stopped_run_says_how_to_resume(tmp_path):
    d = tmp_path / "k"
    r = U.run_cli(_args(d, "--np", "2"), env=U.child_env(MANNAVISA_FAULT="kill@1@5"), timeout=240)
    assert r.returncode != 0
    assert f"continue it with `mannavisa run --resume {d}` (from frame000004.ckpt: frame 4)" in r.stderr, r.stderr
    d2 = tmp_path / "k0"
    r = U.run_cli(_args(d2, "--np", "2", every=0), env=U.child_env(MANNAVISA_FAULT="kill@1@1"), timeout=240)
    # nothing to resume from: the failure keeps its one error line
    assert r.returncode != 0 and "--resume" not in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr


def test_interrupt_message_gives_the_resume_command(tmp_path, capsys, monkeypatch):
    """Ctrl-C in an --embedded run (KeyboardInterrupt in the frame loop)."""
    import mannavisa.system.run as runmod
    real = runmod.Run.frame

    def frame(self, f, out_dir):
        if f == 5:
            raise KeyboardInterrupt
        return real(self, f, out_dir)
    monkeypatch.setattr(runmod.Run, "frame", frame)
    d = tmp_path / "i"
    assert cli.main(_args(d, "--embedded")) == 130
    err = capsys.readouterr().err
    assert f"mannavisa: interrupted: continue it with `mannavisa run --resume {d}`" in err, err
