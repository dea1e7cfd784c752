"""A tiny training run on CPU: metrics, checkpoints, exact resume, export and numpy parity."""

import json
import shutil
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxloco import config as cfglib
from jaxloco.running import experiment
from jaxloco.running.checkpoint import CheckpointError
from jaxloco.deployment.numpy_policy import NumpyPolicy, PolicyFileError
from jaxloco.learning.ppo import policy_apply

# 0.1 s (5-step) episodes: every iteration ends some and auto-resets them, so the training,
# resume and fault tests compare episode statistics and states across resets too.
TINY = ("ppo.num_envs=8", "ppo.unroll_length=4", "ppo.num_iterations=4",
        "ppo.iterations_per_call=2", "ppo.num_minibatches=2", "ppo.num_epochs=2",
        "ppo.actor_hidden=(32,16)", "ppo.critic_hidden=(32,16)", "run.checkpoint_every=2",
        "env.episode_length_s=0.1")


def tiny_config(*extra):
    return cfglib.override(experiment.default_config("h1_flat"), TINY + extra)


@pytest.fixture(scope="module")
def straight_run(tmp_path_factory):
    run_dir = tmp_path_factory.mktemp("straight")
    summary = experiment.run(tiny_config(), run_dir, quiet=True)
    return run_dir, summary


def _rows(run_dir):
    return [json.loads(l) for l in (run_dir / "metrics.jsonl").read_text().splitlines()]


def test_run_writes_everything(straight_run):
    run_dir, summary = straight_run
    for name in ("config.json", "metrics.jsonl", "policy.npz", "summary.json", "curves.png"):
        assert (run_dir / name).is_file(), name
    rows = _rows(run_dir)
    assert [r["iteration"] for r in rows] == [1, 2, 3, 4]
    assert rows[-1]["env_steps"] == 4 * 8 * 4
    for key in ("train/policy_loss", "train/kl", "episode/count", "rollout/lin_vel_error",
                "perf/env_steps_per_s"):
        assert key in rows[-1]
    assert all(r["episode/count"] > 0 for r in rows)  # episodes ended in every iteration
    for row in rows:  # episode statistics exactly where an episode ended
        ended = row["episode/count"] > 0
        for key in ("episode/return", "episode/fall_rate", "episode/reward/track_lin_vel_xy_exp"):
            assert (key in row) == ended
    assert all(np.isfinite(v) for v in rows[-1].values())
    assert sorted(p.name for p in (run_dir / "checkpoints").iterdir()) == ["2", "4"]
    saved = experiment.load_config(run_dir)
    assert saved == tiny_config()


def test_a_compressed_log_reads_and_plots_as_the_plain_one(straight_run, tmp_path):
    """A results folder keeps metrics.jsonl.gz: the log reader and the curves take it where no
    plain metrics.jsonl is there, and a folder with neither is a one-line error."""
    import gzip

    from jaxloco.running import plots
    from jaxloco.running.metrics import log_path, read_rows

    run_dir = straight_run[0]
    packed = tmp_path / "metrics.jsonl.gz"
    packed.write_bytes(gzip.compress((run_dir / "metrics.jsonl").read_bytes()))
    assert log_path(tmp_path) == packed and log_path(run_dir) == run_dir / "metrics.jsonl"
    assert read_rows(packed) == read_rows(run_dir / "metrics.jsonl") == _rows(run_dir)
    assert plots.plot_run(tmp_path).is_file()
    assert plots.main([str(tmp_path / "empty")]) == 1


def test_episode_statistics_only_where_episodes_ended():
    from jaxloco.running.metrics import host_metrics

    rows = host_metrics({"episode/count": np.array([0.0, 3.0]),
                          "episode/return": np.array([0.0, 5.0]),
                          "train/kl": np.array([0.1, 0.2])})
    assert rows == [{"episode/count": 0.0, "train/kl": 0.1},
                    {"episode/count": 3.0, "episode/return": 5.0, "train/kl": 0.2}]


