"""How deep a terrain policy's foot shapes sink into the height field in native MuJoCo: each
control step, the height of every foot sphere's centre over the terrain surface straight
above or below it (a ray onto the scene's ground, as the native height scan reads it); JSON
out. On the CPU, no JAX in the loop.

    python bench/foot_depth.py --policy policies/g1_rough.npz --levels 9 \\
        --terrain-types pyramid_stairs boxes --episodes 4 --variants stock colliders

A centre under the surface (a negative height) is a sphere inside the terrain: native MuJoCo
let it in. Per variant (bench/sim2sim_gap.py's scenes) and episode: control steps run (to
a fall or the end), the lowest centre height and the share of steps with some centre under
the surface. Only spherical foot shapes are read (the G1's; the H1's feet are capsules). A
fall ends an episode by base height and tilt (not torso contact, which the "colliders" scene
cannot see) or a non-finite state. The starts are drawn here (within the task's reset
spread of the tile centre, random yaw), not eval.py's.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from jaxloco.running.rundir import write_json  # noqa: E402  (after the path)


def episode_depths(sim, start, yaw: float, command, steps: int, spheres) -> dict:
    """One native episode from ``start``: its control steps and foot-centre heights."""
    import numpy as np

    sim.reset(start, yaw=yaw)
    lowest, under, run = np.inf, 0, 0
    for _ in range(steps):
        sim.step(command)
        d = sim.data
        if not np.all(np.isfinite(d.qpos)):
            break
        pos = d.geom_xpos[spheres]
        height = pos[:, 2] - sim.ground(pos[:, :2])
        lowest, run = min(lowest, float(height.min())), run + 1
        under += int(height.min() < 0)
        if sim.fell(sim.ground(d.qpos[None, :2])[0], torso=False):
            break
    return {"steps": run, "lowest_centre_m": lowest, "share_under": under / max(run, 1)}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--policy", type=Path, default=Path("policies/g1_rough.npz"))
    parser.add_argument("--levels", type=int, nargs="+", default=[9])
    parser.add_argument("--terrain-types", nargs="+", default=None, metavar="TYPE")
    parser.add_argument("--episodes", type=int, default=4, help="per variant")
    parser.add_argument("--variants", nargs="+", default=["stock", "colliders"])
    parser.add_argument("--speed", type=float, default=1.0, help="forward command, m/s")
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path)
    args = parser.parse_args()

    import mujoco
    import numpy as np

    from bench.sim2sim_gap import parts_of, policy_config, scene
    from jaxloco.deployment.numpy_policy import NumpyPolicy
    from jaxloco.evaluation.sim2sim import NativeRobot
    from jaxloco.evaluation.tiles import column_types, terrain_columns, tile_placement
    from jaxloco.robots import get_robot
    from jaxloco.sim import terrain as T

    for v in args.variants:
        parts_of(v)
    policy = NumpyPolicy.load(args.policy)
    config = policy_config(policy)
    terrain = T.of_config(config)
    if terrain is None:
        raise SystemExit(f"error: --policy {args.policy} was trained on a flat task")
    cfg = terrain.config
    levels, cols = tile_placement(args.episodes, cfg.num_levels, cfg.num_cols, args.levels,
                                  terrain_columns(terrain, args.terrain_types))
    feet = get_robot(policy.meta["robot"]).foot_bodies
    steps = int(round(args.seconds / policy.meta["ctrl_dt"]))
    command = np.array([args.speed, 0.0, 0.0])
    rows = []
    for variant in args.variants:
        model = scene(policy, variant, terrain=terrain)
        bodies = [model.body(b).id for b in feet]
        spheres = [g for g in range(model.ngeom) if model.geom_bodyid[g] in bodies
                   and model.geom_type[g] == mujoco.mjtGeom.mjGEOM_SPHERE
                   and (model.geom_contype[g] or model.geom_conaffinity[g])]
        if not spheres:
            raise SystemExit(f"error: {policy.meta['robot']}'s feet have no spheres to read")
        sim, rng = NativeRobot(policy, model), np.random.default_rng(args.seed)
        for e in range(args.episodes):
            spread = config.reset.pos_xy
            start = terrain.origins[levels[e], cols[e], :2] + rng.uniform(-spread, spread, 2)
            row = {"variant": variant, "terrain_type": str(column_types(terrain)[cols[e]]),
                   "level": int(levels[e]),
                   **episode_depths(sim, start, float(rng.uniform(-np.pi, np.pi)), command,
                                    steps, spheres)}
            rows.append(row)
            print(json.dumps(row), flush=True)
    write_json(args.out, {"policy": str(args.policy), "levels": args.levels,
                          "terrain_types": args.terrain_types, "episodes": args.episodes,
                          "variants": args.variants, "speed": args.speed,
                          "seconds": args.seconds, "seed": args.seed,
                          "device": "cpu (native MuJoCo)", "rows": rows})
    return 0


if __name__ == "__main__":
    sys.exit(main())
