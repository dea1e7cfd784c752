"""Evaluation metrics worked by hand: the report of hand-built per-episode sums, and a
forced fall at a known step through the vmapped evaluation."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from envs import h1_flat
from jaxloco.deployment.export import export_policy
from jaxloco.deployment.numpy_policy import NumpyPolicy
from jaxloco.evaluation import evaluate as ev
from jaxloco.evaluation.report import summarize
from jaxloco.learning import networks as nn
from jaxloco.learning.normalizer import Normalizer


def test_summarize_by_hand():
    # 2 commands x 2 episodes; episode i of command c is row 2 c + i.
    acc = {"steps": np.array([10.0, 2.0, 4.0, 4.0]), "lin_err": np.array([5.0, 2.0, 1.0, 3.0]),
           "ang_err": np.array([1.0, 1.0, 2.0, 0.0]), "fell": np.array([0.0, 1.0, 1.0, 0.0]),
           "distance": np.array([3.0, 0.5, 1.0, 2.0]),
           "terms": {"reward/a": np.array([1.0, 2.0, 3.0, 5.0])}}
    commands = np.array([[0.5, 0.0, 0.0], [1.0, 0.0, 0.0]], np.float32)
    tiles = {"level": np.array([0, 1, 1, 0]),
             "type": np.array(["flat", "stairs", "stairs", "stairs"])}
    report = summarize(acc, commands, 2, 0.02, tiles)
    c0, c1 = report["per_command"]
    all_ = report["overall"]
    # Tracking errors are summed errors over summed alive steps, not means of episode means:
    # command 0: (5 + 2) / (10 + 2) = 7/12 (the mean of 0.5 and 1.0 would be 0.75);
    # command 1: (1 + 3) / (4 + 4) = 0.5; overall: 11 / 20 = 0.55.
    assert c0["lin_vel_error"] == pytest.approx(7 / 12)
    assert c1["lin_vel_error"] == pytest.approx(0.5)
    assert all_["lin_vel_error"] == pytest.approx(0.55)
    # yaw: 2/12, 2/8, 4/20
    assert [c0["ang_vel_error"], c1["ang_vel_error"], all_["ang_vel_error"]] == pytest.approx(
        [1 / 6, 0.25, 0.2])
    # falls 1 of 2, 1 of 2, 2 of 4; lengths mean(10, 2) = 6, 4, 5 steps x 0.02 s
    assert [c0["fall_rate"], c1["fall_rate"], all_["fall_rate"]] == pytest.approx([0.5] * 3)
    assert [c0["episode_length_s"], c1["episode_length_s"], all_["episode_length_s"]] == \
        pytest.approx([0.12, 0.08, 0.1])
    # distance means 1.75, 1.5, 6.5 / 4; reward sums 1.5, 4, 11 / 4
    assert [c0["distance_m"], c1["distance_m"], all_["distance_m"]] == pytest.approx(
        [1.75, 1.5, 1.625])
    assert [c0["sum/a"], c1["sum/a"], all_["sum/a"]] == pytest.approx([1.5, 4.0, 2.75])
    assert [c0["episodes"], c1["episodes"], all_["episodes"]] == [2, 2, 4]
    assert c1["command"] == [1.0, 0.0, 0.0]
    # Per type: flat = episode 0 (no fall, 3 m); stairs = episodes 1, 2, 3 (falls 1, 1, 0:
    # success 1/3, distance 3.5 / 3), in order of first appearance.
    types = report["per_terrain_type"]
    assert list(types) == ["flat", "stairs"]
    assert types["flat"] == {"episodes": 1, "success_rate": 1.0, "distance_m": 3.0}
    assert types["stairs"]["episodes"] == 3
    assert types["stairs"]["success_rate"] == pytest.approx(1 / 3)
    assert types["stairs"]["distance_m"] == pytest.approx(3.5 / 3)
    # Per level: 0 = episodes 0, 3 (no falls, distance 2.5); 1 = episodes 1, 2 (both fell,
    # distance 0.75).
    assert report["per_level"] == [
        {"level": 0, "episodes": 2, "success_rate": 1.0, "distance_m": 2.5},
        {"level": 1, "episodes": 2, "success_rate": 0.0, "distance_m": 0.75}]


FALL_STEP = 3
STEPS = 6
SIDEWAYS = jnp.array([np.cos(np.pi / 4), np.sin(np.pi / 4), 0.0, 0.0])  # 90 deg about x


class TipsOver:
    """The env, but an env commanded forward (v_x > 0.25) is laid on its side just before
    its FALL_STEP-th step, so that step's tilt termination ends its episode. Its per-step
    tracking errors are replaced by known values: lin_vel_error = the step number t
    (1, 2, ...), ang_vel_error = 1, so that the sums the evaluation keeps can be worked
    out by hand. Everything else is the env's own."""

    def __init__(self, env):
        self.env = env

    def __getattr__(self, name):
        return getattr(self.env, name)

    def step(self, state, action):
        ps = state.pipeline_state
        tip = (state.info["sim"].step == FALL_STEP - 1) & (state.info["task"].command[0] > 0.25)
        qpos = jnp.where(tip, ps.qpos.at[3:7].set(SIDEWAYS), ps.qpos)
        nxt = self.env.step(state.replace(pipeline_state=ps.replace(qpos=qpos)), action)
        t = nxt.info["sim"].step.astype(jnp.float32)
        return nxt.replace(metrics={**nxt.metrics, "lin_vel_error": t,
                                    "ang_vel_error": jnp.ones(())})


