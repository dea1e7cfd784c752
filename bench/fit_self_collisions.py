"""Fit the G1's self-collision shapes (``jaxloco.robots.g1._SELF_ONLY``) to its stock meshes:
where a trained gait brings a wrist onto a hip, three primitives (a wrist capsule, a hip-roll
capsule and a hip-motor sphere) that give about the meshes' signed distance; JSON out. Native
MuJoCo and numpy on the CPU, no JAX; under a minute.

    python bench/fit_self_collisions.py [--policy policies/g1_flat.npz] [--steps 300] \\
        [--out results/g1_self_collisions.json]

(The shapes in jaxloco/robots/g1.py and results/g1_self_collisions.json were fitted over the
gait of the first g1_flat policy, git show e4ee531:policies/g1_flat.npz, trained without
them; the shipped file was trained with them.)

1. Record: the policy walks in the stock Menagerie G1 scene (mesh collisions, as
   ``eval.py --backend mujoco`` runs it) from the default pose for ``--steps`` control steps
   at each of six commands (COMMANDS); qpos after every step.
2. Mesh distance: per state and side, the smallest signed distance (``mj_geomDistance``)
   between the wrist's collision meshes (wrist_yaw_link, wrist_pitch_link) and the hip's
   (hip_roll_link, hip_pitch_link), and the world poses of the three bodies the shapes sit on.
   Both sides give one sample each (2 x 6 x steps samples); "touching" is a mesh distance < 0.
3. Fit: the shapes in left-side body frames (the right side mirrors y, as ``g1._mirror``):
   wrist capsule on wrist_yaw_link, hip-roll capsule on hip_roll_link, hip-motor sphere on
   hip_pitch_link; their distance is min(wrist-to-hip-roll capsule-capsule, wrist-to-motor
   capsule-sphere), in numpy. The objective is the mean squared error of the distance near
   contact (both clipped to +-3 cm, over samples where either is under 3 cm; in cm^2) plus
   twice the fraction of samples whose sign (touching or not) differs; bounded Powell from
   the hand-picked start (START) and five jittered ones, the best kept.
4. Report: the fitted shapes rounded to mm, in ``_SELF_ONLY``'s format (capsule end points
   x0, y0, z0, x1, y1, z1 and radius; sphere centre and radius), and their quality: the mean
   absolute distance error over samples whose mesh distance is under 3 cm, and, over the
   touching samples, true positives, false positives and false negatives ("quality": of the
   rounded shapes, what one would paste into g1.py; "quality_unrounded": the optimiser's
   own parameters, also in the JSON file). The same figures
   for the shapes now in ``g1._SELF_ONLY`` (same numpy distance), and, as a check of that
   code, its largest difference from MuJoCo's own distance between those shapes in the
   training model (``build_spec`` with the "wrists_hips" pairs on).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from jaxloco.running.rundir import write_json  # noqa: E402  (after the path)

from jaxloco.robots import g1  # noqa: E402  (after the path: the script runs from anywhere)

COMMANDS = ((1.0, 0.0, 0.0), (0.5, 0.0, 0.5), (1.0, 0.5, 0.0), (0.0, 0.0, 1.0),
            (0.5, -0.5, -0.5), (1.0, -0.5, 0.0))
SIDES = ("left", "right")
WRIST_BODIES = ("wrist_yaw_link", "wrist_pitch_link")
HIP_BODIES = ("hip_roll_link", "hip_pitch_link")
# The bodies the shapes sit on, by shape name.
SHAPE_BODIES = {name: shape[0] for name, shape in g1._SELF_ONLY.items()}
NEAR = 0.03  # m: distances are fitted and scored within this of contact
MESH_DISTMAX = 0.1  # m: mj_geomDistance's search bound (beyond it the value is this bound)

# Parameter vector: wrist capsule (end points, radius), hip-roll capsule (end points, radius),
# hip-motor sphere (centre, radius), in metres, left-side body frames.
START = np.array([-0.05, 0.0, 0.0, 0.035, 0.0, 0.0, 0.03,
                  0.0, 0.0, 0.0, 0.035, 0.0, 0.0, 0.045,
                  0.0, 0.055, -0.02, 0.045])
LOWER = np.array([-0.06, -0.03, -0.03, 0.0, -0.03, -0.03, 0.015,
                  -0.03, -0.05, -0.12, -0.03, -0.05, -0.12, 0.02,
                  -0.04, 0.0, -0.08, 0.02])
UPPER = np.array([0.04, 0.03, 0.03, 0.045, 0.03, 0.03, 0.035,
                  0.08, 0.05, 0.05, 0.08, 0.05, 0.05, 0.06,
                  0.04, 0.1, 0.04, 0.06])
STARTS = 6
JITTER = 0.01  # m: standard deviation of the jittered starts


@dataclasses.dataclass(frozen=True)
class Samples:
    """One sample per recorded state and side: the meshes' distance and the body poses."""

    mesh_dist: np.ndarray  # [N] smallest signed wrist-hip mesh distance, m
    pos: dict[str, np.ndarray]  # shape name -> [N, 3] world position of its body
    rot: dict[str, np.ndarray]  # shape name -> [N, 3, 3] world rotation of its body
    mirror: np.ndarray  # [N, 3] per-axis sign taking left-side local points to this side's
    side: np.ndarray  # [N] "left" or "right"
    state: np.ndarray  # [N] index of the recorded state


