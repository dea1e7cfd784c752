"""Fault injection on a tiny CPU run: kill -9 mid-run and mid-checkpoint, a corrupt newest
checkpoint, a reused directory, a concurrent start and bad values. Each must lose nothing:
a resumed run is bit-identical to one that was never interrupted, and a refusal is one
"error:" line, exit code 2, with nothing written.

The runs share one compiled program (the session's compilation cache, which subprocesses
inherit through JAXLOCO_COMPILATION_CACHE): every config here differs from TINY only in its
iteration budget, which is not part of the program; so a run killed in a train.py process
and resumed in this one is compared with one that ran here, to the bit.
"""

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from test_train import TINY, tiny_config

import train
from jaxloco import config as cfglib
from jaxloco.running import experiment, rundir
from jaxloco.running.checkpoint import CheckpointError
from jaxloco.running.rundir import RunDirError

REPO = Path(__file__).resolve().parents[1]
TOTAL = 8


@pytest.fixture(scope="module")
def straight(tmp_path_factory):
    """An uninterrupted run of TOTAL iterations in this process: checkpoints 4, 6, 8 (it
    keeps 3, one every 2 iterations)."""
    run_dir = tmp_path_factory.mktemp("faults") / "straight"
    experiment.run(tiny_config(f"ppo.num_iterations={TOTAL}"), run_dir, quiet=True)
    return run_dir


def _rows(run_dir):
    return [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines()]


def _same_training(a, b, upto=TOTAL, policy=True):
    """Iterations 1..upto of both runs, every learning metric equal to the bit, and (policy)
    the same exported policy."""
    ra, rb = _rows(a)[:upto], _rows(b)[:upto]
    assert [r["iteration"] for r in rb] == list(range(1, upto + 1))
    for x, y in zip(ra, rb):
        for key in x:
            if key.startswith(("train/", "episode/", "rollout/")):
                assert x[key] == y[key], (x["iteration"], key)
    if policy:
        pa, pb = np.load(a / "policy.npz"), np.load(b / "policy.npz")
        for key in pa.files:
            if key.startswith("actor/"):
                np.testing.assert_array_equal(pa[key], pb[key])


def _snapshot(path):
    """Every file under ``path`` with its bytes: to show that nothing was written."""
    return {str(f.relative_to(path)): f.read_bytes() for f in sorted(path.rglob("*"))
            if f.is_file()}


def _wait_for(predicate, proc, timeout=180.0):
    start = time.time()
    while not predicate():
        assert proc.poll() is None, f"the run ended (rc {proc.returncode}) before the kill"
        assert time.time() - start < timeout, "timed out waiting for the run"
        time.sleep(0.02)


TRAIN = [sys.executable, str(REPO / "train.py"), "--preset", "cpu"]


