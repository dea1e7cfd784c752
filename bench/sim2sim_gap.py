"""Where a policy's native-MuJoCo tracking differs from MJX's: the stock scene, then the stock
scene with one physics setting at a time set to the training model's, then all of them; JSON
out. Native MuJoCo on the CPU, no JAX in the loop.

    python bench/sim2sim_gap.py --policy policies/g1_flat.npz
    python bench/sim2sim_gap.py --policy policies/g1_flat.npz --grid --episodes 1 \\
        --mjx results/g1_flat-pairs-h100/eval.json --out /tmp/sim2sim_gap.json
    python bench/sim2sim_gap.py --policy policies/g1_rough.npz --levels 9 --command 1 0 0 \\
        --variants stock colliders all --episodes 20

On a terrain task, --levels / --terrain-types run every variant on the task's height field
(placed as ``eval.py --backend mujoco --levels`` places them: the same tiles, and the same
starts at the same --seed, whose default here is 1 and there 0), and each row adds the
success (no fall) per terrain type and level. --boxes runs them on the stairs and boxes
tiles built from boxes instead (as ``eval.py --scene boxes``: every such tile at every level
built, episodes on those types only).

(results/g1_flat-h100/sim2sim_gap.json is the flat run on the first g1_flat policy, git show
e4ee531:policies/g1_flat.npz, with --mjx results/g1_flat-h100/eval.json, from before the
foot_friction and colliders parts: its "all" is the first four.)

Variants (each on the stock Menagerie scene, as ``eval.py --backend mujoco`` runs it, every
collision shape colliding unless "colliders" says otherwise):
  stock             the scene as eval.py's native backend runs it;
  integrator        the training model's timestep and integrator (Euler, Euler damping off);
  solver            the training model's Newton iterations and line-search iterations;
  joint_friction    the training model's dry friction on the policy's joints;
  self_collision    the robot's shapes collide with the world only, not with each other (as
                    trained by a policy without ``physics.self_collisions``; for one with
                    them, this also drops the contacts it trained with);
  foot_friction     every colliding shape of the foot bodies gets the training model's foot
                    friction (the stock G1's feet have 0.6 and win their contacts by
                    priority; g1_rough's training model has 1.0, which its randomisation
                    redraws per episode from U(0.5, 1.25));
  colliders         of the robot's shapes only the training model's touch anything: the feet
                    and its ``physics.colliders`` sets, with the world and not with each
                    other (so the legs pass through a stair edge, as in training; the
                    training model's self-collision pairs go too, and a torso on the ground
                    is no longer seen, see ``sim2sim.collide_only``);
  A+B...            several of them together; "all" is all six.
A probe, which is no training setting (not in "all"):
  big_foot_spheres  every colliding sphere of the foot bodies (the G1's 5 mm heel and toe
                    spheres) gets a 2 cm radius, its centre raised by the difference so that
                    its lowest point stays: whether a small sphere's contact with a height
                    field is what fails (the training model keeps the stock spheres).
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

PARTS = ("integrator", "solver", "joint_friction", "self_collision", "foot_friction",
         "colliders")
PROBES = ("big_foot_spheres",)
BIG_FOOT_SPHERE = 0.02
"""The big_foot_spheres probe's radius, m."""
VARIANTS = ("stock", *PARTS, "integrator+joint_friction+self_collision", "all")
DEFAULT_COMMANDS = ((1.0, 0.5, 0.0), (1.0, 0.0, 0.0), (0.5, -0.5, 0.5), (0.0, 0.0, 0.0))


def parts_of(variant: str, flag: str = "--variants") -> tuple[str, ...]:
    """The settings a variant takes from the training model; SystemExit on an unknown one
    (naming the command-line ``flag`` it came from)."""
    parts = {"stock": (), "all": PARTS}.get(variant, tuple(variant.split("+")))
    bad = [p for p in parts if p not in PARTS + PROBES]
    if bad:
        raise SystemExit(f"error: {flag} {variant}: unknown {bad}; the parts are "
                         f"{', '.join(PARTS + PROBES)} (joined by '+'), or stock, all")
    return parts


@functools.lru_cache(maxsize=None)
def training_config(env_name: str, physics: str = "", overrides: tuple[str, ...] = ()):
    """The task's env config with the physics the policy trained with: its defaults with
    ``physics`` (a policy file's record, as JSON) and dotted ``overrides`` of the env config
    ("env." may lead them). The terrain is the task's default (``policy_config`` has the
    file's)."""
    import envs  # noqa: F401  (registers the task definitions)
    from jaxloco.evaluation.evaluate import trained_config
    from jaxloco.running.experiment import override_env
    from jaxloco.tasks import get_task

    meta = {"env": env_name, "physics": json.loads(physics) if physics else None}
    return override_env(env_name, trained_config(get_task(env_name), meta, env_name),
                        [o if o.startswith("env.") else f"env.{o}" for o in overrides])