def test_a_fall_at_step_k_ends_the_episode_there(tmp_path):
    env = h1_flat.TASK.make(ev.eval_env_config(h1_flat.default_config()))
    params = {"actor": nn.mlp_init(jax.random.PRNGKey(0), (69, 8, 19), 0.01),
              "log_std": jnp.zeros(19)}  # near-zero actions: standing, no fall of its own
    policy = NumpyPolicy.load(export_policy(tmp_path / "p.npz", params, Normalizer.create(69),
                                            env, "h1_flat"))
    commands = np.array([[0.5, 0.0, 0.0], [0.0, 0.0, 0.0]], np.float32)
    report = ev.evaluate(TipsOver(env), policy, commands, 2, steps=STEPS, record=2)
    forward, standing = report["per_command"]
    dt = env.dt
    # Forward: alive for steps 1..3, falls at step 3, counted once (not at every step the
    # frozen env is stepped after it).
    assert forward["episode_length_s"] == pytest.approx(FALL_STEP * dt)
    assert forward["fall_rate"] == 1.0
    # errors averaged over the 3 alive steps: (1 + 2 + 3) / 3 = 2 (over all 6 steps, with
    # the frozen state's step 4 repeated: (6 + 3 x 4) / 6 = 3); yaw 3 / 3 = 1
    assert forward["lin_vel_error"] == pytest.approx(2.0)
    assert forward["ang_vel_error"] == pytest.approx(1.0)
    # Standing: the whole 6 steps, no fall, (1 + ... + 6) / 6 = 3.5
    assert standing["episode_length_s"] == pytest.approx(STEPS * dt)
    assert standing["fall_rate"] == 0.0
    assert standing["lin_vel_error"] == pytest.approx(3.5)
    # overall: (2 x 6 + 2 x 21) / (2 x 3 + 2 x 6) = 54 / 18 = 3; falls 2 of 4; 4.5 steps
    overall = report["overall"]
    assert overall["lin_vel_error"] == pytest.approx(3.0)
    assert overall["fall_rate"] == 0.5
    assert overall["episode_length_s"] == pytest.approx(4.5 * dt)
    # the recorded trajectory of the first forward episode stops at its fall
    assert [len(q) for q in report["qpos"]] == [FALL_STEP, STEPS]


def test_eval_uses_the_physics_the_policy_trained_with():
    """The config eval.py builds a task with (``trained_config``): the physics the policy
    file records (the training model), the task's defaults for an older file without it or
    under another name."""
    from jaxloco.tasks import get_task

    task = get_task("g1_flat")
    default = task.config().physics
    trained = {**default.__dict__, "joint_frictionloss": 0.15, "self_collisions": [],
               "timestep": 0.004}
    assert (default.joint_frictionloss != 0.15 and default.self_collisions != ()
            and default.timestep != 0.004)
    meta = {"env": "g1_flat", "physics": trained}
    physics = ev.trained_config(task, meta, "g1_flat").physics
    assert (physics.joint_frictionloss, physics.self_collisions, physics.timestep) == (
        0.15, (), 0.004)
    assert ev.trained_config(task, {"env": "g1_flat"}, "g1_flat").physics == default
    rough = get_task("g1_rough")   # a g1_flat file evaluated on g1_rough: g1_rough's physics
    assert ev.trained_config(rough, meta, "g1_rough").physics == rough.config().physics
