"""Which leg shapes matter on stairs: a policy climbs native box stairs (stock model, CPU)
with every collision shape of the stock robot, and again with only the feet and chosen
collider sets colliding (with the floor and the stairs, as in the MJX training model), one
choice per row; JSON out.

    python bench/stairs_colliders.py --policy policies/h1_rough.npz --step-height 0.23 \\
        --sets all none knees,upper_shins knees,shins --episodes 10

A set that makes the policy fail where the stock model does, and pass where feet only pass,
holds the contacts that decide the climb: it is a candidate for env.physics.colliders.
--train-parts integrator+solver+joint_friction also sets those settings of the scene to the
policy's training model's (as bench/sim2sim_gap.py's variants do). "all" is the stock model
unchanged (every shape, self-collisions included); "none" is the feet only; other entries name
the robot's ``Robot.colliders`` sets (shapes jaxloco adds, such as H1's upper_shins, are added
to the stock model for this).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from jaxloco.running.rundir import write_json  # noqa: E402  (after the path)


def collider_sets(robot, sets: str) -> tuple[str, ...]:
    """A --sets entry other than "all" as ``Robot.colliders`` names ("none": no set);
    SystemExit on a set the robot has not."""
    from jaxloco.sim.robot import collider_geoms

    names = () if sets == "none" else tuple(sets.split(","))
    try:
        collider_geoms(robot, names)
    except ValueError as err:
        raise SystemExit(f"error: --sets {sets}: {err}") from None
    return names


def scene(robot, step_height: float, sets: str):
    """The stairs scene with the stock robot, only the feet and ``sets`` colliding (unless
    ``sets`` is "all"); SystemExit on a set the robot has not or a shape its model lacks."""
    from jaxloco.evaluation.sim2sim import collide_only, stairs_model, stock_spec

    spec = stock_spec(robot.name)
    if sets != "all":
        try:
            collide_only(spec, robot, collider_sets(robot, sets))
        except ValueError as err:
            raise SystemExit(f"error: --sets {sets}: {err}") from None
    return stairs_model(robot.name, step_height, spec=spec)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--policy", type=Path, default=Path("policies/h1_rough.npz"))
    parser.add_argument("--step-height", type=float, default=0.23)
    parser.add_argument("--sets", nargs="+", default=["all", "none", "knees,upper_shins"])
    parser.add_argument("--speeds", type=float, nargs="+", default=[0.5, 0.8],
                        help="forward commands, m/s")
    parser.add_argument("--episodes", type=int, default=10, help="per speed")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--train-parts", default="stock",
                        help="settings taken from the training model, as a bench/sim2sim_gap.py "
                        "variant (e.g. integrator+solver+joint_friction; default stock: none; "
                        "its colliders are what --sets chooses, so all means the others)")
    parser.add_argument("--out", type=Path)
    args = parser.parse_args()

    import numpy as np

    from bench.sim2sim_gap import parts_of, with_training
    from jaxloco.deployment.numpy_policy import NumpyPolicy
    from jaxloco.evaluation.sim2sim import evaluate_stairs
    from jaxloco.robots import get_robot

    parts = parts_of(args.train_parts, "--train-parts")
    if "colliders" in parts and args.train_parts != "all":
        raise SystemExit("error: --train-parts: the colliders are what --sets chooses")
    parts = tuple(p for p in parts if p != "colliders")  # "all": every other part
    policy = NumpyPolicy.load(args.policy)
    robot = get_robot(policy.meta["robot"])
    for sets in args.sets:  # every choice is checked before the first runs
        if sets != "all":
            collider_sets(robot, sets)
    commands = np.array([[v, 0.0, 0.0] for v in args.speeds])
    rows = []
    for sets in args.sets:
        model = with_training(scene(robot, args.step_height, sets), policy, parts)
        start = time.perf_counter()
        report = evaluate_stairs(policy, args.step_height, commands, args.episodes,
                                 seed=args.seed, model=model)
        seconds = round(time.perf_counter() - start, 1)
        row = {"sets": sets, "train_parts": args.train_parts, "step_height": args.step_height,
               "seconds": seconds, "per_command": report["per_command"]}
        rows.append(row)
        print(json.dumps(row), flush=True)
    write_json(args.out, {"policy": str(args.policy), "rows": rows})
    return 0


if __name__ == "__main__":
    sys.exit(main())
