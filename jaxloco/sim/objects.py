"""Objects a task adds to the robot's scene: free boxes to carry and fixtures (tables) to put
them on, with MJX-friendly primitive collision shapes, and what the task reads of them.

Who collides with whom is set by contype/conaffinity bits (MuJoCo collides two geoms when
``contype_a & conaffinity_b`` or ``contype_b & conaffinity_a``):

=============  =======  ===========  ============================================
geom           contype  conaffinity  touches
=============  =======  ===========  ============================================
ground            1          0       the robot's colliders, free objects, wheels
robot             0          1       the ground, free objects (never itself, fixtures)
robot body        4          0       free objects only (``collide_with_objects``)
object            1          7       the ground, the robot's shapes, fixtures, objects
fixture           2          0       free objects only
handle, door      1          4       the robot's shapes and body, not the ground
wheel, chassis    0          1       the ground only
marker            0          0       nothing (a goal drawn in the scene)
=============  =======  ===========  ============================================

A free object's friction wins over that of whatever it touches (its geom priority is 2, the
robot's feet have 1), so that randomising it changes every contact it makes.

A fixture is a mocap body, so each env places its own (``data.mocap_pos``) at every reset:
a table is a tall box sunk into the floor until its top is at the episode's table height
(a top at 0 is the floor itself). Fixtures do not touch the robot in the training model, so a
task must keep the robot out of them (a termination); the native MuJoCo scene adds the
same bodies with the same shapes.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from jaxloco import math as jmath

OBJECT_BITS = (1, 7)
FIXTURE_BITS = (2, 0)
HANDLE_BITS = (1, 4)
GROUND_ONLY_BITS = (0, 1)
BODY_CONTYPE = 4
FIXTURE_DEPTH = 1.0
"""Height of a fixture's box, m: a table top can be anywhere from the floor to this high."""


def add_free_box(spec: mujoco.MjSpec, name: str, half_size: tuple[float, float, float],
                 mass: float, friction: float = 0.8,
                 rgba: tuple[float, ...] = (0.8, 0.55, 0.3, 1.0)) -> None:
    """A free-floating box (body ``name``, free joint ``name``, geom ``name``); its pose is
    set in qpos at reset and its mass may be randomised per env (``body_mass``)."""
    body = spec.worldbody.add_body(name=name, pos=[0, 0, float(half_size[2])])
    body.add_freejoint(name=name)
    contype, conaffinity = OBJECT_BITS
    body.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_BOX, size=list(half_size), mass=mass,
                  contype=contype, conaffinity=conaffinity, condim=3, priority=2,
                  friction=[friction, 0.005, 0.0001], rgba=list(rgba))


def collide_with_objects(spec: mujoco.MjSpec, body: str) -> list[str]:
    """Let the primitive shapes of a robot body (its torso, say) block free objects, and only
    them (not the ground: a torso on the ground is a termination, not a contact). Returns
    their names."""
    primitives = (mujoco.mjtGeom.mjGEOM_BOX, mujoco.mjtGeom.mjGEOM_CAPSULE,
                  mujoco.mjtGeom.mjGEOM_SPHERE)
    names = []
    for geom in spec.geoms:
        if geom.parent.name == body and geom.type in primitives:
            geom.contype, geom.conaffinity = BODY_CONTYPE, 0
            names.append(geom.name)
    return names


def add_fixture_box(spec: mujoco.MjSpec, name: str, half_xy: tuple[float, float],
                    rgba: tuple[float, ...] = (0.45, 0.35, 0.25, 1.0)) -> None:
    """A fixed box of FIXTURE_DEPTH height on a mocap body ``name`` (geom ``name``), whose
    top a task puts at ``top_z`` with ``fixture_mocap_pos``."""
    body = spec.worldbody.add_body(name=name, mocap=True, pos=[0, 0, -FIXTURE_DEPTH / 2])
    contype, conaffinity = FIXTURE_BITS
    body.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_BOX,
                  size=[float(half_xy[0]), float(half_xy[1]), FIXTURE_DEPTH / 2],
                  contype=contype, conaffinity=conaffinity, condim=3,
                  friction=[0.8, 0.005, 0.0001], rgba=list(rgba))


def fixture_mocap_pos(xy: jax.Array, top_z: jax.Array, xp=jnp) -> jax.Array:
    """[3] mocap position that puts a fixture's top at ``top_z`` above (x, y)."""
    return xp.stack([xy[0], xy[1], top_z - FIXTURE_DEPTH / 2])


