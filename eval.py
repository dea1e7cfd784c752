"""Evaluate a policy on thousands of vmapped episodes:

    python eval.py --env h1_flat --policy policies/h1_flat.npz [--episodes 64] [--json out.json]

--policy takes a policy.npz or a run directory (its policy.npz). Prints a table per command
and writes JSON with tracking errors, fall rate, episode length, net displacement and reward
sums.
A loco-manipulation task (g1_carry_box, g1_push_cart, g1_open_door) is evaluated by episode
outcomes instead: success, time to success, each of the task's failures and the phase
reached, overall and per bin of its object (box or cart mass, door damping); a hierarchical
policy file runs with the walking policy it embeds.

Trailing ``env.KEY=VALUE`` overrides change the MJX env the policy is evaluated in, last
(after the policy file's terrain and physics and what the evaluation fixes, such as noise
off), as train.py's do (e.g. ``env.randomization_enabled=true
env.physics.joint_frictionloss=0.1``: how a walker copes with another task's randomisation).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from jaxloco.running.cli import Parser, refuse


def main(argv: list[str] | None = None) -> int:
    parser = Parser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default=None, help="task (default: the one the policy names)")
    parser.add_argument("--policy", type=Path, required=True, help="policy.npz or a run dir")
    parser.add_argument("--episodes", type=int, default=None,
                        help="episodes per command (default 64 on GPU, 2 on CPU); for a "
                        "manipulation task, episodes in all (default 4096 on GPU, 4 on CPU, "
                        "4 with --backend mujoco)")
    parser.add_argument("--seconds", type=float, default=None,
                        help="episode length (default: the env's, 20 s)")
    parser.add_argument("--noise", action="store_true", help="keep observation noise on")
    parser.add_argument("--json", type=Path, help="write the report here")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--video", type=Path,
                        help="render the first episodes with the robot's meshes (.gif, or .mp4 "
                        "with imageio-ffmpeg); headless: MUJOCO_GL=egl or osmesa")
    parser.add_argument("--video-episodes", type=int, default=3)
    parser.add_argument("--levels", type=int, nargs="+", default=None,
                        help="terrain levels to place the episodes on (default: all)")
    parser.add_argument("--terrain-types", nargs="+", default=None, metavar="TYPE",
                        help="sub-terrains to place the episodes on, e.g. "
                             "inverted_pyramid_stairs (default: all)")
    parser.add_argument("--command", type=float, nargs=3, action="append",
                        metavar=("VX", "VY", "WZ"),
                        help="evaluate this command (m/s, m/s, rad/s) instead of the default "
                        "grid; repeat for several")
    parser.add_argument("--backend", choices=("mjx", "mujoco"), default="mjx",
                        help="mujoco: sim-to-sim in native CPU MuJoCo with the robot's stock model "
                        "and the numpy runner (no JAX in the loop)")
    parser.add_argument("--scene", choices=("task", "stairs", "boxes"), default="task",
                        help="with --backend mujoco: the task's own ground (default), a "
                        "straight staircase of boxes (--step-height), or on a rough task "
                        "every stairs and boxes tile of the terrain, at every level, built "
                        "from box geoms, the other types' flat (no height field)")
    parser.add_argument("--step-height", type=float, default=0.2,
                        help="riser height of --scene stairs, m (8 risers, 0.3 m treads)")
    parser.add_argument("--stage", type=int, default=None,
                        help="a loco-manipulation task's curriculum stage to evaluate at "
                        "(0: the easiest; default: the last, the full randomisation range)")
    parser.add_argument("overrides", nargs="*", metavar="env.KEY=VALUE",
                        help="change the MJX env (after the policy file's terrain and physics)")
    args = parser.parse_args(argv)
    bad = [o for o in args.overrides if not o.startswith("env.")]
    if bad:
        parser.error(f"override {bad[0]!r}: only env.KEY=VALUE overrides apply to an evaluation")
    if args.overrides and args.backend == "mujoco":
        parser.error("env overrides change the MJX env; --backend mujoco runs the stock model")
    if args.scene != "task" and args.backend != "mujoco":
        parser.error(f"--scene {args.scene} needs --backend mujoco")
    if not 0.0 < args.step_height <= 0.5:
        parser.error(f"--step-height {args.step_height} is outside (0, 0.5] m")
    if args.episodes is not None and args.episodes < 1:
        parser.error(f"--episodes {args.episodes}: needs at least 1")
    if args.seconds is not None and args.seconds <= 0:
        parser.error(f"--seconds {args.seconds}: needs a positive episode length")
    if args.video and args.video.suffix.lower() != ".gif":
        # checked before the evaluation runs, not when its frames are written
        import importlib.util

        if importlib.util.find_spec("imageio") is None:
            parser.error(f"--video {args.video}: only .gif works without imageio; use a .gif "
                         "path, or pip install 'imageio[ffmpeg]'")

    import dataclasses
    import os

    if args.video:  # the GL backend is fixed when mujoco is first imported
        os.environ.setdefault("MUJOCO_GL", "egl")
    import jax

    # Import-time notes go to stderr, as in train.py (mujoco-mjx's that Warp is absent,
    # dropped): stdout is the report.
    from jaxloco.imports import notes_to_stderr

    with notes_to_stderr():
        import envs  # noqa: F401  (registers the task definitions)
        from jaxloco.deployment.numpy_policy import NumpyPolicy, PolicyFileError
        from jaxloco.evaluation import evaluate as ev
        from jaxloco.running.experiment import enable_compilation_cache

    enable_compilation_cache()

    path = args.policy / "policy.npz" if args.policy.is_dir() else args.policy
    try:
        policy = NumpyPolicy.load(path)
        # the task as the policy trained on it (its file's terrain and physics)
        name, task, task_config = ev.policy_task(policy.meta, args.env)
    except (PolicyFileError, KeyError, ValueError) as err:
        return refuse(err)
    if policy.meta["env"] != name:
        print(f"note: policy was trained on {policy.meta['env']}, evaluating on {name}")
    if getattr(task.env_class, "evaluation", "commands") == "episodes":
        return _episodes(args, task, task_config, policy, path, name)
    if args.stage is not None:
        return refuse(f"--stage is for the loco-manipulation tasks; {name} has no stages")
    if args.backend == "mujoco":
        from jaxloco.evaluation.sim2sim import evaluate_native, native_model
        from jaxloco.evaluation.tiles import box_tiles
        from jaxloco.robots import get_robot
        from jaxloco.sim import terrain as T

        # the native scene is the policy's robot's: refuse another robot's task
        if not _check_robot(policy, get_robot(task_config.robot), path, name):
            return 2
        per = args.episodes or 1
        commands = _commands(args, task)
        seconds = args.seconds or task_config.episode_length_s
        if args.scene == "stairs":
            return _stairs(args, policy, path, name, per, seconds)
        terrain = T.of_config(task_config)
        types, tiles = args.terrain_types, []
        ground = "its terrain grid" if terrain is not None else "a floor"
        try:
            if args.scene == "boxes":
                types, tiles = box_tiles(terrain, args.levels, args.terrain_types)
                ground = f"{len(tiles)} tiles of its terrain built from boxes"
            # one scene for the episodes and the video
            model = native_model(policy.meta["robot"], terrain, box_tiles=tiles or None)
            print(f"sim-to-sim: {path} in native MuJoCo (stock {policy.meta['robot']} model on "
                  f"{ground}), {len(commands)} commands x {per} episodes of {seconds:.0f} s")
            report = evaluate_native(policy, commands, per, episode_s=seconds, seed=args.seed,
                                     record=args.video_episodes if args.video else 0,
                                     terrain=terrain, levels=args.levels, terrain_types=types,
                                     pos_xy=task_config.reset.pos_xy, model=model)
        except ev.TileSelectionError as err:
            what = "--scene boxes, " if args.scene == "boxes" else ""
            return refuse(f"{err} ({name}: {what}--levels / --terrain-types)")
        return _finish(report, commands, args, policy.meta["ctrl_dt"], path, name, "mujoco",
                       {"episode_s": seconds, "noise": False, "levels": args.levels,
                        "terrain_types": types, "scene": args.scene,
                        "box_tiles": len(tiles),
                        "device": "cpu (native MuJoCo)"},
                       lambda: model)
    env_config = ev.eval_env_config(task_config, noise=args.noise)
    if args.seconds:
        env_config = dataclasses.replace(env_config, episode_length_s=args.seconds)
    env = _make(task, env_config, args.overrides, name)
    if env is None or not _check_policy(policy, env, path, name):
        return 2
    env_config = env.config
    gpu = jax.default_backend() == "gpu"
    per = args.episodes or (64 if gpu else 2)
    commands = _commands(args, task)
    print(f"evaluating {path} on {name}: {len(commands)} commands x {per} episodes of "
          f"{env_config.episode_length_s:.0f} s on {jax.default_backend()}")
    try:  # a bad tile selection is refused before anything is compiled
        report = ev.evaluate(env, policy, commands, per, seed=args.seed,
                             record=args.video_episodes if args.video else 0,
                             levels=args.levels, terrain_types=args.terrain_types)
    except ev.TileSelectionError as err:
        return refuse(f"{err} ({name}: --levels / --terrain-types)")
    return _finish(report, commands, args, env.dt, path, name, "mjx",
                   {"episode_s": env_config.episode_length_s, "noise": args.noise,
                    "levels": args.levels, "terrain_types": args.terrain_types,
                    "device": jax.devices()[0].device_kind}, lambda: _scene(env))


def _make(task, config, overrides, name):
    """The env of ``config`` with the command line's env overrides applied last (so that they
    win over what the evaluation sets itself, such as noise off), or None after one error
    line for an override or a config the env cannot be built from."""
    from jaxloco.running.experiment import override_env

    try:
        return task.make(override_env(name, config, overrides) if overrides else config)
    except ValueError as err:
        refuse(err)
        return None


def _check_policy(policy, env, path, name) -> bool:
    """The policy fits the env (observation size, robot and joint order, control period);
    else an error."""
    if env.observation_size["state"][0] != policy.weights[0][0].shape[0]:
        refuse(f"{path} expects {policy.weights[0][0].shape[0]} observations, {name} "
               f"gives {env.observation_size['state'][0]}")
        return False
    if env.action_size != policy.weights[-1][0].shape[1]:
        refuse(f"{path} outputs {policy.weights[-1][0].shape[1]} actions, {name} takes "
               f"{env.action_size}")
        return False
    if abs(env.dt - policy.meta["ctrl_dt"]) > 1e-9:
        refuse(f"{path} was trained at a control period of {policy.meta['ctrl_dt']} s, "
               f"{name} steps at {env.dt} s")
        return False
    return _check_robot(policy, env.robot, path, name)


def _check_robot(policy, robot, path, name) -> bool:
    """The policy drives ``robot`` (a ``jaxloco.robots`` description) in its joint order;
    else an error."""
    if (policy.meta["robot"], policy.joint_names) != (robot.name, list(robot.joint_names)):
        refuse(f"{path} drives robot {policy.meta['robot']!r}, {name} simulates "
               f"{robot.name!r} (or another joint order)")
        return False
    return True


def _episodes(args, task, task_config, policy, path, name) -> int:
    """A loco-manipulation task: episode outcomes (success, drops, falls, phases) at a
    curriculum stage (--stage, default the last), in MJX (or native MuJoCo with --backend
    mujoco)."""
    import dataclasses

    import jax

    from jaxloco.evaluation import manipulation as man

    if args.command or args.levels or args.terrain_types or args.scene != "task":
        return refuse(f"{name} is evaluated by episodes: --command, --levels, --terrain-types "
                      "and --scene do not apply")
    from jaxloco.tasks.manipulation import with_hierarchy_of

    # a hierarchical policy file runs with the walker it embeds
    config = with_hierarchy_of(man.eval_config(task_config, noise=args.noise), policy, path)
    if args.seconds:
        config = dataclasses.replace(config, episode_length_s=args.seconds)
    env = _make(task, config, args.overrides, name)
    if env is None or not _check_policy(policy, env, path, name):
        return 2
    config = env.config
    try:
        stage = env.checked_stage(args.stage)
    except ValueError as err:
        return refuse(f"--stage: {err}")
    last = config.stages.num_stages - 1
    if args.backend == "mujoco":
        from jaxloco.evaluation.native_episodes import evaluate_native_episodes

        episodes = args.episodes or 4
        print(f"sim-to-sim: {path} in native MuJoCo (stock {policy.meta['robot']} model and the "
              f"task's objects), {episodes} episodes of up to {config.episode_length_s:.0f} s "
              f"at stage {stage} of 0..{last}")
        report, scene = evaluate_native_episodes(
            policy, env, episodes, seed=args.seed,
            record=args.video_episodes if args.video else 0, stage=stage)
        device = "cpu (native MuJoCo)"
    else:
        gpu = jax.default_backend() == "gpu"
        episodes = args.episodes or (4096 if gpu else 4)
        print(f"evaluating {path} on {name}: {episodes} episodes of up to "
              f"{config.episode_length_s:.0f} s at stage {stage} of 0..{last} on "
              f"{jax.default_backend()}")
        report = man.evaluate_episodes(env, policy, episodes, seed=args.seed,
                                       record=args.video_episodes if args.video else 0,
                                       stage=stage)
        scene = lambda: _scene(env)  # noqa: E731
        device = jax.devices()[0].device_kind
    qpos, mocap = report.pop("qpos", None), report.pop("mocap", None)
    report.update(policy=str(path), env=name, backend=args.backend,
                  settings={"episodes": episodes, "episode_s": config.episode_length_s,
                            "noise": args.noise, "seed": args.seed, "device": device,
                            "overrides": args.overrides})
    print(man.format_table(report))
    if args.json:
        _save_report(args.json, report)
    if args.video:
        from jaxloco.evaluation.video import render

        labels = [f"episode {i}" for i in range(len(qpos))]
        video = render(qpos, labels, args.video, scene(), policy.meta["ctrl_dt"], mocap=mocap)
        print(f"video: {video}")
    return 0


def _commands(args, task):
    import numpy as np

    from jaxloco.evaluation import evaluate as ev

    if args.command:
        return np.array(args.command, np.float32)
    return ev.command_grid(ev.grid_for(task.config().commands))


def _stairs(args, policy, path, name, per, seconds) -> int:
    """Native MuJoCo on a staircase of boxes: success, falls and height climbed per command
    (default commands: forward at 0.5 and 0.8 m/s)."""
    import numpy as np

    from jaxloco.evaluation.sim2sim import evaluate_stairs, format_stairs, stairs_model

    commands = (np.array(args.command, np.float32) if args.command
                else np.array([[0.5, 0, 0], [0.8, 0, 0]], np.float32))
    print(f"sim-to-sim on stairs: {path}, {len(commands)} commands x {per} episodes of up to "
          f"{seconds:.0f} s")
    report = evaluate_stairs(policy, args.step_height, commands, per, episode_s=seconds,
                             seed=args.seed, record=args.video_episodes if args.video else 0)
    qpos = report.pop("qpos", None)
    report.update(policy=str(path), env=name, backend="mujoco-stairs", seed=args.seed)
    print(format_stairs(report))
    if args.json:
        _save_report(args.json, report)
    if args.video:
        from jaxloco.evaluation.video import render

        scene = stairs_model(policy.meta["robot"], args.step_height)
        video = render(qpos, commands[: len(qpos)], args.video, scene, policy.meta["ctrl_dt"])
        print(f"video: {video}")
    return 0


def _scene(env):
    """The env's ground (its height field, or a plane) with the robot's meshes."""
    from jaxloco.evaluation.video import terrain_scene

    return terrain_scene(env)


def _finish(report, commands, args, ctrl_dt, path, name, backend, settings, scene) -> int:
    """Label the report, print the table, write the JSON and the video (scene: a function
    giving the model to draw it in)."""
    from jaxloco.evaluation import evaluate as ev

    qpos = report.pop("qpos", None)
    report["policy"], report["env"], report["backend"] = str(path), name, backend
    report["settings"] = {**settings, "seed": args.seed, "overrides": args.overrides}
    print(ev.format_table(report))
    if args.json:
        _save_report(args.json, report)
    if args.video:
        from jaxloco.evaluation.video import render

        print(f"video: {render(qpos, commands[: len(qpos)], args.video, scene(), ctrl_dt)}")
    return 0


def _save_report(path: Path, report: dict) -> None:
    """``--json``: the report, its folders made, the file replaced whole."""
    from jaxloco.running.rundir import write_json

    write_json(path, report)
    print(f"report: {path}")


if __name__ == "__main__":
    sys.exit(main())
