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
against native's (percentiles, m), how often it finds no contact where native has one, and the
cosine between its deepest contact's normal and native's (1st percentile, minimum).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from jaxloco.running.rundir import write_json  # noqa: E402  (after the path)

SHAPES = {"capsule": (0.014, 0.048), "sphere": (0.005, 0.0)}


def scene(heights: np.ndarray, radius: float, half_length: float = 0.0, height: float = 0.1,
          field_quat=(1.0, 0.0, 0.0, 0.0)):
    """A 1.5 x 1.1 m height field (``heights`` [rows, cols] in [0, 1], scaled to ``height`` m)
    with its geom at (0.1, -0.2, 0.05) turned by ``field_quat``, and a free sphere (or capsule
    of ``half_length``)."""
    import mujoco

    spec = mujoco.MjSpec()
    spec.add_hfield(name="t", size=[0.75, 0.55, height, 0.1], nrow=heights.shape[0],
                    ncol=heights.shape[1], userdata=heights.astype(np.float32).ravel().tolist())
    spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_HFIELD, hfieldname="t",
                            pos=[0.1, -0.2, 0.05], quat=list(field_quat))
    body = spec.worldbody.add_body(name="shape", pos=[0, 0, 1])
    body.add_freejoint()
    kind = mujoco.mjtGeom.mjGEOM_CAPSULE if half_length else mujoco.mjtGeom.mjGEOM_SPHERE
    body.add_geom(type=kind, size=[radius, half_length, 0])
    return spec.compile()


def surface_z(model, xy: np.ndarray) -> np.ndarray:
    """Height of the surface under each (x, y), by a native ray (the free body excluded)."""
    import mujoco

    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    geom = np.array([-1], np.int32)
    top = 3.0
    return np.array([top - mujoco.mj_ray(model, data, np.array([x, y, top]),
                                         np.array([0.0, 0.0, -1.0]), None, 1, 1, geom)
                     for x, y in xy])


def random_poses(model, radius: float, half_length: float, count: int,
                 rng: np.random.Generator) -> np.ndarray:
    """[count, 7] free-joint poses: random position and orientation, the lowest of 9 points
    along the axis between half a radius under and 1.5 radii above the surface."""
    from jaxloco.evaluation.sim2sim import rotation_matrix

    out = []
    for _ in range(count):
        x, y = rng.uniform([-0.5, -0.6], [0.7, 0.2])
        quat = rng.normal(size=4)
        quat /= np.linalg.norm(quat)
        axis = rotation_matrix(quat)[:, 2]
        t = np.linspace(-half_length, half_length, 9)
        ground = surface_z(model, np.column_stack([x + t * axis[0], y + t * axis[1]]))
        out.append([x, y, np.max(ground - t * axis[2]) + rng.uniform(-0.5, 1.5) * radius,
                    *quat])
    return np.array(out)


def native_deepest(model, qpos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Native MuJoCo's deepest contact at each pose: (distance [N], 1 where there is none;
    normal [N, 3], from the height field to the shape)."""
    import mujoco

    data = mujoco.MjData(model)
    depth, normal = [], []
    for q in qpos:
        data.qpos[:] = q
        mujoco.mj_forward(model, data)
        contacts = [data.contact[i] for i in range(data.ncon)]
        deepest = min(contacts, key=lambda c: c.dist, default=None)
        depth.append(1.0 if deepest is None else deepest.dist)
        # the height field is geom 0, so it is the contact's first geom: normal towards the shape
        normal.append(np.zeros(3) if deepest is None else deepest.frame[:3].copy())
    return np.array(depth), np.array(normal)


def mjx_contacts(model, qpos: np.ndarray, closest: bool) -> tuple[np.ndarray, np.ndarray]:
    """(dist [N, ncon], normal [N, ncon, 3]) of MJX's collision at each pose ([N, 3] positions
    or [N, 7] poses), with jaxloco's colliders (``closest``) or MJX's."""
    import jax
    import jax.numpy as jnp
    from mujoco import mjx

    from jaxloco.sim import hfield_contact

    with hfield_contact.use(closest, hfield_contact.sphere_cells(model)):
        mx = mjx.put_model(model, impl="jax")
        d0 = mjx.make_data(mx, impl="jax")

        def collide(q):
            d = d0.replace(qpos=d0.qpos.at[:q.shape[0]].set(q))
            return mjx.collision(mx, mjx.kinematics(mx, d))._impl.contact

        contact = jax.jit(jax.vmap(collide))(jnp.asarray(qpos, jnp.float32))
    return np.asarray(contact.dist), np.asarray(contact.frame)[:, :, 0]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--poses", type=int, default=1500)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path)
    args = parser.parse_args()
    rows = []
    for shape, (radius, half) in SHAPES.items():
        rng = np.random.default_rng(args.seed)
        model = scene(rng.uniform(0, 1, (12, 16)), radius, half)
        qpos = random_poses(model, radius, half, args.poses, rng)
        native, native_normal = native_deepest(model, qpos)
        shallow = (native < 0) & (native > -radius)
        row = {"shape": shape, "radius": radius, "half_length": half,
               "poses": args.poses, "native_touching": int((native < 0).sum()),
               "shallow": int(shallow.sum())}
        for name, closest in (("closest", True), ("mjx", False)):
            dist, normal = mjx_contacts(model, qpos, closest)
            depth = dist.min(axis=1)
            err = np.abs(depth - native)[shallow]
            deepest = normal[np.arange(len(qpos)), dist.argmin(axis=1)]
            found = shallow & (depth < 0)
            cos = np.sum(deepest * native_normal, axis=1)[found]
            row[name] = {"error_m_p50_p99_max": [float(v) for v in
                                                 np.percentile(err, [50, 99, 100])],
                         "missed": int((depth[shallow] >= 0).sum()),
                         "normal_cos_p1_min": [float(np.percentile(cos, 1)), float(cos.min())]}
        rows.append(row)
        print(json.dumps(row), flush=True)
    write_json(args.out, rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
