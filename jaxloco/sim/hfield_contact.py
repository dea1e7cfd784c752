"""A cheaper sphere / height-field contact for MJX: the closest point of the triangulated
surface, instead of MJX's convex collision with every prism around the sphere.

MJX (``mujoco.mjx``, JAX implementation) collides a sphere with a height field by building
the two triangular prisms of each cell in a grid around it, running its sphere-convex test
against each prism and keeping 4 manifold points per pair. On the G1's 5 mm foot spheres
that is 8 prism tests and 4 contacts (each 4 constraint rows at condim 3) per sphere, for
contacts that are, on a smooth surface, one point.

``sphere_hfield`` computes, for each of the same triangles (MuJoCo's triangulation of the
height field: each cell split along its (0, 0)-(1, 1) diagonal), the closest point to the
sphere's centre (projection onto the triangle's plane if it falls inside, else the closest
point of its three edges), and returns the deepest contact and the deepest one whose normal
differs from it by more than ~8 degrees (the second face at a concave corner, such as a
stair's tread and riser; inactive, distance 1, where there is none): 2 contacts per sphere.
A centre under the surface (a penetration deeper than the radius) is pushed out through the
nearest surface point, where MJX's convex test against one prism may use a prism's side wall,
which lies inside the terrain.
The normal points from the height field to the sphere, as MJX's; the position is halfway
between the two surfaces, as MJX's.

MJX chooses its collision functions from a table keyed by geom types (a private module,
``mujoco.mjx._src.collision_driver``); ``use(True)`` is a context manager that puts this one
in that table while a model's data is made and while its steps are traced, which is how
``RobotEnv`` applies ``PhysicsConfig.sphere_hfield``. ``tests/test_hfield_contact.py`` checks
it against brute-force geometry and against MJX's own collider.
"""

from __future__ import annotations

import contextlib
from typing import Iterator

import jax
import jax.numpy as jnp
from mujoco.mjx._src import collision_driver
from mujoco.mjx._src import math as mjx_math
from mujoco.mjx._src.collision_convex import collider
from mujoco.mjx._src.types import GeomType

KEY = (GeomType.HFIELD, GeomType.SPHERE)
MJX_SPHERE_HFIELD = collision_driver._COLLISION_FUNC[KEY]
SECOND_NORMAL_COS = 0.99
"""A second contact is kept only where its normal is more than acos(0.99) ~ 8 degrees from
the deepest one's."""


def closest_point_on_triangle(p: jax.Array, a: jax.Array, b: jax.Array,
                              c: jax.Array) -> jax.Array:
    """The point of triangle abc closest to p (all 3-vectors)."""
    n = jnp.cross(b - a, c - a)
    n = n / jnp.maximum(jnp.linalg.norm(n), 1e-12)
    proj = p - jnp.dot(p - a, n) * n
    inside = ((jnp.dot(jnp.cross(b - a, proj - a), n) >= 0)
              & (jnp.dot(jnp.cross(c - b, proj - b), n) >= 0)
              & (jnp.dot(jnp.cross(a - c, proj - c), n) >= 0))
    starts, ends = jnp.stack([a, b, c]), jnp.stack([b, c, a])
    on_edges = jax.vmap(mjx_math.closest_segment_point, in_axes=(0, 0, None))(starts, ends, p)
    nearest = on_edges[jnp.argmin(jnp.linalg.norm(on_edges - p, axis=-1))]
    return jnp.where(inside, proj, nearest)


def _covers(p: jax.Array, a: jax.Array, b: jax.Array, c: jax.Array) -> jax.Array:
    """Whether p's (x, y) lies in the (x, y) projection of the counter-clockwise triangle abc."""
    def side(u, v):
        return (v[0] - u[0]) * (p[1] - u[1]) - (v[1] - u[1]) * (p[0] - u[0]) >= 0
    return side(a, b) & side(b, c) & side(c, a)