def test_runs_of_one_program_share_what_they_build(straight_run, tmp_path):
    """A run in a process that already built the same program (another seed, checkpoint
    cadence or iteration budget) reuses its env, trainer and compiled step; a change to the
    env or the learner, or to a file a path in the env config names, builds anew."""
    env, trainer, programs = experiment._built(tiny_config())
    assert "init" in programs and len(programs) == 2  # straight_run's jitted init and step
    again = experiment._built(tiny_config("run.seed=3", "ppo.num_iterations=8",
                                          "run.checkpoint_every=4"))
    assert again[0] is env and again[1] is trainer and again[2] is programs
    assert experiment._built(tiny_config("ppo.learning_rate=0.0002"))[1] is not trainer
    assert experiment._built(tiny_config("env.rewards.feet_slide=-0.2"))[1] is not trainer
    walker = tmp_path / "walker.npz"
    walker.write_bytes(b"one")
    read = lambda: experiment._files_read({"hierarchy": {"walker": str(walker)}, "n": 3,
                                           "names": ("left", str(tmp_path))})
    before = read()
    assert [entry[0] for entry in before] == [str(walker.resolve())]  # files, not folders
    walker.write_bytes(b"other")
    assert read() != before


def test_resume_continues_exactly(straight_run, tmp_path):
    run_dir, _ = straight_run
    # Stop the same run after 2 iterations, then resume it to 4.
    half = tmp_path / "half"
    experiment.run(tiny_config("ppo.num_iterations=2"), half, quiet=True)
    config = cfglib.override(experiment.load_config(half), ["ppo.num_iterations=4"])
    experiment.run(config, half, resume=True, quiet=True)
    a, b = _rows(run_dir), _rows(half)
    assert [r["iteration"] for r in b] == [1, 2, 3, 4]
    # episodes ended (and envs reset) on both sides of the checkpoint at iteration 2
    assert all(r["episode/count"] > 0 for r in b)
    for ra, rb in zip(a, b):
        for key in ra:
            if key.startswith(("train/", "episode/", "rollout/")):
                assert ra[key] == rb[key], (ra["iteration"], key)
    pa, pb = NumpyPolicy.load(run_dir / "policy.npz"), NumpyPolicy.load(half / "policy.npz")
    for (wa, ba), (wb, bb) in zip(pa.weights, pb.weights):
        np.testing.assert_array_equal(wa, wb)
        np.testing.assert_array_equal(ba, bb)
    # what the resume changed is in config.json; summary.json covers both parts
    resumes = json.loads((half / "config.json").read_text())["resumes"]
    assert [(r["iteration"], r["changed"]) for r in resumes] == [
        (2, {"ppo.num_iterations": [2, 4]})]
    summary = json.loads((half / "summary.json").read_text())
    assert summary["resumed_at"] == [2]
    assert summary["train_s"] == pytest.approx(b[1]["wall_s"] + summary["this_part"]["train_s"])
    # TensorBoard hides the first part's events after the checkpoint (purge_step)
    starts = [e.step for e in _tb_events(half) if e.HasField("session_log")]
    assert starts == [2 * 8 * 4 + 1]


def _tb_events(run_dir):
    """The events of a run's TensorBoard files (TFRecord: length, crc, event, crc)."""
    import struct

    from tensorboardX.proto.event_pb2 import Event

    events = []
    for path in sorted((run_dir / "tb").iterdir()):
        data = path.read_bytes()
        at = 0
        while at < len(data):
            (length,) = struct.unpack("<Q", data[at:at + 8])
            events.append(Event.FromString(data[at + 12:at + 12 + length]))
            at += 16 + length
    return events