def record(policy_path: str, steps: int) -> np.ndarray:
    """qpos [len(COMMANDS) * steps, nq] after every control step of the policy in the stock
    scene, each command from a fresh reset."""
    from jaxloco.deployment.numpy_policy import NumpyPolicy
    from jaxloco.evaluation.sim2sim import NativeRobot

    sim = NativeRobot(NumpyPolicy.load(policy_path))
    states = []
    for command in COMMANDS:
        sim.reset()
        for _ in range(steps):
            sim.step(np.asarray(command))
            states.append(sim.data.qpos.copy())
    return np.asarray(states)


def collision_geoms(model, body: str) -> list[int]:
    """The body's geoms that collide (the stock model's collision meshes)."""
    bid = model.body(body).id
    return [g for g in range(model.ngeom)
            if model.geom_bodyid[g] == bid and (model.geom_contype[g] or model.geom_conaffinity[g])]


def wrist_hip_geoms(model, side: str) -> tuple[list[int], list[int]]:
    """The stock model's collision meshes of one side's wrist and of its hip."""
    wrist = [g for b in WRIST_BODIES for g in collision_geoms(model, f"{side}_{b}")]
    hip = [g for b in HIP_BODIES for g in collision_geoms(model, f"{side}_{b}")]
    if not wrist or not hip:
        raise RuntimeError(f"the stock model has no {side} wrist or hip collision geoms")
    return wrist, hip


def mesh_distance(model, data, wrist: list[int], hip: list[int]) -> float:
    """The smallest signed distance between the wrist and the hip meshes (``data``'s poses;
    at most MESH_DISTMAX)."""
    import mujoco

    fromto = np.zeros(6)
    return min(mujoco.mj_geomDistance(model, data, a, b, MESH_DISTMAX, fromto)
               for a in wrist for b in hip)