def _triangles(h, centre: jax.Array, rbound: jax.Array,
               subgrid_size: tuple[int, int]) -> jax.Array:
    """[2 * cells, 3 vertices, 3] triangles of the cells around ``centre`` (height-field frame),
    the same cells and the same clipping at the border as MJX's prisms."""
    cmin = jnp.floor((centre[0] - rbound + h.size[0]) / (2 * h.size[0]) * (h.ncol - 1))
    cmin = jnp.clip(cmin, -(h.ncol - 1), h.ncol - 1).astype(int)
    rmin = jnp.floor((centre[1] - rbound + h.size[1]) / (2 * h.size[1]) * (h.nrow - 1))
    rmin = jnp.clip(rmin, -(h.nrow - 1), h.nrow - 1).astype(int)
    dx = 2.0 * h.size[0] / (h.ncol - 1)
    dy = 2.0 * h.size[1] / (h.nrow - 1)
    rs = jnp.repeat(jnp.arange(subgrid_size[1]), subgrid_size[0])
    cs = jnp.tile(jnp.arange(subgrid_size[0]), subgrid_size[1])

    def cell(r, c):
        ri = jnp.clip(rmin + r, 0, h.nrow - 2)
        ci = jnp.clip(cmin + c, 0, h.ncol - 2)

        def vertex(i, j):
            return jnp.array([dx * (ci + i) - h.size[0], dy * (ri + j) - h.size[1],
                              h.data[ci + i, ri + j] * h.size[2]])

        v00, v10, v01, v11 = vertex(0, 0), vertex(1, 0), vertex(0, 1), vertex(1, 1)
        return jnp.stack([v00, v11, v01]), jnp.stack([v00, v10, v11])

    first, second = jax.vmap(cell)(rs, cs)
    return jnp.concatenate([first, second])


def _sphere_hfield(h, s, subgrid_size: tuple[int, int]):
    """Contacts (dist [2], pos [2, 3], normal [2, 3]) of sphere ``s`` with height field ``h``."""
    radius = s.size[0]
    centre = h.mat.T @ (s.pos - h.pos)
    tris = _triangles(h, centre, radius, subgrid_size)
    a, b, c = tris[:, 0], tris[:, 1], tris[:, 2]
    up = jnp.cross(b - a, c - a)  # both triangles wind counter-clockwise seen from above
    up = up / jnp.maximum(jnp.linalg.norm(up, axis=-1, keepdims=True), 1e-12)
    closest = jax.vmap(closest_point_on_triangle, in_axes=(None, 0, 0, 0))(centre, a, b, c)
    delta = centre - closest
    length = jnp.linalg.norm(delta, axis=-1)
    # A centre above the surface is outside the solid: the contacts are those of each nearest
    # triangle point. One below it (a penetration deeper than the radius) leaves the solid
    # through the nearest surface point: one contact, pushing out towards that point.
    plane = jnp.sum((centre - a) * up, axis=-1)
    under = jax.vmap(_covers, in_axes=(None, 0, 0, 0))(centre, a, b, c)
    below = jnp.any(under & (plane < 0))
    nearest = jnp.argmin(length)
    dist = jnp.where(below, jnp.where(jnp.arange(length.shape[0]) == nearest,
                                      -length, jnp.inf), length) - radius
    outward = jnp.where(below, -delta, delta) / jnp.maximum(length, 1e-12)[:, None]
    normal = jnp.where((length > 1e-9)[:, None], outward, up)
    first = jnp.argmin(dist)
    other = (jnp.sum(normal * normal[first], axis=-1) < SECOND_NORMAL_COS) & jnp.isfinite(dist)
    second = jnp.argmin(jnp.where(other, dist, jnp.inf))
    idx = jnp.array([first, second])
    dist = jnp.where(jnp.array([True, jnp.any(other)]), dist[idx], 1.0)
    normal = normal[idx]
    pos = (closest[idx] + centre - normal * radius) * 0.5
    return dist, jax.vmap(lambda p: h.mat @ p + h.pos)(pos), jax.vmap(lambda n: h.mat @ n)(normal)


@collider(ncon=2)
def sphere_hfield(h, s, subgrid_size: tuple[int, int]):
    """MJX collision function (height field, sphere): 2 contacts per pair."""
    dist, pos, normal = _sphere_hfield(h, s, subgrid_size)
    return dist, pos, jax.vmap(mjx_math.make_frame)(normal)


@contextlib.contextmanager
def use(enabled: bool = True) -> Iterator[None]:
    """Within this block MJX collides spheres with height fields through ``sphere_hfield``
    (``enabled``) or through its own collider; the table is restored afterwards. Wrap both
    ``mjx.make_data`` (it sizes the contact arrays) and the tracing of every step with it."""
    table = collision_driver._COLLISION_FUNC
    before = table[KEY]
    table[KEY] = sphere_hfield if enabled else MJX_SPHERE_HFIELD
    try:
        yield
    finally:
        table[KEY] = before
