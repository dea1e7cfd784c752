"""Where a policy's native-MuJoCo tracking differs from MJX's: the stock scene, then the stock
scene with one physics setting at a time set to the training model's, then all of them; JSON
out. Native MuJoCo on the CPU, no JAX in the loop.

    python bench/sim2sim_gap.py --policy policies/g1_flat.npz
    python bench/sim2sim_gap.py --policy policies/g1_flat.npz --grid --episodes 1 \\
        --mjx results/g1_flat-pairs-h100/eval.json --out /tmp/sim2sim_gap.json

(results/g1_flat-h100/sim2sim_gap.json is this run on the first g1_flat policy, git show
e4ee531:policies/g1_flat.npz, with --mjx results/g1_flat-h100/eval.json.)

Variants (each on the stock Menagerie scene, every collision shape, as ``eval.py --backend
mujoco`` runs it):
  stock             the scene as eval.py's native backend runs it;
  integrator        the training model's timestep and integrator (Euler, Euler damping off);
  solver            the training model's Newton iterations and line-search iterations;
  joint_friction    the training model's dry friction on the policy's joints;
  self_collision    the robot's shapes collide with the world only, not with each other (as
                    trained by a policy without ``physics.self_collisions``; for one with
                    them, this also drops the contacts it trained with);
  A+B...            several of them together; "all" is all four.
The training model is the one the policy file records (``meta.physics``; a file exported
before it had none: the task's defaults), then ``--train-set``. Each row has the overall
and per-command linear and yaw-rate errors and falls, and, with
--mjx (an eval.py JSON of the same policy in MJX), each error over MJX's at the same commands.
"""

from __future__ import annotations

import argparse
import functools
import json
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from jaxloco.running.rundir import write_json  # noqa: E402  (after the path)

PARTS = ("integrator", "solver", "joint_friction", "self_collision")
VARIANTS = ("stock", *PARTS, "integrator+joint_friction+self_collision", "all")
DEFAULT_COMMANDS = ((1.0, 0.5, 0.0), (1.0, 0.0, 0.0), (0.5, -0.5, 0.5), (0.0, 0.0, 0.0))


def parts_of(variant: str, flag: str = "--variants") -> tuple[str, ...]:
    """The settings a variant takes from the training model; SystemExit on an unknown one
    (naming the command-line ``flag`` it came from)."""
    parts = {"stock": (), "all": PARTS}.get(variant, tuple(variant.split("+")))
    bad = [p for p in parts if p not in PARTS]
    if bad:
        raise SystemExit(f"error: {flag} {variant}: unknown {bad}; the parts are "
                         f"{', '.join(PARTS)} (joined by '+'), or stock, all")
    return parts


@functools.lru_cache(maxsize=None)
def training_model(env_name: str, physics: str = "", overrides: tuple[str, ...] = ()):
    """The MuJoCo model the task's MJX model is built from: its defaults with ``physics``
    (a policy file's record, as JSON) and dotted ``overrides`` of the env config ("env."
    may lead them), read, never changed."""
    import envs  # noqa: F401  (registers the task definitions)
    from jaxloco.evaluation.evaluate import trained_config
    from jaxloco.running.experiment import override_env
    from jaxloco.tasks import get_task

    task = get_task(env_name)
    meta = {"env": env_name, "physics": json.loads(physics) if physics else None}
    config = override_env(env_name, trained_config(task, meta, env_name),
                          [o if o.startswith("env.") else f"env.{o}" for o in overrides])
    return task.make(config).mj_model


def scene(policy, variant: str, train_overrides: tuple[str, ...] = ()):
    """The stock scene with ``variant``'s settings taken from the policy's training model
    (its file's physics, then ``train_overrides``, e.g. for a file without them)."""
    from jaxloco.evaluation.sim2sim import native_model

    return with_training(native_model(policy.meta["robot"]), policy, parts_of(variant),
                         train_overrides)


def with_training(model, policy, parts: tuple[str, ...], train_overrides: tuple[str, ...] = ()):
    """``model`` (a native scene with the policy's robot) with the settings ``parts`` set to
    the policy's training model's, in place; returned."""
    import mujoco
    import numpy as np

    if not parts:
        return model
    train = training_model(policy.meta["env"], json.dumps(policy.meta.get("physics") or {}),
                           tuple(train_overrides))
    if "integrator" in parts:
        model.opt.timestep, model.opt.integrator = train.opt.timestep, train.opt.integrator
        euler_damp = int(mujoco.mjtDisableBit.mjDSBL_EULERDAMP)
        model.opt.disableflags = ((model.opt.disableflags & ~euler_damp)
                                  | (train.opt.disableflags & euler_damp))
    if "solver" in parts:
        model.opt.iterations, model.opt.ls_iterations = (train.opt.iterations,
                                                         train.opt.ls_iterations)
    if "joint_friction" in parts:
        for name in policy.joint_names:
            model.dof_frictionloss[model.joint(name).dofadr[0]] = (
                train.dof_frictionloss[train.joint(name).dofadr[0]])
    if "self_collision" in parts:
        robot = model.geom_bodyid != 0
        on = (model.geom_contype != 0) | (model.geom_conaffinity != 0)
        # robot shapes: contype 2, conaffinity 1; the world's: 1 and 1. A pair collides if
        # (contype_a & conaffinity_b) | (contype_b & conaffinity_a): robot-world yes,
        # robot-robot no.
        model.geom_contype[:] = np.where(on, np.where(robot, 2, 1), 0)
        model.geom_conaffinity[:] = np.where(on, 1, 0)
    return model


