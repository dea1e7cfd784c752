"""How exact the height-field contacts are: jaxloco's closest-point colliders
(env.physics.hfield_contacts=closest) and MJX's own (=mjx) against native MuJoCo's
convex/height-field collider, on random poses of one shape over a random height field; JSON out.

    python bench/hfield_contacts.py --out results/hfield_contacts/accuracy.json

For each shape (the H1's mid-foot capsule, r 0.014 m, half-length 0.048 m; the G1's 5 mm
foot sphere), ``--poses`` random positions and orientations over a 16 x 12 field of uniform
random heights (0.1 m cells, up to 0.1 m high), placed so that the shape's lowest point is
between half a radius under and 1.5 radii above the surface. ``shallow`` rows: poses where
native MuJoCo finds a contact less than a radius deep (the axis or centre above the surface,
the regime of a standing foot); for each collider, the error of its deepest contact distance
against native's (percentiles, m) and how often it finds no contact where native has one.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

SHAPES = {"capsule": (0.014, 0.048), "sphere": (0.005, 0.0)}


def scene(heights: np.ndarray, shape: str):
    import mujoco

    spec = mujoco.MjSpec()
    spec.add_hfield(name="t", size=[0.75, 0.55, 0.1, 0.1], nrow=heights.shape[0],
                    ncol=heights.shape[1], userdata=heights.astype(np.float32).ravel().tolist())
    spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_HFIELD, hfieldname="t",
                            pos=[0.1, -0.2, 0.05])
    body = spec.worldbody.add_body(name="shape", pos=[0, 0, 1])
    body.add_freejoint()
    radius, half = SHAPES[shape]
    kind = mujoco.mjtGeom.mjGEOM_CAPSULE if half else mujoco.mjtGeom.mjGEOM_SPHERE
    body.add_geom(type=kind, size=[radius, half, 0])
    return spec.compile()


def poses(model, shape: str, count: int, rng: np.random.Generator) -> np.ndarray:
    import mujoco

    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    geom = np.array([-1], np.int32)

    def surface(x, y):
        return 3.0 - mujoco.mj_ray(model, data, np.array([x, y, 3.0]),
                                   np.array([0.0, 0.0, -1.0]), None, 1, 1, geom)

    radius, half = SHAPES[shape]
    out = []
    for _ in range(count):
        x, y = rng.uniform([-0.5, -0.6], [0.7, 0.2])
        quat = rng.normal(size=4)
        quat /= np.linalg.norm(quat)
        mat = np.zeros(9)
        mujoco.mju_quat2Mat(mat, quat)
        axis = mat.reshape(3, 3)[:, 2]
        t = np.linspace(-half, half, 9)
        lowest = max(surface(x + s * axis[0], y + s * axis[1]) - s * axis[2] for s in t)
        out.append([x, y, lowest + rng.uniform(-0.5, 1.5) * radius, *quat])
    return np.array(out)


def native_depth(model, qpos: np.ndarray) -> np.ndarray:
    import mujoco

    data = mujoco.MjData(model)
    out = []
    for q in qpos:
        data.qpos[:] = q
        mujoco.mj_forward(model, data)
        out.append(min((data.contact[i].dist for i in range(data.ncon)), default=1.0))
    return np.array(out)


def mjx_depth(model, qpos: np.ndarray, closest: bool) -> np.ndarray:
    import jax
    import jax.numpy as jnp
    from mujoco import mjx

    from jaxloco.sim import hfield_contact

    with hfield_contact.use(closest):
        mx = mjx.put_model(model, impl="jax")
        d0 = mjx.make_data(mx, impl="jax")

        def collide(q):
            return mjx.collision(mx, mjx.kinematics(mx, d0.replace(qpos=q)))._impl.contact.dist

        dist = jax.jit(jax.vmap(collide))(jnp.asarray(qpos, jnp.float32))
    return np.asarray(dist).min(axis=1)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--poses", type=int, default=1500)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path)
    args = parser.parse_args()
    rows = []
    for shape in SHAPES:
        rng = np.random.default_rng(args.seed)
        model = scene(rng.uniform(0, 1, (12, 16)), shape)
        qpos = poses(model, shape, args.poses, rng)
        native = native_depth(model, qpos)
        shallow = (native < 0) & (native > -SHAPES[shape][0])
        row = {"shape": shape, "radius": SHAPES[shape][0], "half_length": SHAPES[shape][1],
               "poses": args.poses, "native_touching": int((native < 0).sum()),
               "shallow": int(shallow.sum())}
        for name, closest in (("closest", True), ("mjx", False)):
            depth = mjx_depth(model, qpos, closest)
            err = np.abs(depth - native)[shallow]
            row[name] = {"error_m_p50_p99_max": [float(v) for v in
                                                 np.percentile(err, [50, 99, 100])],
                         "missed": int((depth[shallow] >= 0).sum())}
        rows.append(row)
        print(json.dumps(row), flush=True)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(rows, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