@dataclasses.dataclass(frozen=True)
class CartGeometry:
    """A four-wheeled cart: a platform on two fixed rear wheels (hinges across the cart) and
    two front casters (ball joints: they roll and swivel), a push bar across its rear end."""

    platform_half: tuple[float, float, float] = (0.4, 0.28, 0.04)
    """Half extents of the platform box (x: forward), m."""
    wheel_radius: float = 0.08
    handle_height: float = 0.9
    """Height of the push bar's axis above the floor, m."""
    handle_half_width: float = 0.25
    handle_radius: float = 0.02
    wheel_mass: float = 0.5
    """kg each; the platform carries the rest of the cart's mass."""
    wheel_damping: float = 0.01
    """Rolling resistance of each wheel joint (viscous, N m s/rad)."""


def add_cart(spec: mujoco.MjSpec, name: str, geom: CartGeometry, mass: float) -> None:
    """A free cart (body, free joint and platform geom ``name``; push bar ``name_handle``;
    wheels ``name_wheel{0..3}``: rear left, rear right, front left, front right). Its frame
    is on the floor under the platform's centre, x forward (away from the bar). The wheels and
    the platform touch only the ground; the bar touches the robot's shapes and torso."""
    px, py, pz = geom.platform_half
    r = geom.wheel_radius
    body = spec.worldbody.add_body(name=name, pos=[0, 0, 0])
    body.add_freejoint(name=name)
    ground_only, handle = GROUND_ONLY_BITS, HANDLE_BITS
    platform_z = 2 * r + pz
    body.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_BOX, size=[px, py, pz],
                  pos=[0, 0, platform_z], mass=max(mass - 4 * geom.wheel_mass - 0.7, 0.5),
                  contype=ground_only[0], conaffinity=ground_only[1], condim=3,
                  rgba=[0.35, 0.45, 0.6, 1])
    # the bar and its two posts, at the rear end (x = -px)
    bar_z = geom.handle_height
    for side, y in (("l", geom.handle_half_width), ("r", -geom.handle_half_width)):
        body.add_geom(name=f"{name}_post_{side}", type=mujoco.mjtGeom.mjGEOM_CAPSULE,
                      fromto=[-px, y, platform_z, -px, y, bar_z], size=[0.015, 0, 0],
                      mass=0.2, contype=0, conaffinity=0, rgba=[0.6, 0.6, 0.6, 1])
    body.add_geom(name=f"{name}_handle", type=mujoco.mjtGeom.mjGEOM_CAPSULE,
                  fromto=[-px, geom.handle_half_width, bar_z, -px, -geom.handle_half_width, bar_z],
                  size=[geom.handle_radius, 0, 0], mass=0.3, contype=handle[0],
                  conaffinity=handle[1], condim=3, priority=2, friction=[1.0, 0.005, 0.0001],
                  rgba=[0.15, 0.15, 0.15, 1])
    corners = ((-0.75 * px, py - r, "hinge"), (-0.75 * px, -(py - r), "hinge"),
               (0.75 * px, py - r, "ball"), (0.75 * px, -(py - r), "ball"))
    for i, (x, y, kind) in enumerate(corners):
        wheel = body.add_body(name=f"{name}_wheel{i}", pos=[x, y, r])
        if kind == "hinge":
            wheel.add_joint(name=f"{name}_wheel{i}", type=mujoco.mjtJoint.mjJNT_HINGE,
                            axis=[0, 1, 0], damping=geom.wheel_damping)
        else:
            wheel.add_joint(name=f"{name}_wheel{i}", type=mujoco.mjtJoint.mjJNT_BALL,
                            damping=geom.wheel_damping)
        wheel.add_geom(name=f"{name}_wheel{i}", type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[r, 0, 0],
                       mass=geom.wheel_mass, contype=ground_only[0],
                       conaffinity=ground_only[1], condim=3, friction=[1.0, 0.005, 0.0001],
                       rgba=[0.1, 0.1, 0.1, 1])