def _train_cli(*args):
    proc = subprocess.run([*TRAIN, *args], cwd=REPO, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return proc


def test_kill_mid_run_resumes_without_loss(straight, tmp_path):
    run_dir = tmp_path / "killed"
    with open(tmp_path / "stderr", "w") as err:
        proc = subprocess.Popen([*TRAIN, "--run-dir", str(run_dir), *TINY,
                                 "ppo.num_iterations=200"], cwd=REPO,
                                stdout=subprocess.DEVNULL, stderr=err)
        _wait_for(lambda: (run_dir / "checkpoints" / "2").is_dir(), proc)
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    assert (run_dir / "lock").is_file()  # left behind by the kill, with a dead pid in it
    newest = max(int(p.name) for p in (run_dir / "checkpoints").iterdir() if p.name.isdigit())
    assert newest < TOTAL, "the kill came too late to test a resume"

    resumed = _train_cli("--resume", str(run_dir), f"ppo.num_iterations={TOTAL}")
    assert "took over the lock of pid" in resumed.stderr
    _same_training(straight, run_dir)
    resumes = json.loads((run_dir / "config.json").read_text())["resumes"]
    assert [(r["iteration"], r["changed"]) for r in resumes] == [
        (newest, {"ppo.num_iterations": [200, TOTAL]})]
    assert experiment.load_config(run_dir).ppo.num_iterations == TOTAL
    assert not (run_dir / "lock").exists()


def test_sigterm_stops_with_a_checkpoint_and_resumes_without_loss(straight, tmp_path):
    """SIGTERM (a scheduler's preemption, ``timeout``, which sends two) ends the run after
    the training call under way as its time limit would: a checkpoint of that iteration (the
    only one here: the cadence is 1000), the export and summary.json, exit code 0 and a line
    saying how to resume; the resume is bit-identical to the run that was never stopped."""
    run_dir = tmp_path / "terminated"
    rows = lambda: len((run_dir / "metrics.jsonl").read_text().splitlines())  # noqa: E731
    with open(tmp_path / "stderr", "w") as err:
        proc = subprocess.Popen([*TRAIN, "--run-dir", str(run_dir), *TINY,
                                 "ppo.num_iterations=200", "run.checkpoint_every=1000"],
                                cwd=REPO, stdout=subprocess.DEVNULL, stderr=err)
        _wait_for(lambda: (run_dir / "metrics.jsonl").is_file() and rows() >= 3, proc)
        proc.send_signal(signal.SIGTERM)
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=120) == 0
    summary = json.loads((run_dir / "summary.json").read_text())
    done = summary["iterations"]
    assert summary["this_part"]["stopped"] == "SIGTERM" and 3 <= done < TOTAL
    assert [p.name for p in (run_dir / "checkpoints").iterdir()] == [str(done)]
    assert json.loads(str(np.load(run_dir / "policy.npz")["meta"]))["iteration"] == done
    assert f"stopped by SIGTERM after iteration {done}" in (tmp_path / "stderr").read_text()
    assert not (run_dir / "lock").exists()

    _train_cli("--resume", str(run_dir), f"ppo.num_iterations={TOTAL}")
    _same_training(straight, run_dir)
    assert json.loads((run_dir / "summary.json").read_text())["this_part"]["stopped"] == ""


def test_sigterm_requests_are_taken_only_inside_and_the_handler_comes_back():
    from jaxloco.running.loop import sigterm_requests

    before = signal.getsignal(signal.SIGTERM)
    with sigterm_requests() as terms:
        os.kill(os.getpid(), signal.SIGTERM)
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(0.05)  # a Python handler runs between bytecodes
        assert len(terms) >= 1  # the two may arrive as one
    assert signal.getsignal(signal.SIGTERM) is before
    signal.signal(signal.SIGTERM, signal.SIG_IGN)  # an ignored SIGTERM stays ignored
    try:
        with sigterm_requests():
            assert signal.getsignal(signal.SIGTERM) == signal.SIG_IGN
    finally:
        signal.signal(signal.SIGTERM, before)


KILL_IN_SAVE = """
import os, signal, sys
sys.path.insert(0, {repo!r})
import train
from jaxloco.running import checkpoint

save = checkpoint.Checkpointer.save


def killed_in_save(self, step, state):
    if step == 4:  # start the write, then die while orbax is still writing
        self.manager.save(step, args=checkpoint.ocp.args.StandardSave(self._payload(state)))
        os.kill(os.getpid(), signal.SIGKILL)
    save(self, step, state)


checkpoint.Checkpointer.save = killed_in_save
train.main({argv!r})
"""


def test_kill_mid_checkpoint_falls_back(straight, tmp_path):
    run_dir = tmp_path / "killed_in_save"
    argv = ["--preset", "cpu", "--run-dir", str(run_dir), *TINY, f"ppo.num_iterations={TOTAL}"]
    code = KILL_IN_SAVE.format(repo=str(REPO), argv=argv)
    proc = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True)
    assert proc.returncode == -signal.SIGKILL, proc.stderr[-2000:]
    names = sorted(p.name for p in (run_dir / "checkpoints").iterdir())
    assert "2" in names and "4" not in names, names  # 4 is a partial, temporary folder
    assert any("tmp" in name for name in names), names

    experiment.run(experiment.load_config(run_dir), run_dir, resume=True, quiet=True)
    _same_training(straight, run_dir)
    assert json.loads((run_dir / "config.json").read_text())["resumes"][0]["iteration"] == 2
    assert sorted(p.name for p in (run_dir / "checkpoints").iterdir()) == ["4", "6", "8"]


