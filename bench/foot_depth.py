"""How deep a terrain policy's foot shapes go into the terrain in native MuJoCo: each
control step, the height of every foot sphere's centre over the terrain surface straight
above or below it (a ray onto the scene's ground, as the native height scan reads it); JSON
out. On the CPU, no JAX in the loop.

    python bench/foot_depth.py --policy policies/g1_rough.npz --levels 9 \\
        --terrain-types pyramid_stairs boxes --episodes 4 --variants stock colliders

A centre under the surface (a negative height) is a sphere inside the terrain: native MuJoCo
let it in, or (beside a vertical riser of --boxes, whose top is above the centre) a sphere
pressed against the riser: there the reading is the riser's height, not a depth. So each
episode also reports the deepest penetration among the foot contacts MuJoCo found
(``deepest_contact_m``, the most negative contact distance; a contact it missed is not in
it). --boxes runs on the terrain's stairs and boxes tiles built from box geoms, every one at
every level (eval.py --scene boxes), episodes on the chosen ones. --mjx reads the centres in
MJX instead, against the height field's surface as MJX collides with it (no contact reading
there; ``--variants`` and ``--boxes`` do not apply).

Per variant (bench/sim2sim_gap.py's scenes) and episode: control steps run (to a fall or the
end), the lowest centre height, the share of steps with some centre under the surface and
the deepest contact. Only spherical foot shapes are read (the G1's; the H1's feet are
capsules). A fall ends an episode by base height and tilt (not torso contact, which the
"colliders" scene cannot see) or a non-finite state. The starts are drawn here (within the
task's reset spread of the tile centre, random yaw), not eval.py's.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from jaxloco.running.rundir import write_json  # noqa: E402  (after the path)


def foot_spheres(model, foot_bodies) -> list[int]:
    """The colliding sphere geoms of ``foot_bodies`` in ``model`` (an error if none)."""
    import mujoco

    bodies = [model.body(b).id for b in foot_bodies]
    spheres = [g for g in range(model.ngeom) if model.geom_bodyid[g] in bodies
               and model.geom_type[g] == mujoco.mjtGeom.mjGEOM_SPHERE
               and (model.geom_contype[g] or model.geom_conaffinity[g])]
    if not spheres:
        raise SystemExit("error: the robot's feet have no colliding spheres to read (the "
                         "H1's are capsules)")
    return spheres


def episode_depths(sim, start, yaw: float, command, steps: int, spheres) -> dict:
    """One native episode from ``start``: its control steps and foot-centre heights."""
    import numpy as np

    sim.reset(start, yaw=yaw)
    lowest, under, run, deepest = np.inf, 0, 0, 0.0
    for _ in range(steps):
        sim.step(command)
        d = sim.data
        if not np.all(np.isfinite(d.qpos)):
            break
        pos = d.geom_xpos[spheres]
        height = pos[:, 2] - sim.ground(pos[:, :2])
        lowest, run = min(lowest, float(height.min())), run + 1
        under += int(height.min() < 0)
        # the engine's own view: the deepest penetration among the foot-ground contacts it
        # found (the ground is the world body's)
        c = d.contact[:d.ncon]
        world = sim.model.geom_bodyid
        feet = ((np.isin(c.geom1, spheres) & (world[c.geom2] == 0))
                | (np.isin(c.geom2, spheres) & (world[c.geom1] == 0)))
        if feet.any():
            deepest = min(deepest, float(c.dist[feet].min()))
        if sim.fell(sim.ground(d.qpos[None, :2])[0], torso=False):
            break
    return {"steps": run, "lowest_centre_m": lowest, "share_under": under / max(run, 1),
            "deepest_contact_m": deepest}


def mjx_depths(policy, config, levels, terrain_types, episodes: int, speed: float,
               seconds: float, seed: int) -> list[dict]:
    """The same reading in MJX: the policy's training env (randomisation on, no observation
    noise) runs ``episodes`` episodes vmapped, placed on tiles as eval.py places them; each
    recorded qpos goes through the training model's kinematics, and every colliding foot
    sphere's centre is read against ``terrain.height_at``, the surface MJX collides with."""
    import dataclasses

    import jax.numpy as jnp
    import mujoco
    import numpy as np

    from jaxloco.evaluation import evaluate as ev
    from jaxloco.sim import terrain as T
    from jaxloco.tasks import get_task

    env_config = dataclasses.replace(ev.eval_env_config(config), episode_length_s=seconds)
    env = get_task(policy.meta["env"]).make(env_config)
    commands = np.tile(np.array([[speed, 0.0, 0.0]], np.float32), (episodes, 1))
    report = ev.evaluate(env, policy, commands, 1, seed=seed, record=episodes, levels=levels,
                         terrain_types=terrain_types)
    model, terrain = env.mj_model, env.terrain
    spheres = foot_spheres(model, env.robot.foot_bodies)
    cfg = terrain.config
    lv, co = ev.tile_placement(episodes, cfg.num_levels, cfg.num_cols, levels,
                               ev.terrain_columns(terrain, terrain_types))
    data, rows = mujoco.MjData(model), []
    for e, traj in enumerate(report["qpos"]):
        heights = []
        for q in np.asarray(traj):
            data.qpos[:] = q
            mujoco.mj_kinematics(model, data)
            pos = data.geom_xpos[spheres]
            ground = np.asarray(T.height_at(jnp.asarray(terrain.heights), terrain.x0,
                                            cfg.horizontal_scale, jnp.asarray(pos[:, :2])))
            heights.append((pos[:, 2] - ground).min())
        heights = np.asarray(heights)
        rows.append({"variant": "mjx", "terrain_type": str(T.TYPES[terrain.types[co[e]]]),
                     "level": int(lv[e]), "steps": len(heights),
                     "lowest_centre_m": float(heights.min()),
                     "share_under": float(np.mean(heights < 0))})
    return rows


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--policy", type=Path, default=Path("policies/g1_rough.npz"))
    parser.add_argument("--levels", type=int, nargs="+", default=[9])
    parser.add_argument("--terrain-types", nargs="+", default=None, metavar="TYPE")
    parser.add_argument("--episodes", type=int, default=4, help="per variant")
    parser.add_argument("--variants", nargs="+", default=None,
                        help="native scenes (bench/sim2sim_gap.py's; default stock colliders)")
    parser.add_argument("--speed", type=float, default=1.0, help="forward command, m/s")
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--boxes", action="store_true",
                        help="every stairs and boxes tile built from boxes (eval.py --scene "
                        "boxes) instead of the height field")
    parser.add_argument("--mjx", action="store_true",
                        help="read the feet in MJX (the training env) instead of native MuJoCo")
    parser.add_argument("--out", type=Path)
    args = parser.parse_args()
    if args.mjx and (args.boxes or args.variants):
        parser.error("--mjx reads the MJX training env: --boxes and --variants are native")
    variants = [] if args.mjx else (args.variants or ["stock", "colliders"])

    import numpy as np

    from bench.sim2sim_gap import parts_of, policy_config, scene
    from jaxloco.deployment.numpy_policy import NumpyPolicy
    from jaxloco.evaluation.sim2sim import NativeRobot
    from jaxloco.evaluation.tiles import (TileSelectionError, box_tiles, column_types,
                                          terrain_columns, tile_placement)
    from jaxloco.robots import get_robot
    from jaxloco.sim import terrain as T

    for v in variants:
        parts_of(v)
    policy = NumpyPolicy.load(args.policy)
    config = policy_config(policy)
    terrain = T.of_config(config)
    if terrain is None:
        raise SystemExit(f"error: --policy {args.policy} was trained on a flat task")
    cfg = terrain.config
    types, built = args.terrain_types, None
    try:
        if args.boxes:  # every stairs and boxes tile, built from boxes
            types, built = box_tiles(terrain, args.levels, types)
        levels, cols = tile_placement(args.episodes, cfg.num_levels, cfg.num_cols, args.levels,
                                      terrain_columns(terrain, types))
    except TileSelectionError as err:
        raise SystemExit(f"error: {err} (--levels / --terrain-types)")
    feet = get_robot(policy.meta["robot"]).foot_bodies
    steps = int(round(args.seconds / policy.meta["ctrl_dt"]))
    command = np.array([args.speed, 0.0, 0.0])
    rows = []
    if args.mjx:
        rows = mjx_depths(policy, config, args.levels, types, args.episodes, args.speed,
                          args.seconds, args.seed)
        for row in rows:
            print(json.dumps(row), flush=True)
    for variant in variants:
        model = scene(policy, variant, terrain=terrain, box_tiles=built)
        spheres = foot_spheres(model, feet)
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
                          "terrain_types": types, "episodes": args.episodes,
                          "variants": variants, "speed": args.speed,
                          "ground": "boxes" if args.boxes else "height field",
                          "seconds": args.seconds, "seed": args.seed,
                          "device": "cpu (MJX)" if args.mjx else "cpu (native MuJoCo)",
                          "rows": rows})
    return 0


if __name__ == "__main__":
    sys.exit(main())