@dataclasses.dataclass(frozen=True)
class DoorGeometry:
    """A door in a wall: a leaf on a vertical hinge at one jamb, opening away from the side it
    is approached from, with a lever handle that turns down to free the latch."""

    width: float = 0.9
    height: float = 2.0
    thickness: float = 0.04
    mass: float = 8.0
    handle_height: float = 1.0
    """Height of the lever's axis above the floor, m."""
    handle_length: float = 0.12
    handle_inset: float = 0.08
    """The lever's pivot from the latch edge of the leaf, m."""
    handle_max: float = 1.2
    """The lever turns down from 0 to this, rad."""
    handle_stiffness: float = 1.0
    """Its return spring, N m/rad, preloaded against the lever's stop (it holds the lever up
    against gravity; at the latch angle 0.6 rad it takes 0.8 N m, 13 N at the lever's middle)."""
    handle_preload: float = 0.2
    """The spring's rest angle is this far above the stop, rad."""
    open_max: float = 1.9
    """The hinge opens from 0 (closed) to this, rad."""
    wall_length: float = 3.0
    """Length of the wall on each side of the doorway, m."""


def add_door(spec: mujoco.MjSpec, name: str, geom: DoorGeometry) -> None:
    """A door at the world's origin (a static frame body ``name`` with the walls
    ``name_wall_l`` / ``_r``, fixtures; a leaf body and hinge ``name_leaf``; a lever body and
    hinge ``name_handle``): a task places the robot relative to it (MJX does not carry a
    mocap body's children along). The doorway spans y in [-w/2, w/2] on the plane x = 0;
    the hinge is at y = +w/2, the leaf swings towards +x (away from a robot on the -x side)
    as the hinge angle grows; the lever is near y = -w/2 on the -x face, pointing towards +y,
    and turns down as its angle grows. The leaf and the lever touch the robot's shapes and
    torso, not the ground; the walls only free objects (a task keeps the robot out of them)."""
    w, h, t = geom.width, geom.height, geom.thickness
    angle = 180.0 / np.pi if spec.compiler.degree else 1.0   # joint ranges in the spec's unit
    frame = spec.worldbody.add_body(name=name, pos=[0, 0, 0])
    fixture, touch = FIXTURE_BITS, HANDLE_BITS
    for side, sign in (("l", 1.0), ("r", -1.0)):
        frame.add_geom(name=f"{name}_wall_{side}", type=mujoco.mjtGeom.mjGEOM_BOX,
                       size=[0.06, geom.wall_length / 2, h / 2 + 0.1],
                       pos=[0, sign * (w / 2 + 0.01 + geom.wall_length / 2), h / 2 + 0.1],
                       contype=fixture[0], conaffinity=fixture[1], rgba=[0.75, 0.72, 0.65, 1])
    leaf = frame.add_body(name=f"{name}_leaf", pos=[0, w / 2, 0])
    leaf.add_joint(name=f"{name}_leaf", type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0, 0, 1],
                   range=[0, geom.open_max * angle], limited=mujoco.mjtLimited.mjLIMITED_TRUE,
                   damping=1.0)
    leaf.add_geom(name=f"{name}_leaf", type=mujoco.mjtGeom.mjGEOM_BOX,
                  size=[t / 2, w / 2 - 0.005, h / 2 - 0.005], pos=[t / 2, -w / 2, h / 2],
                  mass=geom.mass, contype=touch[0], conaffinity=touch[1], condim=3,
                  rgba=[0.55, 0.4, 0.25, 1])
    lever = leaf.add_body(name=f"{name}_handle",
                          pos=[-0.05, -(w - geom.handle_inset), geom.handle_height])
    lever.add_joint(name=f"{name}_handle", type=mujoco.mjtJoint.mjJNT_HINGE, axis=[-1, 0, 0],
                    range=[0, geom.handle_max * angle], limited=mujoco.mjtLimited.mjLIMITED_TRUE,
                    stiffness=geom.handle_stiffness, springref=-geom.handle_preload * angle,
                    damping=0.02)
    # The frame is static (welded to the world), so MuJoCo's parent-child filter does not keep
    # the leaf and lever off the walls: a leaf's back corner would strike the wall at 0.3 rad.
    spec.add_exclude(bodyname1=name, bodyname2=f"{name}_leaf")
    spec.add_exclude(bodyname1=name, bodyname2=f"{name}_handle")
    lever.add_geom(name=f"{name}_handle", type=mujoco.mjtGeom.mjGEOM_CAPSULE,
                   fromto=[0, 0, 0, 0, geom.handle_length, 0], size=[0.015, 0, 0], mass=0.1,
                   contype=touch[0], conaffinity=touch[1], condim=3, priority=2,
                   friction=[1.0, 0.005, 0.0001], rgba=[0.8, 0.75, 0.3, 1])


