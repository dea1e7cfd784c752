"""Sim-to-sim: the native-MuJoCo observation equals the MJX env's, and a policy runs in the
stock model with numpy and MuJoCo alone."""

import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxloco.evaluation.evaluate import command_grid
from jaxloco.evaluation.sim2sim import NativeH1, evaluate_native


@pytest.fixture(scope="module")
def policy_file(tmp_path_factory, flat_env):
    from jaxloco.deployment.export import export_policy
    from jaxloco.learning.normalizer import Normalizer
    from jaxloco.learning import networks as nn

    params = {"actor": nn.mlp_init(jax.random.PRNGKey(0), (69, 16, 19), 0.5),
              "log_std": jnp.zeros(19)}
    norm = Normalizer.create(69).update(jax.random.normal(jax.random.PRNGKey(1), (64, 69)))
    return export_policy(tmp_path_factory.mktemp("p") / "policy.npz", params, norm, flat_env,
                         "h1_flat")


def test_native_observation_matches_mjx(flat_env, jit_env, policy_file):
    from jaxloco.deployment.numpy_policy import NumpyPolicy

    reset, step = jit_env
    s = reset(jax.random.split(jax.random.PRNGKey(4), 3))
    for t in range(5):
        s = step(s, 0.3 * jnp.cos(jnp.arange(19) + t)[None].repeat(3, 0))
    sim = NativeH1(NumpyPolicy.load(policy_file), model=flat_env.mj_model)
    info = s.info["loco"]
    for i in range(3):
        sim.data.qpos[:] = np.asarray(s.pipeline_state.qpos[i])
        sim.data.qvel[:] = np.asarray(s.pipeline_state.qvel[i])
        sim.last_action[:] = np.asarray(info.last_action[i])
        import mujoco

        mujoco.mj_forward(sim.model, sim.data)
        native = sim.observation(np.asarray(info.command[i]))
        mjx_clean = np.asarray(s.obs["privileged_state"][i, :69])
        np.testing.assert_allclose(native, mjx_clean, atol=2e-5)


def test_native_height_scan_matches_mjx_on_flat_ground(tmp_path):
    """A policy with a height scan (h1_rough's observation) on the plane: native == MJX."""
    import dataclasses

    import mujoco

    from jaxloco.learning import networks as nn
    from jaxloco.deployment.export import export_policy
    from jaxloco.locomotion import EnvConfig, HeightScanConfig, LocomotionEnv
    from jaxloco.learning.normalizer import Normalizer
    from jaxloco.deployment.numpy_policy import NumpyPolicy

    env = LocomotionEnv(dataclasses.replace(EnvConfig(), height_scan=HeightScanConfig(True)))
    size = env.observation_size["state"][0]
    s = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(1), 2))
    s = jax.jit(jax.vmap(env.step))(s, jnp.full((2, 19), 0.2))
    params = {"actor": nn.mlp_init(jax.random.PRNGKey(0), (size, 8, 19)), "log_std": jnp.zeros(19)}
    policy = NumpyPolicy.load(export_policy(tmp_path / "p.npz", params, Normalizer.create(size),
                                            env, "h1_scan"))
    sim = NativeH1(policy, model=env.mj_model)
    for i in range(2):
        sim.data.qpos[:] = np.asarray(s.pipeline_state.qpos[i])
        sim.data.qvel[:] = np.asarray(s.pipeline_state.qvel[i])
        sim.last_action[:] = np.asarray(s.info["loco"].last_action[i])
        mujoco.mj_forward(sim.model, sim.data)
        native = sim.observation(np.asarray(s.info["loco"].command[i]))
        np.testing.assert_allclose(native, np.asarray(s.obs["privileged_state"][i, :size]),
                                   atol=2e-5)


def test_policy_runs_in_the_stock_model(policy_file):
    from jaxloco.deployment.numpy_policy import NumpyPolicy

    report = evaluate_native(NumpyPolicy.load(policy_file), command_grid()[:2], 1, episode_s=0.5)
    assert report["overall"]["episodes"] == 2
    for key in ("lin_vel_error", "ang_vel_error", "fall_rate", "episode_length_s", "distance_m"):
        assert np.isfinite(report["overall"][key])
    assert 0 < report["overall"]["episode_length_s"] <= 0.5 + 1e-6


def test_sim2sim_loop_has_no_jax():
    code = ("import sys, jaxloco.evaluation.sim2sim; "
            "assert 'jax' not in sys.modules, 'sim2sim imported jax'")
    subprocess.run([sys.executable, "-c", code], check=True)


def test_video_of_recorded_episodes(tmp_path, policy_file):
    """Native episodes recorded and rendered with the meshes (headless EGL), in a subprocess
    because MUJOCO_GL must be set before the first GL context."""
    import os

    out = tmp_path / "clip.gif"
    code = f"""
import numpy as np
from jaxloco.deployment.numpy_policy import NumpyPolicy
from jaxloco.evaluation.sim2sim import evaluate_native
from jaxloco.evaluation.video import render
from jaxloco.evaluation.evaluate import command_grid
cmds = command_grid()[:2]
rep = evaluate_native(NumpyPolicy.load({str(policy_file)!r}), cmds, 1, episode_s=0.3, record=2)
assert len(rep['qpos']) == 2 and rep['qpos'][0].shape[1] == 26
render(rep['qpos'], cmds, {str(out)!r})
"""
    env = dict(os.environ, MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
    run = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert run.returncode == 0, run.stderr[-2000:]
    from PIL import Image

    with Image.open(out) as im:
        assert im.n_frames >= 6 and im.size == (256, 192)