@functools.lru_cache(maxsize=None)
def training_model(env_name: str, physics: str = "", overrides: tuple[str, ...] = ()):
    """The MuJoCo model the task's MJX model is built from (``training_config``'s), read,
    never changed."""
    from jaxloco.tasks import get_task

    config = training_config(env_name, physics, overrides)  # registers the tasks first
    return get_task(env_name).make(config).mj_model


def recorded_physics(policy) -> str:
    """The policy file's training physics as JSON ("{}" for a file without it): a cache key."""
    return json.dumps(policy.meta.get("physics") or {})


def policy_config(policy):
    """The policy's task config as it trained (its file's terrain and physics), as eval.py
    reads it: ``jaxloco.sim.terrain.of_config`` gives its height field, ``reset.pos_xy`` the
    spread of its starts around a tile's centre."""
    import envs  # noqa: F401  (registers the task definitions)
    from jaxloco.evaluation.evaluate import policy_task

    return policy_task(policy.meta)[2]


def scene(policy, variant: str, train_overrides: tuple[str, ...] = (), terrain=None,
          box_tiles=None):
    """The stock scene (on ``terrain``'s height field, if given, or its ``box_tiles`` built
    from boxes: ``native_model``) with ``variant``'s settings taken from the policy's training
    model (its file's physics, then ``train_overrides``, e.g. for a file without them)."""
    from jaxloco.evaluation.sim2sim import collide_only, native_model, stock_spec
    from jaxloco.robots import get_robot

    parts = parts_of(variant)
    spec = stock_spec(policy.meta["robot"])
    if "colliders" in parts:  # on the spec: the robot's own shapes are named there
        physics = training_config(policy.meta["env"], recorded_physics(policy),
                                  tuple(train_overrides)).physics
        collide_only(spec, get_robot(policy.meta["robot"]), tuple(physics.colliders))
    if "big_foot_spheres" in parts:
        big_foot_spheres(spec, get_robot(policy.meta["robot"]).foot_bodies)
    return with_training(native_model(policy.meta["robot"], terrain, spec, box_tiles), policy,
                         parts, train_overrides)


def big_foot_spheres(spec, foot_bodies: tuple[str, ...], radius: float = BIG_FOOT_SPHERE) -> int:
    """The big_foot_spheres probe on a stock spec, in place: each colliding sphere of the
    foot bodies gets ``radius``, its centre raised (in the body's frame) so that its lowest
    point stays. Returns how many it changed (a SystemExit if none)."""
    import mujoco

    changed = 0
    for body in foot_bodies:
        for geom in spec.body(body).geoms:
            if geom.type != mujoco.mjtGeom.mjGEOM_SPHERE or not (geom.contype or geom.conaffinity):
                continue
            geom.pos = [geom.pos[0], geom.pos[1], geom.pos[2] + radius - geom.size[0]]
            geom.size = [radius, 0.0, 0.0]
            changed += 1
    if not changed:
        raise SystemExit("error: big_foot_spheres: the feet have no colliding spheres")
    return changed


def with_training(model, policy, parts: tuple[str, ...], train_overrides: tuple[str, ...] = ()):
    """``model`` (a native scene with the policy's robot) with the settings ``parts`` set to
    the policy's training model's, in place; returned. ("colliders" is left to ``scene``,
    which sets it on the spec.)"""
    import mujoco
    import numpy as np

    from jaxloco.robots import get_robot

    if not parts:
        return model
    train = training_model(policy.meta["env"], recorded_physics(policy), tuple(train_overrides))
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
    if "foot_friction" in parts:  # every shape of the foot bodies (the stock's are unnamed)
        robot = get_robot(policy.meta["robot"])
        nominal = {float(train.geom(n).friction[0]) for names in robot.foot_geoms
                   for n in names}
        if len(nominal) != 1:
            raise ValueError(f"foot_friction: the training feet have frictions {nominal}")
        bodies = [model.body(b).id for b in robot.foot_bodies]
        colliding = (model.geom_contype != 0) | (model.geom_conaffinity != 0)
        model.geom_friction[np.isin(model.geom_bodyid, bodies) & colliding, 0] = nominal.pop()
    if "self_collision" in parts:
        robot = model.geom_bodyid != 0
        on = (model.geom_contype != 0) | (model.geom_conaffinity != 0)
        # robot shapes: contype 2, conaffinity 1; the world's: 1 and 1. A pair collides if
        # (contype_a & conaffinity_b) | (contype_b & conaffinity_a): robot-world yes,
        # robot-robot no.
        model.geom_contype[:] = np.where(on, np.where(robot, 2, 1), 0)
        model.geom_conaffinity[:] = np.where(on, 1, 0)
    return model