def add_marker(spec: mujoco.MjSpec, name: str, half_xy: tuple[float, float],
               rgba: tuple[float, ...] = (0.3, 0.7, 0.35, 0.5)) -> None:
    """A goal drawn on the floor (a thin mocap box that collides with nothing) with an arrow
    along its x axis (its heading)."""
    body = spec.worldbody.add_body(name=name, mocap=True, pos=[0, 0, 0])
    body.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_BOX,
                  size=[float(half_xy[0]), float(half_xy[1]), 0.002], contype=0, conaffinity=0,
                  rgba=list(rgba))
    body.add_geom(name=f"{name}_arrow", type=mujoco.mjtGeom.mjGEOM_BOX,
                  size=[float(half_xy[0]) * 0.6, 0.03, 0.004], pos=[float(half_xy[0]) * 0.3, 0, 0],
                  contype=0, conaffinity=0, rgba=[0.9, 0.9, 0.2, 0.8])


@dataclasses.dataclass(frozen=True)
class FreeObjectIds:
    body: int
    geom: int
    qpos_adr: int   # 7 entries: position, quaternion (w, x, y, z)
    qvel_adr: int   # 6 entries: linear (world), angular (body frame)


def free_object_ids(model: mujoco.MjModel, name: str) -> FreeObjectIds:
    joint = model.joint(name)
    if joint.type[0] != mujoco.mjtJoint.mjJNT_FREE:
        raise ValueError(f"object {name}: its joint is not a free joint")
    return FreeObjectIds(body=model.body(name).id, geom=model.geom(name).id,
                         qpos_adr=int(joint.qposadr[0]), qvel_adr=int(joint.dofadr[0]))


def mocap_index(model: mujoco.MjModel, name: str) -> int:
    index = int(model.body_mocapid[model.body(name).id])
    if index < 0:
        raise ValueError(f"body {name} is not a mocap body")
    return index


def box_lowest_z(pos: jax.Array, rot: jax.Array, half_size) -> jax.Array:
    """Lowest world z of a box (centre ``pos``, rotation ``rot``): on any face or edge."""
    return pos[2] - jnp.sum(jnp.abs(rot[2, :]) * jnp.asarray(half_size))


def object_pose(qpos: jax.Array, ids: FreeObjectIds) -> tuple[jax.Array, jax.Array]:
    """(world position [3], world rotation [3, 3]) of a free object."""
    a = ids.qpos_adr
    return qpos[a:a + 3], jmath.quat_to_mat(qpos[a + 3:a + 7])


def in_frame(point: jax.Array, origin: jax.Array, rot: jax.Array) -> jax.Array:
    """A world point in the frame (origin, rot): rot^T (point - origin)."""
    return rot.T @ (point - origin)


def rot6(rot: jax.Array, xp=jnp) -> jax.Array:
    """[6] the first two columns of a rotation matrix (a continuous orientation code)."""
    return xp.concatenate([rot[:, 0], rot[:, 1]])


def touching(contact, geoms_a: np.ndarray, geoms_b: np.ndarray, tolerance: float) -> jax.Array:
    """[] bool: some contact of the MJX contact arrays between a geom of ``geoms_a`` and one of
    ``geoms_b`` is closer than ``tolerance`` (penetrating contacts have negative distance)."""
    g0, g1 = contact.geom[..., 0], contact.geom[..., 1]
    a0, a1 = jnp.isin(g0, geoms_a), jnp.isin(g1, geoms_a)
    b0, b1 = jnp.isin(g0, geoms_b), jnp.isin(g1, geoms_b)
    return jnp.any((contact.dist < tolerance) & ((a0 & b1) | (a1 & b0)))


def touching_native(model: mujoco.MjModel, data: mujoco.MjData, geoms_a, geoms_b,
                    tolerance: float) -> bool:
    """``touching`` on a native MuJoCo data's active contacts."""
    a, b = set(int(g) for g in geoms_a), set(int(g) for g in geoms_b)
    for c in data.contact[: data.ncon]:
        g0, g1 = int(c.geom1), int(c.geom2)
        if c.dist < tolerance and ((g0 in a and g1 in b) or (g1 in a and g0 in b)):
            return True
    return False