def test_milestones_need_enough_episodes():
    from jaxloco.running.summary import Milestones

    milestones = Milestones(num_envs=8)  # at least 10 episodes (1% of 8 envs is fewer)
    two_timeouts = {"episode/count": 2.0, "episode/fall_rate": 0.0, "rollout/lin_vel_error": 0.5}
    milestones.update(two_timeouts, wall=1.0, env_steps=32, iteration=1)
    assert milestones.reached == {}
    enough = {"episode/count": 12.0, "episode/fall_rate": 0.0, "rollout/lin_vel_error": 0.1}
    milestones.update(enough, wall=2.0, env_steps=64, iteration=2)
    assert milestones.reached == {
        "fall_rate<=0.02": 2.0, "fall_rate<=0.02:env_steps": 64,
        "fall_rate<=0.02:iteration": 2, "fall_rate<=0.02:episodes": 12.0,
        "lin_vel_error<0.2": 2.0, "lin_vel_error<0.2:env_steps": 64,
        "lin_vel_error<0.2:iteration": 2, "lin_vel_error<0.2:episodes": 12.0}
    assert Milestones(num_envs=8192).min_episodes == 82  # 1% of the envs
    # a resumed run starts from the milestones of the rows it keeps
    rows = [{"iteration": 1, "env_steps": 32, "wall_s": 1.5, **enough}]
    assert Milestones(8, rows).reached["fall_rate<=0.02"] == 1.5


def test_milestones_wait_for_the_episodes_begun_after_a_reset():
    """After the run's start and a lean resume (fresh, desynchronised envs), the episodes
    that end within one episode length are partial ones: their fall rate is not read (on
    g1_carry_box a resume's first iteration once gave falls 0 of 130 time-outs of 0.26 s)."""
    from jaxloco.running.summary import Milestones

    timeouts = {"episode/count": 130.0, "episode/fall_rate": 0.0}
    falls = {"episode/count": 130.0, "episode/fall_rate": 0.5}
    rows = [{"iteration": i, "env_steps": 32 * i, "wall_s": float(i),
             **(timeouts if i in (2, 11) else falls)} for i in range(1, 14)]
    # 2 iterations to settle after the start (1, 2) and after a resume at 10 (11, 12)
    assert Milestones(8, rows, settle=2, fresh_envs=(0, 10)).reached == {}
    # a resume that kept its envs: 11 is read; with 1 to settle, so is 2
    assert Milestones(8, rows, settle=2, fresh_envs=(0,)).reached["fall_rate<=0.02"] == 11.0
    assert Milestones(8, rows, settle=1, fresh_envs=(0,)).reached["fall_rate<=0.02"] == 2.0
    # the tracking error is not an episode statistic: read at once
    assert Milestones(8, [{**rows[0], "rollout/lin_vel_error": 0.1}], settle=2
                      ).reached["lin_vel_error<0.2"] == 1.0


def test_nan_stop_says_what_is_kept(tmp_path):
    from jaxloco.running import loop
    from jaxloco.running.metrics import Logger
    from jaxloco.running.summary import Milestones

    def diverging(state):  # one call: iteration 1 fine, iteration 2 non-finite
        return state, {"train/kl": np.array([0.1, np.nan])}

    def train(latest):
        logger = Logger(tmp_path, 4, 32, quiet=True)
        try:
            loop.train(diverging, None, 0, total=4, per_call=2, steps_per_iteration=32,
                       checkpoint_every=2, limit_s=0, logger=logger, milestones=Milestones(8),
                       wall_offset=0.0, save=lambda done, state: saved.append(done),
                       latest_checkpoint=lambda: latest,
                       checkpoint_dir=tmp_path / "checkpoints")
        finally:
            logger.close()

    saved = []
    with pytest.raises(loop.TrainingDiverged, match=r"at iteration 2: \['train/kl'\]; no "
                       r"checkpoint was written before it .* nothing to resume"):
        train(None)
    with pytest.raises(loop.TrainingDiverged,
                       match=r"the last good checkpoint \(iteration 6\) is kept in"):
        train(6)
    assert saved == []
    assert [r["iteration"] for r in _rows(tmp_path)] == [1, 1]  # the good row, each time