def _corrupt(checkpoint_dir):
    largest = max((f for f in checkpoint_dir.rglob("*") if f.is_file()),
                  key=lambda f: f.stat().st_size)
    with open(largest, "r+b") as f:
        f.truncate(largest.stat().st_size // 2)


def test_corrupt_newest_checkpoint_falls_back(straight, tmp_path, capfd):
    run_dir = tmp_path / "corrupt"
    shutil.copytree(straight, run_dir)
    _corrupt(run_dir / "checkpoints" / "8")
    capfd.readouterr()
    config = cfglib.override(experiment.load_config(run_dir), ["ppo.num_iterations=10"])
    summary = experiment.run(config, run_dir, resume=True, quiet=True)
    err = capfd.readouterr().err
    assert "warning: skipped checkpoint 8, which is corrupt" in err, err
    assert "Traceback" not in err and "Event loop is closed" not in err, err
    _same_training(straight, run_dir, policy=False)  # resumed at 6: 7 and 8 trained again
    assert [r["iteration"] for r in _rows(run_dir)] == list(range(1, 11))
    assert (run_dir / "skipped_checkpoints" / "8").is_dir()
    resume = json.loads((run_dir / "config.json").read_text())["resumes"][0]
    assert resume["iteration"] == 6 and list(resume["skipped_checkpoints"]) == ["8"]
    # summary.json covers both parts: the first part's training time is included
    assert summary["resumed_at"] == [6] and summary["iterations"] == 10
    assert summary["train_s"] == pytest.approx(_rows(straight)[5]["wall_s"]
                                               + summary["this_part"]["train_s"])

    # with every checkpoint corrupt: one line naming each, and nothing written
    for step in (6, 8, 10):
        _corrupt(run_dir / "checkpoints" / str(step))
    before = _snapshot(run_dir)
    config = cfglib.override(experiment.load_config(run_dir), ["ppo.num_iterations=12"])
    with pytest.raises(CheckpointError, match="can be resumed: checkpoints? 10") as err:
        experiment.run(config, run_dir, resume=True, quiet=True)
    message = str(err.value)
    assert "\n" not in message and "corrupt" in message and "8" in message and "6" in message
    assert _snapshot(run_dir) == before
    assert "Traceback" not in capfd.readouterr().err


def test_reused_directory_is_refused_or_overwritten(straight, tmp_path, capsys):
    run_dir = tmp_path / "reused"
    shutil.copytree(straight, run_dir)
    before = _snapshot(run_dir)
    assert train.main(["--preset", "cpu", "--run-dir", str(run_dir), *TINY, "run.seed=7"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and "already holds a run" in err[0]
    assert "--overwrite" in err[0]
    assert _snapshot(run_dir) == before

    summary = experiment.run(tiny_config("ppo.num_iterations=2"), run_dir, overwrite=True,
                             quiet=True)
    assert summary["iterations"] == 2
    assert [r["iteration"] for r in _rows(run_dir)] == [1, 2]
    assert sorted(p.name for p in (run_dir / "checkpoints").iterdir()) == ["2"]
    assert "resumes" in json.loads((run_dir / "config.json").read_text())


def test_default_names_do_not_collide(tmp_path, monkeypatch):
    monkeypatch.setattr(rundir.time, "strftime", lambda fmt: "20261214-120000")
    first = rundir.new_run_dir("h1_flat", tmp_path)
    second = rundir.new_run_dir("h1_flat", tmp_path)
    assert (first.name, second.name) == ("h1_flat-20261214-120000", "h1_flat-20261214-120000-2")
    assert first.is_dir() and second.is_dir()


def test_concurrent_start_is_refused_by_the_lock(tmp_path):
    run_dir = tmp_path / "busy"
    with rundir.claim(run_dir, fresh=True):
        holder = json.loads((run_dir / "lock").read_text())
        assert holder["pid"] == os.getpid()
        proc = subprocess.run(
            [sys.executable, str(REPO / "train.py"), "--preset", "cpu", "--run-dir",
             str(run_dir), *TINY], cwd=REPO, capture_output=True, text=True)
        assert proc.returncode == 2, proc.stderr[-2000:]
        err = proc.stderr.strip().splitlines()
        assert err[-1].startswith("error: ") and f"in use by pid {os.getpid()}" in err[-1], err
        assert [p.name for p in run_dir.iterdir()] == ["lock"]
        with pytest.raises(RunDirError, match="in use by pid"):  # a second claim in-process
            with rundir.claim(run_dir, fresh=False):
                pass
    assert not (run_dir / "lock").exists()


def test_stale_lock_of_a_dead_process_is_taken_over(tmp_path, capsys):
    run_dir = tmp_path / "stale"
    run_dir.mkdir()
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    import socket

    (run_dir / "lock").write_text(json.dumps({"pid": dead.pid, "host": socket.gethostname()}))
    with rundir.claim(run_dir, fresh=True):
        assert json.loads((run_dir / "lock").read_text())["pid"] == os.getpid()
    assert f"took over the lock of pid {dead.pid}" in capsys.readouterr().err
    (run_dir / "lock").write_text(json.dumps({"pid": 1, "host": "another-host"}))
    with pytest.raises(RunDirError, match="on host another-host .*delete"):
        with rundir.claim(run_dir, fresh=True):
            pass


FRESH_REFUSALS = [
    ("ppo.num_envs=0", "ppo.num_envs = 0 is not allowed; it must be an integer >= 1"),
    ("ppo.num_envs=-5", "ppo.num_envs = -5"),
    ("ppo.num_minibatches=3", "ppo.num_minibatches = 3 is not allowed; it must be a divisor of "
     "num_envs * unroll_length = 32"),
    ("ppo.schedule=cosine", "ppo.schedule = 'cosine' is not allowed; it must be 'adaptive' or "
     "'fixed'"),
    ("ppo.learning_rate=-1", "ppo.learning_rate = -1.0 is not allowed; it must be a number > 0"),
    ("run.keep_checkpoints=0", "run.keep_checkpoints = 0"),
    ("ppo.gamma=inf", "ppo.gamma = inf is not allowed; it must be a finite number"),
    ("env.rewards.feet_slide=nan", "env.rewards.feet_slide"),
    ("ppo.iterations_per_call=3", "ppo.num_iterations = 4 is not allowed; it must be a multiple "
     "of iterations_per_call = 3"),
    ("--env=h1_moon", "unknown env 'h1_moon'"),
]


def _refused(argv, capsys, expected):
    assert train.main(argv) == 2
    captured = capsys.readouterr()
    err = captured.err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: "), err
    assert expected in err[0], err[0]
    assert captured.out == "", captured.out  # nothing announced for a run that never starts


@pytest.mark.parametrize("argv, expected", [
    (["--preset", "bogus"], "argument --preset: invalid choice: 'bogus'"),
    (["--resume", "runs/x", "--run-dir", "runs/y"], "--resume continues its own directory"),
    (["--devices", "two"], "argument --devices: invalid int value: 'two'"),
])
def test_a_bad_flag_is_one_error_line(argv, expected, capsys):
    """train.py's flag refusals (argparse's) are one line too, without the usage block."""
    with pytest.raises(SystemExit) as stop:
        train.main(argv)
    assert stop.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and expected in err[0], err


@pytest.mark.parametrize("bad, expected", FRESH_REFUSALS)
def test_bad_value_is_one_error_line_and_writes_nothing(bad, expected, tmp_path, capsys):
    run_dir = tmp_path / "never"
    _refused(["--preset", "cpu", "--run-dir", str(run_dir), *TINY, bad], capsys, expected)
    assert not run_dir.exists()


@pytest.mark.parametrize("env, bad, expected", [
    ("g1_push_cart", "env.hierarchy.walker=/nowhere/walker.npz",
     "env g1_push_cart: no policy file at /nowhere/walker.npz"),
    ("g1_carry_box", "env.hierarchy.walker=policies/h1_flat.npz",
     "trained on robot 'h1', not on 'g1'"),
    ("g1_open_door", "env.physics.colliders=", "needs env.physics.colliders to include hands"),
])
def test_an_env_that_cannot_be_built_is_one_error_line(env, bad, expected, tmp_path, capsys):
    run_dir = tmp_path / "never"
    _refused(["--env", env, "--preset", "cpu", "--run-dir", str(run_dir), *TINY, bad], capsys,
             expected)
    assert not run_dir.exists()


@pytest.fixture
def resumable(straight, tmp_path):
    run_dir = tmp_path / "resumable"
    shutil.copytree(straight, run_dir)
    return run_dir


@pytest.mark.parametrize("args, expected", [
    (["ppo.unroll_length=8"], "ppo.unroll_length cannot change on resume (4 -> 8)"),
    (["ppo.num_envs=16", "ppo.num_iterations=10"], "ppo.num_envs cannot change on resume"),
    (["env.rewards.feet_slide=-1", "ppo.num_iterations=10"], "env.rewards.feet_slide"),
    (["--env", "h1_rough"], "--env h1_rough: "),
    ([], "ppo.num_iterations = 8: the run's latest checkpoint is at iteration 8"),
    (["ppo.num_iterations=10", "run.checkpoint_every=0"], "run.checkpoint_every = 0"),
])
def test_resume_refuses_what_it_may_not_change(args, expected, resumable, capsys):
    before = _snapshot(resumable)
    _refused(["--resume", str(resumable), *args], capsys, expected)
    assert _snapshot(resumable) == before


def test_resume_without_a_checkpoint_or_a_run(resumable, tmp_path, capsys):
    shutil.rmtree(resumable / "checkpoints")
    before = _snapshot(resumable)
    _refused(["--resume", str(resumable), "ppo.num_iterations=10"], capsys,
             "has no checkpoint to resume from")
    assert _snapshot(resumable) == before
    _refused(["--resume", str(tmp_path / "nowhere")], capsys, "is not a run directory")
    assert not (tmp_path / "nowhere").exists()


def test_print_config_is_json_alone():
    """In a fresh process, so that import-time notes (mujoco.mjx prints some) are seen."""
    proc = subprocess.run([sys.executable, str(REPO / "train.py"), "--print-config", *TINY],
                          cwd=REPO, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert json.loads(proc.stdout)["ppo"]["num_envs"] == 8
    assert "No GPU found" in proc.stderr  # the preset note goes to stderr
    # mujoco-mjx's notes that its optional Warp backend is absent are dropped
    assert "Failed to import" not in proc.stderr, proc.stderr


def test_print_config_refuses_what_training_would(capsys):
    """--print-config builds the env (no compile) and so refuses a config that training
    would: here, a hierarchical walker file that is not there."""
    _refused(["--env", "g1_push_cart", "--preset", "cpu", "--print-config",
              "env.hierarchy.walker=nowhere.npz"],
             capsys, "no policy file at nowhere.npz")
    assert capsys.readouterr().out == ""


def test_overwrite_replaces_only_a_run_and_a_file_is_no_run_dir(tmp_path):
    """--overwrite empties a run directory, never a directory of other files (a typo such as
    --run-dir . would empty the checkout); a file given as --run-dir is one error line."""
    other = tmp_path / "notes"
    other.mkdir()
    (other / "keep.txt").write_text("mine")
    with pytest.raises(RunDirError, match="holds files but no run"):
        with rundir.claim(other, fresh=True, overwrite=True):
            pass
    assert sorted(p.name for p in other.iterdir()) == ["keep.txt"]
    (other / "config.json").write_text("{}")     # a run's directory is emptied
    with rundir.claim(other, fresh=True, overwrite=True):
        assert [p.name for p in other.iterdir()] == ["lock"]
    afile = tmp_path / "README.md"
    afile.write_text("x")
    with pytest.raises(RunDirError, match="cannot be a run directory"):
        with rundir.claim(afile, fresh=True):
            pass
    assert afile.read_text() == "x"


def test_run_dir_is_refused_before_the_env_is_built(tmp_path, monkeypatch):
    """A taken --run-dir is refused at once, not after the minutes of building the env."""
    taken = tmp_path / "run"
    taken.mkdir()
    (taken / "config.json").write_text("{}")

    def build(_config):
        raise AssertionError("the env was built before the run directory was checked")

    monkeypatch.setattr(experiment, "build_env", build)
    monkeypatch.setattr(experiment, "_BUILT", {})  # nothing built earlier to reuse either
    config = tiny_config()
    with pytest.raises(RunDirError, match="already holds a run"):
        experiment.run(config, taken)
    assert sorted(p.name for p in taken.iterdir()) == ["config.json"]
    with pytest.raises(RunDirError, match="cannot be a run directory"):
        experiment.run(config, taken / "config.json")
    with pytest.raises(RunDirError, match="config.json is not a folder"):
        experiment.run(config, taken / "config.json" / "run")
    with rundir.claim(tmp_path / "busy", fresh=True):   # held by a live process (this one)
        (tmp_path / "busy" / "config.json").write_text("{}")
        for resume in (False, True):
            with pytest.raises(RunDirError, match="is in use by pid"):
                rundir.check(tmp_path / "busy", fresh=not resume, overwrite=True)
    assert rundir.check(tmp_path / "busy", fresh=False) == []   # released


@pytest.mark.parametrize("args, expected", [
    (["--episodes", "0"], "--episodes 0: needs at least 1"),
    (["--seconds", "-3"], "needs a positive episode length"),
    (["--env", "g1_flat", "--backend", "mujoco"], "drives robot 'h1', g1_flat simulates 'g1'"),
    (["ppo.learning_rate=1"], "override 'ppo.learning_rate=1': only env.KEY=VALUE"),
    (["env.noise.enabled=true", "--backend", "mujoco"], "--backend mujoco runs the stock model"),
    (["env.randomization.massive=1"], "unknown config field 'env.randomization.massive'"),
    (["env.physics.colliders=elbows"], "robot h1 has no collider sets ['elbows']"),
    (["env.ctrl_dt=0.01"], "trained at a control period of 0.02 s, h1_flat steps at 0.01 s"),
    (["--scene", "boxes"], "--scene boxes needs --backend mujoco"),
    (["--backend", "mujoco", "--scene", "boxes"], "tiles of boxes need a task with terrain"),
    (["--stage", "0"], "--stage is for the loco-manipulation tasks; h1_flat has no stages"),
    (["--policy", str(REPO / "policies" / "h1_rough.npz"), "--backend", "mujoco", "--scene",
      "boxes", "--terrain-types", "wave"], "not ['wave'] (h1_rough: --scene boxes,"),
    (["--policy", str(REPO / "policies" / "h1_rough.npz"), "--backend", "mujoco", "--scene",
      "boxes", "--levels", "10"], "terrain levels [10] outside 0..9"),
])
def test_eval_refuses_bad_input_in_one_line(args, expected, capsys):
    """eval.py: a bad episode count or length, a native run of one robot's policy on another
    robot's task (the native scene would be the policy's robot), and overrides that are not
    of the env, are for the native run, or name no field, are refused."""
    import eval as eval_cli

    try:
        code = eval_cli.main(["--policy", str(REPO / "policies" / "h1_flat.npz"), *args])
    except SystemExit as stop:   # argparse's refusals
        code = stop.code
    assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and expected in err[0], err


def test_eval_overrides_reach_the_evaluated_env(monkeypatch, tmp_path):
    """eval.py env.KEY=VALUE: the MJX env it evaluates in has the overridden values, on top of
    the policy file's recorded physics, and over what the evaluation fixes itself (noise)."""
    import eval as eval_cli
    from jaxloco.evaluation import evaluate as ev
    from jaxloco.tasks import get_task

    with np.load(REPO / "policies" / "h1_flat.npz") as f:
        arrays = {k: f[k] for k in f.files}
    meta = json.loads(str(arrays["meta"]))
    meta["physics"] = {**cfglib.to_dict(get_task("h1_flat").config().physics),
                       "joint_frictionloss": 0.07}
    arrays["meta"] = np.array(json.dumps(meta))
    policy = tmp_path / "policy.npz"
    np.savez(policy, **arrays)
    seen = {}

    class Stop(Exception):
        pass

    def capture(env, *args, **kwargs):
        seen["config"] = env.config
        raise Stop

    monkeypatch.setattr(ev, "evaluate", capture)
    default = ev.trained_config(get_task("h1_flat"), {}, "h1_flat")
    assert not default.randomization_enabled and default.physics.joint_frictionloss != 0.07
    with pytest.raises(Stop):
        eval_cli.main(["--policy", str(policy), "env.randomization_enabled=true",
                       "env.noise.enabled=true"])
    config = seen["config"]
    assert config.randomization_enabled and config.noise.enabled
    assert config.physics.joint_frictionloss == 0.07   # the file's, kept
    with pytest.raises(Stop):
        eval_cli.main(["--policy", str(policy), "env.physics.joint_frictionloss=0.2"])
    assert seen["config"].physics.joint_frictionloss == 0.2 and not seen["config"].noise.enabled
