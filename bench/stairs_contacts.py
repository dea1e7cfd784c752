"""Where a policy's legs touch native box stairs: for each robot body other than the feet (the
ankle links), how many control steps have it touching a riser or tread, and for the shin
(knee link) where along it (its local z, m below the knee axis) the contacts are; stock
model, every collision shape, upright states only (base tilt under 0.4 rad: falls
excluded); JSON out.

    python bench/stairs_contacts.py --policy policies/h1_rough.npz --step-height 0.2 0.23
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import Counter
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from jaxloco.running.rundir import write_json  # noqa: E402  (after the path)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--policy", type=Path, default=Path("policies/h1_rough.npz"))
    parser.add_argument("--step-height", type=float, nargs="+", default=[0.2, 0.23])
    parser.add_argument("--speeds", type=float, nargs="+", default=[0.5, 0.8])
    parser.add_argument("--episodes", type=int, default=10, help="per speed and height")
    parser.add_argument("--shin-body", default="knee_link", help="body suffix of the shin")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path)
    args = parser.parse_args()

    import numpy as np

    from jaxloco.deployment.numpy_policy import NumpyPolicy
    from jaxloco.evaluation.sim2sim import evaluate_stairs, rotation_matrix, stairs_model

    policy = NumpyPolicy.load(args.policy)
    commands = np.array([[v, 0.0, 0.0] for v in args.speeds])
    rows = []
    for height in args.step_height:
        model = stairs_model(policy.meta["robot"], height)
        steps = {model.geom(f"step{i}").id for i in range(8)}
        bodies, shin_z, upright = Counter(), [], [0]

        def log(sim) -> bool:
            """Count one control step's stair contacts; end the episode once tilted."""
            d = sim.data
            if rotation_matrix(d.qpos[3:7])[2, 2] < np.cos(0.4):
                return True
            upright[0] += 1
            touching = set()
            for c in d.contact[: d.ncon]:
                for mine, other in ((c.geom1, c.geom2), (c.geom2, c.geom1)):
                    body = int(model.geom_bodyid[mine])
                    name = model.body(body).name
                    if other not in steps or body == 0 or "ankle" in name:
                        continue  # not a stair contact, or a foot (ankle link)
                    touching.add(name)
                    if name.endswith(args.shin_body):
                        local = d.xmat[body].reshape(3, 3).T @ (c.pos - d.xpos[body])
                        shin_z.append(float(local[2]))
            bodies.update(touching)
            return False

        evaluate_stairs(policy, height, commands, args.episodes, seed=args.seed, model=model,
                        on_step=log)
        upright_steps = upright[0]
        z = -np.asarray(shin_z)
        row = {"step_height": height, "upright_control_steps": upright_steps,
               "steps_touching_by_body": dict(bodies.most_common()),
               "shin_contacts": len(z),
               "shin_depth_below_knee_axis_quantiles": dict(zip(
                   ("0", "10", "25", "50", "75", "90", "100"),
                   np.quantile(z, [0, .1, .25, .5, .75, .9, 1]).round(3).tolist()))
               if len(z) else {},
               "shin_share_within_0.25m": float(np.mean(z <= 0.25)) if len(z) else None}
        rows.append(row)
        print(json.dumps(row), flush=True)
    write_json(args.out, {"policy": str(args.policy), "episodes": args.episodes,
                          "speeds": args.speeds, "rows": rows})
    return 0


if __name__ == "__main__":
    sys.exit(main())