def test_resume_rejects_a_mismatched_checkpoint(straight_run, tmp_path):
    """Checkpoints of another network size (a config.json edited by hand) are refused with
    the leaf that differs, and the run directory is left as it was."""
    run_dir, _ = straight_run
    other = tmp_path / "other"
    shutil.copytree(run_dir, other)
    config = tiny_config("ppo.actor_hidden=(16,16)", "ppo.num_iterations=6")
    data = json.loads((other / "config.json").read_text())
    data["ppo"]["actor_hidden"] = [16, 16]
    (other / "config.json").write_text(json.dumps(data))
    before = _snapshot(other)
    with pytest.raises(CheckpointError, match=r"can be resumed: checkpoints 4, 2 each does not "
                       r"match .*: leaf \.params\['actor'\]\[0\]\['b'\] is float32\[32\] in the "
                       r"checkpoint, float32\[16\]"):
        experiment.run(config, other, resume=True, quiet=True)
    assert _snapshot(other) == before


def _snapshot(path):
    """Every file under ``path`` with its bytes: to show that nothing was written."""
    return {str(f.relative_to(path)): f.read_bytes() for f in sorted(path.rglob("*"))
            if f.is_file()}


def test_exported_policy_matches_jax(straight_run):
    run_dir, _ = straight_run
    import envs  # noqa: F401
    from jaxloco.running.checkpoint import Checkpointer
    from jaxloco.learning.ppo import make_train

    config = tiny_config()
    env = experiment.build_env(config)
    trainer = make_train(config.ppo, env)
    target = jax.eval_shape(trainer.init, jax.random.PRNGKey(0))
    target = jax.tree.map(lambda s: jnp.zeros(s.shape, s.dtype), target)
    state = Checkpointer(run_dir).restore(target)
    obs = np.asarray(state.env_state.obs["state"])
    obs = np.concatenate([obs, np.random.default_rng(0).normal(0, 2, obs.shape).astype(np.float32)])
    jax_action = np.asarray(policy_apply(state.params, state.policy_norm, jnp.asarray(obs)))
    policy = NumpyPolicy.load(run_dir / "policy.npz")
    np.testing.assert_allclose(policy.act(obs), jax_action, atol=1e-5, rtol=1e-5)
    meta = policy.meta
    assert meta["action_scale"] == 0.5 and meta["ctrl_dt"] == 0.02
    assert meta["physics_dt"] == 0.005 and len(meta["joint_names"]) == 19
    assert meta["physics"] == json.loads(json.dumps(cfglib.to_dict(config.env.physics)))
    assert [n for n, _ in policy.obs_layout][:3] == ["base_lin_vel", "base_ang_vel",
                                                     "projected_gravity"]
    target_q = policy.joint_targets(np.zeros(19))
    np.testing.assert_allclose(target_q, meta["default_pose"])


def test_numpy_runner_has_no_jax_dependency():
    import subprocess
    import sys

    code = ("import sys, jaxloco.deployment.numpy_policy; "
            "assert 'jax' not in sys.modules, 'numpy runner imported jax'")
    subprocess.run([sys.executable, "-c", code], check=True)


def test_corrupt_policy_file_is_named(tmp_path):
    bad = tmp_path / "policy.npz"
    bad.write_bytes(b"not a zip")
    with pytest.raises(PolicyFileError, match="not a readable"):
        NumpyPolicy.load(bad)
    with pytest.raises(PolicyFileError, match="no policy file"):
        NumpyPolicy.load(tmp_path / "missing.npz")


def _size(path):
    return sum(f.stat().st_size for f in path.rglob("*") if f.is_file())