def run_variant(job: dict) -> dict:
    """One variant's native episodes (``job``: main's arguments for it); its report row."""
    import numpy as np

    from jaxloco.deployment.numpy_policy import NumpyPolicy
    from jaxloco.evaluation.sim2sim import evaluate_native
    from jaxloco.sim import terrain as T

    policy = NumpyPolicy.load(job["policy"])
    config = policy_config(policy)
    tiles = job["box_tiles"]
    on_tiles = job["levels"] is not None or job["terrain_types"] is not None or bool(tiles)
    terrain = T.of_config(config) if on_tiles else None
    model = scene(policy, job["variant"], job["train_set"], terrain, tiles)
    report = evaluate_native(policy, np.asarray(job["commands"]), job["episodes"],
                             job["seconds"], seed=job["seed"], model=model, terrain=terrain,
                             levels=job["levels"], terrain_types=job["terrain_types"],
                             pos_xy=config.reset.pos_xy)
    return {"variant": job["variant"], "timestep": float(model.opt.timestep),
            "integrator": int(model.opt.integrator), "iterations": int(model.opt.iterations),
            **{k: report[k] for k in ("overall", "per_command", "per_terrain_type",
                                      "per_level") if k in report}}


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
                        help=f"stock, all, or {', '.join(PARTS + PROBES)} joined by '+'")
    parser.add_argument("--mjx", type=Path, help="eval.py JSON of the same policy in MJX")
    parser.add_argument("--jobs", type=int, default=2, help="variants run in parallel")
    parser.add_argument("--train-set", nargs="+", default=[], metavar="FIELD=VALUE",
                        help="env config overrides of the training model (env.physics.joint_"
                        "frictionloss=0 ...), after the policy file's own physics; for files "
                        "exported without them, whose training model is the task's default")
    parser.add_argument("--levels", type=int, nargs="+", default=None,
                        help="terrain task: run on these levels of its height field")
    parser.add_argument("--terrain-types", nargs="+", default=None, metavar="TYPE",
                        help="terrain task: run on these sub-terrains (default with --levels: "
                        "all)")
    parser.add_argument("--boxes", action="store_true",
                        help="terrain task: the stairs and boxes tiles built from boxes, as "
                        "eval.py --scene boxes")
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

    policy = NumpyPolicy.load(args.policy)  # the workers load their own copy
    meta = policy.meta
    if (args.levels or args.terrain_types or args.boxes) and not meta.get("terrain"):
        raise SystemExit(f"error: --levels / --terrain-types / --boxes: {args.policy} was "
                         f"trained on a flat task ({meta['env']})")
    types, tiles = args.terrain_types, None
    if args.boxes:  # the tiles to build and the types to place on, once for every variant
        from jaxloco.evaluation.tiles import TileSelectionError, box_tiles
        from jaxloco.sim import terrain as T

        try:
            types, tiles = box_tiles(T.of_config(policy_config(policy)), args.levels,
                                     args.terrain_types)
        except TileSelectionError as err:
            raise SystemExit(f"error: --boxes: {err}")
    commands = DEFAULT_COMMANDS if not args.command else args.command
    if args.grid:
        import envs  # noqa: F401  (registers the task definitions)
        from jaxloco.evaluation import evaluate as ev
        from jaxloco.tasks import get_task

        task = get_task(meta["env"])
        commands = ev.command_grid(ev.grid_for(task.config().commands)).tolist()
    commands = [tuple(float(x) for x in c) for c in commands]
    jobs = [{"policy": args.policy, "variant": v, "commands": commands,
             "episodes": args.episodes, "seconds": args.seconds, "seed": args.seed,
             "train_set": tuple(args.train_set), "levels": args.levels,
             "terrain_types": types, "box_tiles": tiles} for v in args.variants]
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
        success = {t: round(r["success_rate"], 3)
                   for t, r in row.get("per_terrain_type", {}).items()}
        print(json.dumps({"variant": row["variant"], **{k: round(v, 4) for k, v in o.items()
                                                        if isinstance(v, float)},
                          **({"success": success} if success else {})}), flush=True)
    result = {"policy": args.policy,
              "train_physics": meta.get("physics") or "the task's defaults",
              "train_set": args.train_set, "commands": commands, "episodes": args.episodes,
              "seed": args.seed, "levels": args.levels, "terrain_types": args.terrain_types,
              "scene": ("boxes" if args.boxes else "height field"
                        if args.levels or args.terrain_types else "floor"),
              "device": "cpu (native MuJoCo)", "rows": rows}
    write_json(args.out, result, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
