"""A tiny training run on CPU: metrics, checkpoints, exact resume, export and numpy parity."""

import json
import shutil

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxloco import config as cfglib
from jaxloco.running import experiment
from jaxloco.running.checkpoint import CheckpointError
from jaxloco.deployment.numpy_policy import NumpyPolicy, PolicyFileError
from jaxloco.learning.ppo import policy_apply

TINY = ("ppo.num_envs=8", "ppo.unroll_length=4", "ppo.num_iterations=4",
        "ppo.iterations_per_call=2", "ppo.num_minibatches=2", "ppo.num_epochs=2",
        "ppo.actor_hidden=(32,16)", "ppo.critic_hidden=(32,16)", "run.checkpoint_every=2")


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
    for row in rows:  # episode statistics exactly where an episode ended
        ended = row["episode/count"] > 0
        for key in ("episode/return", "episode/fall_rate", "episode/reward/track_lin_vel_xy_exp"):
            assert (key in row) == ended
    assert all(np.isfinite(v) for v in rows[-1].values())
    assert sorted(p.name for p in (run_dir / "checkpoints").iterdir()) == ["2", "4"]
    saved = experiment.load_config(run_dir)
    assert saved == tiny_config()


def test_episode_statistics_only_where_episodes_ended():
    from jaxloco.running.experiment import _host_metrics

    rows = _host_metrics({"episode/count": np.array([0.0, 3.0]),
                          "episode/return": np.array([0.0, 5.0]),
                          "train/kl": np.array([0.1, 0.2])})
    assert rows == [{"episode/count": 0.0, "train/kl": 0.1},
                    {"episode/count": 3.0, "episode/return": 5.0, "train/kl": 0.2}]


def test_resume_continues_exactly(straight_run, tmp_path):
    run_dir, _ = straight_run
    # Stop the same run after 2 iterations, then resume it to 4.
    half = tmp_path / "half"
    experiment.run(tiny_config("ppo.num_iterations=2"), half, quiet=True)
    config = cfglib.override(experiment.load_config(half), ["ppo.num_iterations=4"])
    experiment.run(config, half, resume=True, quiet=True)
    a, b = _rows(run_dir), _rows(half)
    assert [r["iteration"] for r in b] == [1, 2, 3, 4]
    for ra, rb in zip(a, b):
        for key in ra:
            if key.startswith(("train/", "episode/", "rollout/")):
                assert ra[key] == rb[key], (ra["iteration"], key)
    pa, pb = NumpyPolicy.load(run_dir / "policy.npz"), NumpyPolicy.load(half / "policy.npz")
    for (wa, ba), (wb, bb) in zip(pa.weights, pb.weights):
        np.testing.assert_array_equal(wa, wb)
        np.testing.assert_array_equal(ba, bb)


def test_resume_rejects_a_mismatched_checkpoint(straight_run, tmp_path):
    run_dir, _ = straight_run
    other = tmp_path / "other"
    shutil.copytree(run_dir, other)
    config = tiny_config("ppo.actor_hidden=(16,16)")
    with pytest.raises(CheckpointError, match="does not match"):
        experiment.run(config, other, resume=True, quiet=True)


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
    from jaxloco.running.checkpoint import Checkpointer
    from jaxloco.learning.ppo import make_train

    config = tiny_config("run.checkpoint_envs=false")
    trainer = make_train(config.ppo, experiment.build_env(config))
    state = jax.jit(trainer.init)(jax.random.PRNGKey(3))
    loco = state.env_state.info["loco"]
    widened = loco.replace(command_range_x=loco.command_range_x.at[0].set(jnp.array([-0.5, 1.5])))
    state = state.replace(env_state=state.env_state.replace(
        info={**state.env_state.info, "loco": widened}))
    ckpt = Checkpointer(tmp_path / "lean")
    ckpt.save(7, trainer.lean(state))
    back = trainer.rebuild(ckpt.restore(trainer.lean(state)))
    ckpt.close()
    for a, b in zip(jax.tree.leaves(state.params), jax.tree.leaves(back.params)):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(back.env_state.info["loco"].command_range_x,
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
