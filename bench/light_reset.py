"""How a light auto-reset's observation (RobotEnv.light_autoreset) compares with the placed
reset's (MJX kinematics, com and contacts) over many resets, same keys; JSON out.

    python bench/light_reset.py --env h1_rough g1_rough --num-resets 256
    python bench/light_reset.py --env h1_flat -- env.reset.joint_pos_noise=0.1

Each reset starts from a fresh env's state on a random tile of every level and type (with
terrain). Per env: the largest difference of the policy observation and of the critic's
other inputs, and the critic's foot-contact flags: how many the placed reset has, how many
of those the light one misses, and how many it reports that the placed one does not.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from jaxloco.running.rundir import write_json  # noqa: E402  (after the path)


def compare(env, n: int, seed: int) -> dict:
    import jax
    import numpy as np

    def curriculum(state, key):
        cur = env.next_curriculum(state, key)
        if env.terrain is not None:
            k_level, k_type = jax.random.split(key)
            cur = {**cur, "terrain_level": jax.random.randint(
                       k_level, (), 0, env.config.terrain.num_levels),
                   "terrain_type": jax.random.randint(k_type, (), 0,
                                                      env.config.terrain.num_cols)}
        return cur

    def reset(light):
        return jax.jit(jax.vmap(lambda s, k: env._reset(k, curriculum(s, k), light=light)))

    keys = jax.random.split(jax.random.PRNGKey(seed), n)
    states = jax.jit(jax.vmap(env.reset))(keys)
    light, placed = reset(True)(states, keys), reset(False)(states, keys)
    start = env.observation_size["state"][0]
    feet = slice(start, start + env.robot.num_feet)
    lp, pp = (np.asarray(s.obs["privileged_state"]) for s in (light, placed))
    rest = np.ones(lp.shape[1], bool)
    rest[feet] = False
    lc, pc = lp[:, feet] > 0.5, pp[:, feet] > 0.5
    return {
        "resets": n, "feet": int(pc.size),
        "policy_obs_max_diff": float(np.abs(np.asarray(light.obs["state"])
                                            - np.asarray(placed.obs["state"])).max()),
        "critic_other_max_diff": float(np.abs(lp[:, rest] - pp[:, rest]).max()),
        "placed_contacts": int(pc.sum()), "light_contacts": int(lc.sum()),
        "missed_by_light": int((pc & ~lc).sum()), "light_only": int((lc & ~pc).sum()),
        "flags_agree": float((lc == pc).mean()),
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--env", nargs="+", default=["h1_rough"])
    parser.add_argument("--num-resets", type=int, default=256)
    parser.add_argument("--seed", type=int, default=3)
    parser.add_argument("overrides", nargs="*", help="config overrides, as for train.py")
    parser.add_argument("--out", type=Path, help="also write the JSON here")
    args = parser.parse_args()

    from jaxloco import config as cfglib
    import envs  # noqa: F401  (registers the task definitions)
    from jaxloco.running import experiment

    rows = []
    for name in args.env:
        config = cfglib.override(experiment.default_config(name), args.overrides)
        row = {"env": name, **compare(experiment.build_env(config), args.num_resets, args.seed)}
        print(json.dumps(row), flush=True)
        rows.append(row)
    write_json(args.out, rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
