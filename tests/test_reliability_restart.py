"""Crashes lose nothing, restarts are exact (issue 8).

The run is the embedded curved chute on a coarse grid (81 x 37 points of 0.1 m, the paper's
8 m x 3.6 m domain, about 390 steps, half a second on the CPU) in float64, with a snapshot
every 0.1 s holding depth, velocities and momenta. An uninterrupted run is the reference; a
run stopped by SIGINT / SIGTERM / kill -9 (at any instant: also in the middle of writing a
checkpoint) or by the NaN watchdog and then resumed with --resume must give bitwise the same
snapshots, hazard maps, step count and time (np.array_equal).

Subprocess runs are slowed by a sleep in the progress callback (numerics untouched) so that
the test can signal them mid-run after their first checkpoint has appeared.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
import rasterio

from warpflow import checkpoint as ck
from warpflow.cli import main
from warpflow.snapshots import read_snapshots

REPO = Path(__file__).resolve().parents[1]
MAPS = ("deposit_depth", "max_depth", "max_speed", "arrival_time")
DEMO = ["--precision", "float64", "--progress", "never",
        "--set", "terrain.nx=81", "--set", "terrain.ny=37", "--set", "terrain.dx=0.1",
        "--set", "output.interval=0.1",
        "--set", "output.fields=[depth,velocity_x,velocity_y,momentum_x,momentum_y]",
        "--set", f"output.maps=[{','.join(MAPS)}]",
        "--set", "run.checkpoint_wall_interval=0"]


def demo(out: Path, *extra: str) -> list[str]:
    return ["demo", "-o", str(out), *DEMO, *extra]


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> Path:
    """The uninterrupted run (no checkpoints)."""
    out = tmp_path_factory.mktemp("reference") / "out"
    assert main(demo(out)) == 0
    return out


def read_maps(out: Path) -> dict[str, np.ndarray]:
    maps = {}
    for name in MAPS:
        with rasterio.open(out / f"{name}.tif") as src:
            maps[name] = src.read(1)
    return maps


def assert_same_run(out: Path, reference: Path) -> None:
    """Bitwise the same snapshots (times, steps, every field), maps and summary numbers."""
    a, b = read_snapshots(out / "snapshots.h5"), read_snapshots(reference / "snapshots.h5")
    assert len(a) == len(b) == 17  # t = 0, every 0.1 s, and the paper times 1.009638, 1.413493 s
    assert np.array_equal(a.times, b.times) and np.array_equal(a.steps, b.steps)
    for x, y in zip(a, b):
        assert sorted(x.fields) == sorted(y.fields) == sorted(
            ["depth", "velocity_x", "velocity_y", "momentum_x", "momentum_y"])
        for name in x.fields:
            assert np.array_equal(x.fields[name], y.fields[name]), f"snapshot {x.index} ({x.time} s): {name} differs"
    final = a[-1]
    assert final.time == b.times[-1] and final.fields["depth"].max() > 0
    for name, array in read_maps(reference).items():
        assert np.array_equal(read_maps(out)[name], array, equal_nan=True), f"{name}.tif differs"
    sa, sb = (json.loads((d / "summary.json").read_text()) for d in (out, reference))
    for key in ("steps", "simulated_time", "final_volume", "released_volume"):
        assert sa[key] == sb[key], key
    assert not (out / "checkpoints").exists(), "a complete run keeps no checkpoints"


def assert_unfinished(out: Path) -> None:
    assert not (out / "summary.json").exists()
    snaps = read_snapshots(out / "snapshots.h5")  # still readable
    newest = ck.latest_checkpoint(out / "checkpoints")
    assert newest is not None and 0 < newest.step
    assert newest.snapshot_count <= len(snaps)


# ---------------------------------------------------------------------- determinism


def test_same_inputs_give_identical_outputs(tmp_path, reference):
    assert main(demo(tmp_path / "again")) == 0
    assert_same_run(tmp_path / "again", reference)


def test_checkpoints_do_not_change_the_run(tmp_path, reference):
    """Checkpoints every 0.05 s, of which only 2 are kept and all are removed at the end."""
    assert main(demo(tmp_path / "out", "--set", "run.checkpoint_interval=0.05")) == 0
    assert_same_run(tmp_path / "out", reference)


def test_restore_state_continues_bitwise(tmp_path):
    """Python API: checkpoint_state at step 150, through a checkpoint file, restored into a new
    Simulation, continues to the same raw solver arrays as the uninterrupted run."""
    from warpflow.scene import default_scene
    from warpflow.simulation import Simulation

    scene = default_scene().replace(**{"terrain.nx": 81, "terrain.ny": 37, "terrain.dx": 0.1,
                                       "numerics.precision": "float64"})
    whole = Simulation(scene)
    whole.solver.track_maxima(1e-4)
    whole.run(max_steps=150)
    state = whole.checkpoint_state()
    path = ck.write_checkpoint(tmp_path / "ckpt_000150.npz", state["solver"],
                               {k: state[k] for k in ("step", "time", "wall_time", "released_volume")},
                               scene.to_toml())
    restored = ck.read_checkpoint(path)
    assert restored.scene_text == scene.to_toml() and restored.meta["format_version"] == ck.FORMAT_VERSION
    whole.run()
    resumed = Simulation(scene)
    resumed.solver.track_maxima(1e-4)
    resumed.restore_state(restored.state)
    assert resumed.step == 150 and resumed.time == state["time"]
    resumed.run()
    assert resumed.step == whole.step and resumed.time == whole.time
    expected, got = whole.solver.checkpoint(), resumed.solver.checkpoint()
    assert sorted(got) == sorted(expected)
    for name in expected:
        assert np.array_equal(got[name], expected[name]), name


# ---------------------------------------------------------------------- signals and kills

SLOW_RUN = textwrap.dedent("""
    import os, signal, sys, time
    import warpflow.progress as progress
    update = progress.ProgressBar.update
    def slow_update(self, t, step):
        time.sleep(0.005)  # wall time only: the numerics do not see it
        return update(self, t, step)
    progress.ProgressBar.update = slow_update
    if os.environ.get("KILL_IN_REPLACE"):  # SIGKILL between fsync and rename of the 2nd checkpoint
        replace, seen = os.replace, []
        def dying_replace(src, dst):
            if os.path.basename(dst).startswith("ckpt_"):
                seen.append(dst)
                if len(seen) == 2:
                    os.kill(os.getpid(), signal.SIGKILL)
            return replace(src, dst)
        os.replace = dying_replace
    from warpflow.cli import main
    sys.exit(main(sys.argv[1:]))