def test_lean_checkpoint_keeps_learner_and_curriculum(tmp_path, straight_run):
    from jaxloco.running.checkpoint import Checkpointer, lean_state, rebuild_state
    from jaxloco.learning.ppo import make_train

    config = tiny_config("run.checkpoint_envs=false")
    trainer = make_train(config.ppo, experiment.build_env(config))
    state = jax.jit(trainer.init)(jax.random.PRNGKey(3))
    task = state.env_state.info["task"]
    widened = task.replace(command_range_x=task.command_range_x.at[0].set(jnp.array([-0.5, 1.5])))
    state = state.replace(env_state=state.env_state.replace(
        info={**state.env_state.info, "task": widened}))
    ckpt = Checkpointer(tmp_path / "lean")
    ckpt.save(7, lean_state(trainer.env, state))
    back = rebuild_state(trainer, ckpt.restore(lean_state(trainer.env, state)))
    ckpt.close()
    for a, b in zip(jax.tree.leaves(state.params), jax.tree.leaves(back.params)):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(back.env_state.info["task"].command_range_x,
                                  widened.command_range_x)
    # fresh episodes: new initial states, zeroed episode sums
    assert not np.allclose(back.env_state.pipeline_state.qpos, state.env_state.pipeline_state.qpos)
    assert float(jnp.sum(jnp.abs(back.episode.ret))) == 0.0
    # a lean checkpoint is a small fraction of a full one
    full = straight_run[0] / "checkpoints" / "4"
    assert _size(tmp_path / "lean") < 0.2 * _size(full)


def test_lean_run_resumes(tmp_path):
    run_dir = tmp_path / "lean_run"
    experiment.run(tiny_config("run.checkpoint_envs=false", "ppo.num_iterations=2"), run_dir,
                   quiet=True)
    config = cfglib.override(experiment.load_config(run_dir), ["ppo.num_iterations=4"])
    summary = experiment.run(config, run_dir, resume=True, quiet=True)
    assert summary["iterations"] == 4
    assert [r["iteration"] for r in _rows(run_dir)] == [1, 2, 3, 4]
    assert NumpyPolicy.load(run_dir / "policy.npz").meta["iteration"] == 4


def test_init_from_starts_the_actor_and_warms_the_critic(straight_run, tmp_path):
    """run.init_from (here a run directory: its policy.npz) puts the file's actor, action std
    (cut to the run's ppo.max_std) and observation normaliser into a fresh run; during
    ppo.critic_warmup_iterations only the critic moves while Adam's moments of the actor's
    gradients fill, then the actor learns too. Checked on the run's own checkpoints
    (iterations 2 and 4) and its export."""
    import hashlib

    from jaxloco.learning.ppo import make_train
    from jaxloco.running.checkpoint import Checkpointer

    source_file = straight_run[0] / "policy.npz"
    source = NumpyPolicy.load(source_file)
    with np.load(source_file) as f:
        file_std = np.exp(f["log_std"])
    # a ceiling between the file's stds: the run cuts those above it (ppo.max_std reaches
    # warm_start through experiment.run)
    ceiling = float(np.median(file_std))
    config = tiny_config(f"run.init_from={straight_run[0]}", "ppo.critic_warmup_iterations=2",
                         "run.seed=5", "ppo.init_std=0.5", f"ppo.max_std={ceiling}")
    run_dir = tmp_path / "tuned"
    experiment.run(config, run_dir, quiet=True)
    trainer = make_train(config.ppo, experiment.build_env(config))
    target = jax.eval_shape(trainer.init, jax.random.PRNGKey(0))
    target = jax.tree.map(lambda s: jnp.zeros(s.shape, s.dtype), target)
    fresh = jax.jit(trainer.init)(jax.random.PRNGKey(5))
    ckpt = Checkpointer(run_dir)
    warm, last = ckpt.restore(target, step=2), ckpt.restore(target, step=4)
    ckpt.close()
    for (w, b), layer in zip(source.weights, warm.params["actor"]):  # frozen in the warm-up
        np.testing.assert_array_equal(layer["w"], w)
        np.testing.assert_array_equal(layer["b"], b)
    assert np.min(file_std) < ceiling < np.max(file_std)
    np.testing.assert_allclose(np.exp(warm.params["log_std"]), np.minimum(file_std, ceiling),
                               rtol=1e-6)
    assert warm.lr == np.float32(config.ppo.learning_rate)  # the adaptive schedule waits too
    biggest = lambda tree: max(float(jnp.max(jnp.abs(x))) for x in jax.tree.leaves(tree))
    adam = warm.opt_state[1]  # (clip_by_global_norm, scale_by_adam)
    assert biggest(adam.mu["actor"]) > 0 and biggest(adam.nu["log_std"]) > 0  # warm moments
    moved = lambda a, b: biggest(jax.tree.map(lambda x, y: x - y, a, b))
    assert moved(warm.params["critic"], fresh.params["critic"]) > 0  # the critic learned
    assert moved(last.params["actor"], warm.params["actor"]) > 0  # then the actor did
    # the normaliser went on from the file's statistics, counting the samples they stand for
    steps = 2 * trainer.steps_per_iteration
    assert float(warm.policy_norm.count) == source.meta["obs_count"] + steps
    np.testing.assert_allclose(warm.policy_norm.mean, source.obs_mean, atol=0.5)
    assert experiment.load_config(run_dir).run.init_from == str(straight_run[0])
    tuned = NumpyPolicy.load(run_dir / "policy.npz").meta
    assert tuned["obs_count"] == source.meta["obs_count"] + 2 * steps
    assert tuned["init_from"] == {"path": str(source_file.resolve()),
                                  "sha256": hashlib.sha256(source_file.read_bytes()).hexdigest(),
                                  "env": "h1_flat", "env_steps": source.meta["env_steps"]}