def measure(model, qpos: np.ndarray) -> Samples:
    """Mesh distances and body poses of every state, left side first then right."""
    import mujoco

    data = mujoco.MjData(model)
    dist, side_of, state_of = [], [], []
    pos = {s: [] for s in SHAPE_BODIES}
    rot = {s: [] for s in SHAPE_BODIES}
    for side in SIDES:
        wrist, hip = wrist_hip_geoms(model, side)
        body = {s: model.body(f"{side}_{b}").id for s, b in SHAPE_BODIES.items()}
        for i, q in enumerate(qpos):
            data.qpos[:] = q
            mujoco.mj_kinematics(model, data)
            dist.append(mesh_distance(model, data, wrist, hip))
            for s, bid in body.items():
                pos[s].append(data.xpos[bid].copy())
                rot[s].append(data.xmat[bid].reshape(3, 3).copy())
            side_of.append(side)
            state_of.append(i)
    side_arr = np.asarray(side_of)
    mirror = np.where((side_arr == "right")[:, None], [1.0, -1.0, 1.0], [1.0, 1.0, 1.0])
    return Samples(np.asarray(dist), {s: np.asarray(v) for s, v in pos.items()},
                   {s: np.asarray(v) for s, v in rot.items()}, mirror, side_arr,
                   np.asarray(state_of))


def to_world(samples: Samples, shape: str, local: np.ndarray) -> np.ndarray:
    """A left-side point in ``shape``'s body frame -> [N, 3] world points (mirrored in y on
    the right side's samples)."""
    return samples.pos[shape] + np.einsum("nij,nj->ni", samples.rot[shape],
                                          local[None] * samples.mirror)