""")


def start_slow_run(out: Path, tmp_path: Path, *extra: str, env: dict | None = None) -> subprocess.Popen:
    log = open(tmp_path / "run.log", "w")
    return subprocess.Popen([sys.executable, "-c", SLOW_RUN, *demo(out, "--set", "run.checkpoint_interval=0.1",
                                                                    *extra)],
                            stdout=log, stderr=subprocess.STDOUT, cwd=REPO, env={**os.environ, **(env or {})})


def wait_for_checkpoint(proc: subprocess.Popen, out: Path, timeout: float = 120.0) -> None:
    deadline = time.monotonic() + timeout
    while not ck.list_checkpoints(out / "checkpoints"):
        assert proc.poll() is None, f"the run ended (status {proc.returncode}) before its first checkpoint"
        assert time.monotonic() < deadline, "no checkpoint appeared"
        time.sleep(0.01)


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_signal_stops_after_a_step_and_resume_is_exact(tmp_path, reference, signum):
    out = tmp_path / "out"
    proc = start_slow_run(out, tmp_path)
    wait_for_checkpoint(proc, out)
    proc.send_signal(signum)
    assert proc.wait(timeout=120) == 128 + signum
    log = " ".join((tmp_path / "run.log").read_text().split())
    name = signal.Signals(signum).name
    assert "Traceback" not in log
    assert f"warpflow: interrupted by {name} at t = " in log
    assert "the run is unfinished (no summary.json)" in log
    assert f"Resume with: warpflow demo -o {out} --precision float64" in log and log.endswith("--resume")
    stopped = ck.latest_checkpoint(out / "checkpoints")
    assert f"checkpoint written to '{stopped.path}'" in log
    # the stop checkpoint, or the periodic one when the signal came during that very step
    assert stopped.meta["reason"] in (f"interrupted by {name}", "periodic")
    assert all((out / f"{m}.tif").exists() for m in MAPS), "the maps so far are written"
    assert_unfinished(out)
    assert len(read_snapshots(out / "snapshots.h5")) == stopped.snapshot_count

    assert main(demo(out, "--set", "run.checkpoint_interval=0.1", "--resume")) == 0
    assert_same_run(out, reference)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["extra"]["resumed_from"]["step"] == stopped.step


def test_resume_after_kill_9(tmp_path, reference):
    out = tmp_path / "out"
    proc = start_slow_run(out, tmp_path)
    wait_for_checkpoint(proc, out)
    proc.kill()
    assert proc.wait(timeout=60) == -signal.SIGKILL
    assert_unfinished(out)
    assert main(demo(out, "--set", "run.checkpoint_interval=0.1", "--resume")) == 0
    assert_same_run(out, reference)


def test_kill_while_writing_a_checkpoint_keeps_the_previous_one(tmp_path, reference):
    out = tmp_path / "out"
    proc = start_slow_run(out, tmp_path, env={"KILL_IN_REPLACE": "1"})
    assert proc.wait(timeout=120) == -signal.SIGKILL
    names = sorted(p.name for p in (out / "checkpoints").iterdir())
    assert len(names) == 2 and names[0].startswith(".ckpt_") and names[0].endswith(".tmp"), names
    first = ck.read_checkpoint(out / "checkpoints" / names[1])  # whole, and what --resume takes
    assert ck.latest_checkpoint(out / "checkpoints").path == first.path
    assert main(demo(out, "--set", "run.checkpoint_interval=0.1", "--resume")) == 0
    assert_same_run(out, reference)


def test_interrupt_in_process_and_what_resume_refuses(tmp_path, reference, capsys, monkeypatch):
    """SIGINT to this very process at step 100 (the handler is the CLI's), then --resume with a
    different precision / grid (refused), a changed parameter (a warning) and the same scene."""
    import warpflow.progress as progress

    update = progress.ProgressBar.update

    def interrupting_update(self, t, step):
        if step == 100:
            os.kill(os.getpid(), signal.SIGINT)
        return update(self, t, step)

    out = tmp_path / "out"
    monkeypatch.setattr(progress.ProgressBar, "update", interrupting_update)
    assert main(demo(out)) == 130
    monkeypatch.setattr(progress.ProgressBar, "update", update)
    err = " ".join(capsys.readouterr().err.split())
    assert "interrupted by SIGINT at t = " in err and "(step 100 of the run" in err
    assert_unfinished(out)
    saved = copy_of(out, tmp_path / "saved")

    def refused(*extra, needles, where=out, complete=False):
        rc = main([*demo(where, "--resume"), *extra])
        message = " ".join(capsys.readouterr().err.split())
        assert rc == 2 and "Traceback" not in message, message
        for needle in needles:
            assert needle in message, message
        assert (where / "summary.json").exists() == complete

    refused("--precision", "float32", needles=["was written in float64 but this run is in float32",
                                               "allowed: the same numerics.precision"])
    refused("--set", "terrain.nx=61", needles=["was written by a different scene: terrain.nx = 61 (was 81)",
                                               "allowed: resume with the same [terrain] and physics.model"])
    refused("--set", "physics.model=fluid", needles=["was written by a different scene: physics.model = 'fluid' "
                                                     "(was 'granular')"])
    assert main(demo(out, "--resume")) == 0
    assert_same_run(out, reference)
    capsys.readouterr()
    refused(needles=[f"'{out}' holds a complete run", "there is nothing to resume"], complete=True)
    refused(where=tmp_path / "empty", needles=["there is no checkpoint to resume from in",
                                                    "run without --resume to start again"])

    assert main(demo(saved, "--resume", "--set", "physics.basal_friction_angle=24")) == 0
    err = " ".join(capsys.readouterr().err.split())
    assert "warning: resuming with a changed scene: physics.basal_friction_angle = 24.0 (was 23.0)" in err


def test_a_second_signal_stops_at_once(tmp_path, capsys, monkeypatch):
    import warpflow.progress as progress

    update = progress.ProgressBar.update

    def impatient_update(self, t, step):
        if step == 50:
            os.kill(os.getpid(), signal.SIGINT)
            os.kill(os.getpid(), signal.SIGINT)
        return update(self, t, step)

    before = signal.getsignal(signal.SIGINT)
    monkeypatch.setattr(progress.ProgressBar, "update", impatient_update)
    out = tmp_path / "out"
    assert main(demo(out)) == 130
    assert signal.getsignal(signal.SIGINT) is before, "the CLI's handlers are removed after the run"
    err = " ".join(capsys.readouterr().err.split())
    assert "Traceback" not in err
    assert "warpflow: error: interrupted by SIGINT at once" in err and "no new checkpoint was written" in err
    assert not (out / "summary.json").exists() and not (out / "checkpoints").exists()
    written = read_snapshots(out / "snapshots.h5")  # those before step 50, intact
    assert len(written) >= 2 and all(np.isfinite(snap.fields["depth"]).all() for snap in written)


def copy_of(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst)
    return dst


# ---------------------------------------------------------------------- the NaN watchdog


def test_watchdog_saves_the_last_good_state(tmp_path, reference, capsys, monkeypatch):
    """A NaN injected after step 150 is found by the check at step 160 (every 20 steps): exit 2
    naming time, step, cell and field, the state of step 140 saved; resuming from it (without
    the injection) finishes bitwise like the reference."""
    from warpflow.solver import GHOST, SinglePhaseSolver

    advance = SinglePhaseSolver.advance

    def poisoned_advance(self, t_target, max_steps=1 << 30):
        done = advance(self, t_target, max_steps)
        if self.steps == 150:
            q = self.state["q"].numpy().copy()
            q[GHOST + 18, GHOST + 30] = np.nan
            self.state["q"].assign(self.wp.array(q, dtype=self.real, device=self.device))
        return done

    out = tmp_path / "out"
    monkeypatch.setattr(SinglePhaseSolver, "advance", poisoned_advance)
    rc = main(demo(out, "--set", "run.nan_check_interval=20"))
    monkeypatch.setattr(SinglePhaseSolver, "advance", advance)
    err = " ".join(capsys.readouterr().err.split())
    assert rc == 2 and "Traceback" not in err, err
    assert "warpflow: error: non-finite q at t = " in err and ", step 160, cell [j=" in err
    saved = out / "checkpoints" / "ckpt_000140.npz"
    assert f"The last good state (t = " in err and f"step 140) is saved in '{saved}'" in err
    assert "continue from it with --resume" in err
    assert not (out / "summary.json").exists()
    good = ck.read_checkpoint(saved)
    assert good.step == 140 and all(np.isfinite(a).all() for a in good.solver.values())
    written = read_snapshots(out / "snapshots.h5")
    assert good.snapshot_count == int(np.sum(written.times <= good.time)) < len(written)

    assert main(demo(out, "--set", "run.nan_check_interval=20", "--resume")) == 0
    assert_same_run(out, reference)


# ---------------------------------------------------------------------- the pieces


def test_checkpoint_schedule_never_shortens_dt_and_fires_after_each_interval():
    clock = [0.0]
    s = ck.CheckpointSchedule(0.1, wall_interval=5.0, clock=lambda: clock[0])
    assert s.next_time(0.0) == float("inf")
    fired = [t for t in (0.0, 0.04, 0.099999999999, 0.13, 0.17, 0.21, 0.45) if s.due(0, t)]
    assert fired == [0.099999999999, 0.21, 0.45]
    s.reset(0.45)
    assert not s.due(0, 0.47) and s.due(0, 0.5)
    clock[0] = 6.0  # wall interval passed
    assert s.due(0, 0.51) and not s.due(0, 0.52)
    assert not ck.CheckpointSchedule(0.0, 0.0).due(0, 10.0)


def test_checkpointer_keeps_the_newest_and_skips_a_damaged_one(tmp_path):
    d = tmp_path / "checkpoints"
    d.mkdir()
    for step in (10, 20, 30):
        ck.write_checkpoint(ck.checkpoint_path(d, step), {"x": np.arange(3.0) + step},
                            {"step": step, "time": step / 10, "released_volume": 1.0}, "")
    (d / ".ckpt_000040.npz.abc.tmp").write_bytes(b"half")  # a write that was killed
    assert [p.name for p in ck.list_checkpoints(d)] == ["ckpt_000010.npz", "ckpt_000020.npz", "ckpt_000030.npz"]
    assert [p.name for p in ck.prune_checkpoints(d, keep=2)] == ["ckpt_000010.npz"]
    ck.checkpoint_path(d, 30).write_bytes(b"PK\x03\x04 damaged")
    warnings = []
    newest = ck.latest_checkpoint(d, warn=warnings.append)
    assert newest.step == 20 and np.array_equal(newest.solver["x"], np.arange(3.0) + 20)
    assert len(warnings) == 1 and "ckpt_000030.npz' cannot be read" in warnings[0]
    with pytest.raises(ck.CheckpointError, match="cannot be read"):
        ck.read_checkpoint(ck.checkpoint_path(d, 30))
    assert ck.remove_checkpoints(d) == 2 and not d.exists()


@pytest.mark.parametrize("model", ["granular", "full"])
def test_restore_state_in_place_continues_as_a_new_simulation(model):
    """A run rewound in place (restore_state into the Simulation that checkpointed and then ran
    on) continues exactly as a new Simulation given the same checkpoint. The cells just outside
    the active region, which the stencils read, once kept what the later steps had left in the
    other Runge-Kutta buffers (full model: up to 1e-4 at the front in the first step)."""
    from warpflow.scene import default_scene
    from warpflow.simulation import Simulation

    scene = default_scene().replace(**{"terrain.nx": 81, "terrain.ny": 37, "terrain.dx": 0.1,
                                       "physics.model": model, "numerics.active_region": True})
    rewound = Simulation(scene)
    rewound.run(max_steps=40)
    state = rewound.checkpoint_state()
    rewound.run(max_steps=400)
    rewound.restore_state(state)
    rewound.run(max_steps=100)
    fresh = Simulation(scene)
    fresh.restore_state(state)
    fresh.run(max_steps=100)
    expected, got = fresh.solver.checkpoint(), rewound.solver.checkpoint()
    for name in expected:
        assert np.array_equal(got[name], expected[name]), name