def run_variant(job: tuple) -> dict:
    import numpy as np

    from jaxloco.deployment.numpy_policy import NumpyPolicy
    from jaxloco.evaluation.sim2sim import evaluate_native

    path, variant, commands, episodes, seconds, seed, train_set = job
    policy = NumpyPolicy.load(path)
    model = scene(policy, variant, train_set)
    report = evaluate_native(policy, np.asarray(commands), episodes, seconds, seed=seed,
                             model=model)
    return {"variant": variant, "timestep": float(model.opt.timestep),
            "integrator": int(model.opt.integrator), "iterations": int(model.opt.iterations),
            "overall": report["overall"], "per_command": report["per_command"]}


def against_mjx(row: dict, mjx: dict) -> None:
    """Each error over MJX's, overall (the MJX mean over the same commands) and per command."""
    key = lambda c: tuple(round(float(x), 3) for x in c["command"])  # noqa: E731
    ref = {key(c): c for c in mjx["per_command"]}
    missing = [c["command"] for c in row["per_command"] if key(c) not in ref]
    if missing:
        raise SystemExit(f"error: --mjx has no results for commands {missing}")
    for err in ("lin_vel_error", "ang_vel_error"):
        for c in row["per_command"]:
            c[f"{err}_over_mjx"] = c[err] / ref[key(c)][err]
        mean = sum(ref[key(c)][err] for c in row["per_command"]) / len(row["per_command"])
        row["overall"][f"{err}_over_mjx"] = row["overall"][err] / mean


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--policy", required=True)
    parser.add_argument("--command", nargs=3, type=float, action="append",
                        metavar=("VX", "VY", "WZ"), help="repeat for several (default: four)")
    parser.add_argument("--grid", action="store_true",
                        help="the task's evaluation grid (eval.py's default) instead")
    parser.add_argument("--episodes", type=int, default=2, help="per command and variant")
    parser.add_argument("--seconds", type=float, default=20.0)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--variants", nargs="+", default=list(VARIANTS),
                        help=f"stock, all, or {', '.join(PARTS)} joined by '+'")
    parser.add_argument("--mjx", type=Path, help="eval.py JSON of the same policy in MJX")
    parser.add_argument("--jobs", type=int, default=2, help="variants run in parallel")
    parser.add_argument("--train-set", nargs="+", default=[], metavar="FIELD=VALUE",
                        help="env config overrides of the training model (env.physics.joint_"
                        "frictionloss=0 ...), after the policy file's own physics; for files "
                        "exported without them, whose training model is the task's default")
    parser.add_argument("--out", type=Path, help="also write the JSON here")
    args = parser.parse_args()
    if not Path(args.policy).is_file():
        raise SystemExit(f"error: --policy {args.policy}: no such file")
    for v in args.variants:
        parts_of(v)
    mjx = json.loads(args.mjx.read_text()) if args.mjx else None
    if mjx is not None and "per_command" not in mjx:
        raise SystemExit(f"error: --mjx {args.mjx} is not an eval.py report of a velocity task")
    from jaxloco.deployment.numpy_policy import NumpyPolicy

    meta = NumpyPolicy.load(args.policy).meta  # the workers load their own copy
    commands = DEFAULT_COMMANDS if not args.command else args.command
    if args.grid:
        import envs  # noqa: F401  (registers the task definitions)
        from jaxloco.evaluation import evaluate as ev
        from jaxloco.tasks import get_task

        task = get_task(meta["env"])
        commands = ev.command_grid(ev.grid_for(task.config().commands)).tolist()
    commands = [tuple(float(x) for x in c) for c in commands]
    jobs = [(args.policy, v, commands, args.episodes, args.seconds, args.seed,
             tuple(args.train_set)) for v in args.variants]
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        rows = list(pool.map(run_variant, jobs))
    stock = next((r for r in rows if r["variant"] == "stock"), None)
    for row in rows:
        if mjx is not None:
            against_mjx(row, mjx)
        if stock is not None:
            for err in ("lin_vel_error", "ang_vel_error"):
                row["overall"][f"{err}_over_stock"] = row["overall"][err] / stock["overall"][err]
        o = row["overall"]
        print(json.dumps({"variant": row["variant"], **{k: round(v, 4) for k, v in o.items()
                                                        if isinstance(v, float)}}), flush=True)
    result = {"policy": args.policy,
              "train_physics": meta.get("physics") or "the task's defaults",
              "train_set": args.train_set, "commands": commands, "episodes": args.episodes,
              "seed": args.seed, "device": "cpu (native MuJoCo)", "rows": rows}
    write_json(args.out, result, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