def segment_point(a: np.ndarray, b: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Distance [N] from points x to segments a-b (all [N, 3])."""
    ab = b - a
    t = np.clip(np.sum((x - a) * ab, -1) / np.maximum(np.sum(ab * ab, -1), 1e-12), 0.0, 1.0)
    return np.linalg.norm(a + ab * t[:, None] - x, axis=-1)


def segment_segment(a1: np.ndarray, b1: np.ndarray, a2: np.ndarray,
                    b2: np.ndarray) -> np.ndarray:
    """Distance [N] between segments a1-b1 and a2-b2 (all [N, 3]): the closest points at
    a1 + s (b1 - a1) and a2 + t (b2 - a2), s and t in [0, 1] (Ericson, Real-Time Collision
    Detection, 5.1.9)."""
    u, v, w = b1 - a1, b2 - a2, a1 - a2
    uu, vv, uv = np.sum(u * u, -1), np.sum(v * v, -1), np.sum(u * v, -1)
    uw, vw = np.sum(u * w, -1), np.sum(v * w, -1)
    uu_, vv_ = np.maximum(uu, 1e-12), np.maximum(vv, 1e-12)
    denom = uu * vv - uv * uv
    # s on the infinite lines (0 where parallel), then t for that s, each clamped in turn
    s = np.where(denom > 1e-12, (uv * vw - uw * vv) / np.maximum(denom, 1e-12), 0.0)
    s = np.clip(s, 0.0, 1.0)
    t = (uv * s + vw) / vv_
    s = np.where(t < 0.0, np.clip(-uw / uu_, 0.0, 1.0),
                 np.where(t > 1.0, np.clip((uv - uw) / uu_, 0.0, 1.0), s))
    t = np.clip(t, 0.0, 1.0)
    return np.linalg.norm(a1 + u * s[:, None] - (a2 + v * t[:, None]), axis=-1)


def unpack(theta: np.ndarray) -> dict[str, tuple[float, tuple[float, ...]]]:
    """Parameter vector -> shape name -> (radius, end points or centre)."""
    th = [float(x) for x in theta]
    return {"wrist": (th[6], tuple(th[0:6])), "hip_roll": (th[13], tuple(th[7:13])),
            "hip_motor": (th[17], tuple(th[14:17]))}


def pack(shapes: dict) -> np.ndarray:
    """Shape name -> (radius, where), or ``g1._SELF_ONLY``'s (body, type, radius, where)
    -> parameter vector."""
    parts = []
    for name in ("wrist", "hip_roll", "hip_motor"):
        radius, where = shapes[name][-2:]
        parts += [*where, radius]
    return np.asarray(parts, float)


def shape_distance(samples: Samples, theta: np.ndarray) -> np.ndarray:
    """Signed distance [N] between the wrist capsule and the nearer hip shape."""
    shapes = {k: (r, np.asarray(w)) for k, (r, w) in unpack(theta).items()}
    r_wrist, wrist = shapes["wrist"]
    r_roll, roll = shapes["hip_roll"]
    r_motor, centre = shapes["hip_motor"]
    a, b = to_world(samples, "wrist", wrist[:3]), to_world(samples, "wrist", wrist[3:])
    to_roll = segment_segment(a, b, to_world(samples, "hip_roll", roll[:3]),
                              to_world(samples, "hip_roll", roll[3:])) - r_wrist - r_roll
    to_motor = segment_point(a, b, to_world(samples, "hip_motor", centre)) - r_wrist - r_motor
    return np.minimum(to_roll, to_motor)


def objective(theta: np.ndarray, samples: Samples) -> float:
    """Clipped squared distance error near contact (cm^2) + 2 x the sign-mismatch fraction."""
    dist, mesh = shape_distance(samples, theta), samples.mesh_dist
    near = (mesh < NEAR) | (dist < NEAR)
    err = np.clip(dist, -NEAR, NEAR) - np.clip(mesh, -NEAR, NEAR)
    mismatch = np.mean((dist < 0) != (mesh < 0))
    return float(np.mean(err[near] ** 2) * 1e4 + 2.0 * mismatch)


def fit(samples: Samples) -> tuple[np.ndarray, list[float]]:
    """Bounded Powell from START and STARTS - 1 jittered starts (seeded): the best parameters
    and every start's final objective."""
    from scipy.optimize import minimize

    best, finals = None, []
    for seed in range(STARTS):
        jitter = np.random.default_rng(seed).normal(0.0, JITTER, START.shape) if seed else 0.0
        x0 = np.clip(START + jitter, LOWER, UPPER)
        result = minimize(objective, x0, args=(samples,), method="Powell",
                          bounds=list(zip(LOWER, UPPER)),
                          options={"maxiter": 30000, "xtol": 1e-4, "ftol": 1e-7})
        finals.append(float(result.fun))
        print(f"start {seed}: objective {result.fun:.4f} ({result.nfev} evaluations)",
              file=sys.stderr, flush=True)
        if best is None or result.fun < best.fun:
            best = result
    return best.x, finals


def quality(samples: Samples, theta: np.ndarray) -> dict:
    """How well the shapes give the meshes' distance (see the module docstring)."""
    dist, mesh = shape_distance(samples, theta), samples.mesh_dist
    near = mesh < NEAR
    hit, touch = dist < 0, mesh < 0
    return {"objective": round(objective(theta, samples), 4),
            "mean_abs_error_mm_near": round(float(np.mean(np.abs(dist[near] - mesh[near]))) * 1e3,
                                            3),
            "near_samples": int(near.sum()),
            "touching": int(touch.sum()),
            "true_positive": int((hit & touch).sum()),
            "false_positive": int((hit & ~touch).sum()),
            "false_negative": int((~hit & touch).sum()),
            "median_depth_mm_mesh": round(float(np.median(mesh[touch])) * 1e3, 2)
            if touch.any() else None,
            "median_depth_mm_shapes": round(float(np.median(dist[hit])) * 1e3, 2)
            if hit.any() else None}


def as_self_only(theta: np.ndarray) -> dict:
    """The parameters rounded to mm, as ``g1._SELF_ONLY`` entries (body, type, radius, where)."""
    out = {}
    for name, (radius, where) in unpack(theta).items():
        kind = "SPHERE" if name == "hip_motor" else "CAPSULE"
        out[name] = [SHAPE_BODIES[name], kind, round(radius, 3),
                     [round(v, 3) + 0.0 for v in where]]  # + 0.0: no "-0.0"
    return out


def rounded(theta: np.ndarray) -> np.ndarray:
    return np.round(theta, 3)


def mujoco_check(samples: Samples, qpos: np.ndarray, theta: np.ndarray) -> float:
    """Largest |numpy - MuJoCo| distance (m) between g1._SELF_ONLY's shapes in the training
    model over the samples (where either is within MESH_DISTMAX); ``theta`` must be those
    shapes' parameters."""
    import mujoco

    from jaxloco.robots import get_robot
    from jaxloco.sim.robot import PhysicsConfig, build_spec

    model = build_spec(get_robot("g1"), PhysicsConfig(self_collisions=("wrists_hips",))).compile()
    if model.nq != qpos.shape[1]:
        raise RuntimeError(f"training model nq {model.nq} != stock model's {qpos.shape[1]}")
    data = mujoco.MjData(model)
    fromto = np.zeros(6)
    ours = shape_distance(samples, theta)
    worst = 0.0
    for k, (side, i) in enumerate(zip(samples.side, samples.state)):
        data.qpos[:] = qpos[i]
        mujoco.mj_kinematics(model, data)
        wrist = model.geom(f"{side}_wrist").id
        theirs = min(mujoco.mj_geomDistance(model, data, wrist, model.geom(f"{side}_{h}").id,
                                            MESH_DISTMAX, fromto)
                     for h in ("hip_roll", "hip_motor"))
        if min(theirs, ours[k]) < MESH_DISTMAX * 0.9:
            worst = max(worst, abs(theirs - ours[k]))
    return worst


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--policy", default="policies/g1_flat.npz",
                        help="an exported G1 velocity policy")
    parser.add_argument("--steps", type=int, default=300, help="control steps per command")
    parser.add_argument("--out", type=Path, help="also write the JSON here")
    args = parser.parse_args()
    if not Path(args.policy).is_file():
        raise SystemExit(f"error: --policy {args.policy}: no such file")
    if args.steps < 1:
        raise SystemExit("error: --steps must be positive")

    from jaxloco.deployment.numpy_policy import NumpyPolicy
    from jaxloco.evaluation.sim2sim import native_model

    if NumpyPolicy.load(args.policy).meta["robot"] != "g1":
        raise SystemExit(f"error: --policy {args.policy} is not a G1 policy")
    t0 = time.time()
    qpos = record(args.policy, args.steps)
    samples = measure(native_model("g1"), qpos)
    print(f"{len(samples.mesh_dist)} samples ({int((samples.mesh_dist < 0).sum())} touching) "
          f"in {time.time() - t0:.0f} s", file=sys.stderr, flush=True)
    t1 = time.time()
    theta, finals = fit(samples)
    fit_s = time.time() - t1
    current = pack(g1._SELF_ONLY)
    result = {
        "policy": args.policy, "commands": [list(c) for c in COMMANDS], "steps": args.steps,
        "samples": len(samples.mesh_dist), "near_m": NEAR, "device": "cpu (native MuJoCo)",
        "fitted": {"shapes": as_self_only(theta), "quality": quality(samples, rounded(theta)),
                   "quality_unrounded": quality(samples, theta),
                   "parameters_unrounded": [float(x) for x in theta],
                   "start_objectives": [round(f, 4) for f in finals], "fit_s": round(fit_s, 1)},
        "current": {"shapes": as_self_only(current), "quality": quality(samples, current),
                    "numpy_vs_mujoco_max_abs_m": mujoco_check(samples, qpos, current)},
    }
    for name in ("fitted", "current"):  # one line each: the shapes, then their quality
        print(json.dumps({name: result[name]["shapes"]}), flush=True)
        print(json.dumps({f"{name}_quality": result[name]["quality"]}), flush=True)
    print(json.dumps({"fitted_quality_unrounded": result["fitted"]["quality_unrounded"]}))
    print(json.dumps({"numpy_vs_mujoco_max_abs_m":
                      result["current"]["numpy_vs_mujoco_max_abs_m"]}))
    write_json(args.out, result, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