REPO = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("env, extra, expected", [
    ("h1_flat", f"run.init_from={REPO / 'policies/g1_flat.npz'}",
     "the file's policy drives the g1, this env the h1"),
    ("h1_flat", f"run.init_from={REPO / 'policies/h1_flat.npz'}",  # a (512, 256, 128) actor
     r"its actor has hidden layers (512, 256, 128), this run's ppo.actor_hidden is (32, 16)"),
    ("h1_rough", f"run.init_from={REPO / 'policies/h1_flat.npz'}",  # no height scan
     "height_scan 187)"),
    ("h1_flat", f"run.init_from={REPO / 'nowhere.npz'}", "no policy file at"),
])
def test_init_from_refuses_a_file_that_does_not_fit(env, extra, expected, tmp_path):
    """A policy file of another robot, observation or actor is one ConfigError naming it,
    raised before the run directory gets anything."""
    config = cfglib.override(experiment.default_config(env), TINY + (extra,))
    with pytest.raises(cfglib.ConfigError) as err:
        experiment.run(config, tmp_path / "x", quiet=True)
    assert expected in str(err.value) and "run.init_from = " in str(err.value)
    assert not (tmp_path / "x").exists() or not any((tmp_path / "x").iterdir())


def test_init_from_refuses_other_normalisation_and_a_warmup_without_end(straight_run, tmp_path):
    config = tiny_config(f"run.init_from={straight_run[0]}", "ppo.normalize_observations=false")
    with pytest.raises(cfglib.ConfigError, match="its actor reads normalised observations; "
                       "set ppo.normalize_observations=true"):
        experiment.run(config, tmp_path / "x", quiet=True)
    with pytest.raises(cfglib.ConfigError, match="critic_warmup_iterations = 4 is not allowed; "
                       "it must be fewer than num_iterations = 4"):
        cfglib.validate(tiny_config("ppo.critic_warmup_iterations=4"))
    import train

    with pytest.raises(SystemExit) as exit_:  # argparse's usage error, exit code 2
        train.main(["--resume", str(straight_run[0]), "--init-from", str(straight_run[0])])
    assert exit_.value.code == 2
