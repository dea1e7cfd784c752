"""Cheaper sphere and capsule contacts with a height field for MJX: closest points of the
triangulated surface, instead of MJX's convex test against every prism around the shape.

MJX (``mujoco.mjx``, JAX implementation) collides a sphere or a capsule with a height field
by building the two triangular prisms of each cell in a grid around it (sized by the shape's
bounding radius), running its convex test against each prism and keeping 4 manifold points
per pair. For the H1's six foot capsules that is 18 prism tests each and 24 contacts in all
(each 4 constraint rows at condim 3), and it was most of what made h1_rough slower than
h1_flat: on the 2-core CPU the collision was about 60% of an h1_rough physics step.

Here, for each of the same triangles (MuJoCo's triangulation of the height field: each cell
split along its (0, 0)-(1, 1) diagonal):

- ``sphere_hfield``: the closest point to the centre (projection onto the triangle's plane
  where it falls inside, else the nearest point of its edges); the deepest contact, and the
  deepest one on a triangle whose normal, and whose contact normal, are more than ~8 degrees
  from the first's (the second face at a corner, such as a stair's tread and riser; inactive,
  distance 1, where there is none): 2 contacts per sphere.
- ``capsule_collider``: that deepest contact for the sphere at each end of the capsule (the
  two contacts a capsule lying on a plane has in MuJoCo), and that of the sphere at the axis
  point nearest a triangle edge where it is deeper than both, or touches more than a radius
  from both (a stair nose or ridge under the middle): 3 contacts per capsule. The edges are
  those of the cells around the whole capsule; each sphere meets only the triangles of the
  few cells its radius spans (``sphere_cells``), so that a long capsule (the H1's upper shin,
  4 x 4 cells) costs little more than a short one.

A point under the surface (a penetration deeper than the radius) is pushed out through the
nearest surface point, where MJX's convex test against one prism may use the prism's side
wall, which lies inside the terrain. Normals point from the height field to the shape and
positions lie halfway between the surfaces, as MJX's do.

MJX chooses its collision functions from a table keyed by geom types (in a private module,
``mujoco.mjx._src.collision_driver``). ``use(True, cells)`` puts these in that table while a
model's data is made and while its steps are traced, which is how ``RobotEnv`` applies
``PhysicsConfig.hfield_contacts``; the table is restored afterwards.
``tests/test_hfield_contact.py`` checks both against geometry and against MJX's colliders.
"""

from __future__ import annotations

import contextlib
from typing import Iterator

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco.mjx._src import collision_driver
from mujoco.mjx._src import math as mjx_math
from mujoco.mjx._src.collision_convex import collider
from mujoco.mjx._src.types import GeomType

SPHERE = (GeomType.HFIELD, GeomType.SPHERE)
CAPSULE = (GeomType.HFIELD, GeomType.CAPSULE)
MJX_FUNCTIONS = {key: collision_driver._COLLISION_FUNC[key] for key in (SPHERE, CAPSULE)}
SECOND_NORMAL_COS = 0.99
"""A second contact is kept only where its normal is more than acos(0.99) ~ 8 degrees from
the deepest one's."""


def _inside(p: jax.Array, a: jax.Array, b: jax.Array, c: jax.Array,
            axis: jax.Array) -> jax.Array:
    """Whether p, seen along ``axis``, lies in triangle abc (counter-clockwise about ``axis``)."""
    return ((jnp.dot(jnp.cross(b - a, p - a), axis) >= 0)
            & (jnp.dot(jnp.cross(c - b, p - b), axis) >= 0)
            & (jnp.dot(jnp.cross(a - c, p - c), axis) >= 0))


def closest_point_on_triangle(p: jax.Array, a: jax.Array, b: jax.Array,
                              c: jax.Array) -> jax.Array:
    """The point of triangle abc closest to p (all 3-vectors)."""
    n = jnp.cross(b - a, c - a)
    n = n / jnp.maximum(jnp.linalg.norm(n), 1e-12)
    proj = p - jnp.dot(p - a, n) * n
    inside = _inside(proj, a, b, c, n)
    starts, ends = jnp.stack([a, b, c]), jnp.stack([b, c, a])
    on_edges = jax.vmap(mjx_math.closest_segment_point, in_axes=(0, 0, None))(starts, ends, p)
    nearest = on_edges[jnp.argmin(jnp.linalg.norm(on_edges - p, axis=-1))]
    return jnp.where(inside, proj, nearest)


def _covers(p: jax.Array, a: jax.Array, b: jax.Array, c: jax.Array) -> jax.Array:
    """Whether p's (x, y) lies in the (x, y) projection of the counter-clockwise triangle abc."""
    return _inside(p, a, b, c, jnp.array([0.0, 0.0, 1.0], p.dtype))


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


def _unique_edges(subgrid_size: tuple[int, int]) -> np.ndarray:
    """Indices, into the [6 * cells] edges of ``_triangles``' triangles (edge e of triangle t at
    3 t + e, from vertex e to e + 1), of each edge of the cell grid once: every edge of the first
    triangles (diagonal, top, left: 3 per cell), then the second triangles' bottom edges of the
    first row and right edges of the last column, which no first triangle has. The others
    (40 of a 4 x 4 grid's 96) are a first triangle's edges again."""
    sx, sy = subgrid_size
    cells = sx * sy
    rs, cs = np.repeat(np.arange(sy), sx), np.tile(np.arange(sx), sy)
    second = 3 * (cells + np.arange(cells))
    return np.concatenate([np.arange(3 * cells), second[rs == 0], second[cs == sx - 1] + 1])


def _up(tris: jax.Array) -> jax.Array:
    """Unit upward normals of the triangles (both wind counter-clockwise seen from above)."""
    a, b, c = tris[:, 0], tris[:, 1], tris[:, 2]
    up = jnp.cross(b - a, c - a)
    return up / jnp.maximum(jnp.linalg.norm(up, axis=-1, keepdims=True), 1e-12)


def _point_contacts(centre: jax.Array, radius: jax.Array, tris: jax.Array, up: jax.Array):
    """Per triangle: (dist [T], normal [T, 3], closest point [T, 3]) of a sphere at ``centre``.

    A centre above the surface is outside the solid: the contacts are those of each triangle's
    nearest point. One below it (a penetration deeper than the radius) leaves the solid through
    the nearest surface point: only that triangle's contact is finite, pushing out towards it.
    """
    a, b, c = tris[:, 0], tris[:, 1], tris[:, 2]
    closest = jax.vmap(closest_point_on_triangle, in_axes=(None, 0, 0, 0))(centre, a, b, c)
    delta = centre - closest
    length = jnp.linalg.norm(delta, axis=-1)
    plane = jnp.sum((centre - a) * up, axis=-1)
    under = jax.vmap(_covers, in_axes=(None, 0, 0, 0))(centre, a, b, c)
    below = jnp.any(under & (plane < 0))
    nearest = jnp.arange(length.shape[0]) == jnp.argmin(length)
    dist = jnp.where(below, jnp.where(nearest, -length, jnp.inf), length) - radius
    outward = jnp.where(below, -delta, delta) / jnp.maximum(length, 1e-12)[:, None]
    normal = jnp.where((length > 1e-9)[:, None], outward, up)
    return dist, normal, closest


def _midpoint(surface: jax.Array, centre: jax.Array, normal: jax.Array,
              radius: jax.Array) -> jax.Array:
    """A contact's position: halfway between the surface point and the sphere's nearest point."""
    return (surface + centre - normal * radius) * 0.5


def _to_world(h, dist, pos, normal):
    return (dist, jax.vmap(lambda p: h.mat @ p + h.pos)(pos),
            jax.vmap(lambda n: h.mat @ n)(normal))


def _sphere_hfield(h, s, subgrid_size: tuple[int, int]):
    """Contacts (dist [2], pos [2, 3], normal [2, 3]) of sphere ``s`` with height field ``h``."""
    radius = s.size[0]
    centre = h.mat.T @ (s.pos - h.pos)
    tris = _triangles(h, centre, radius, subgrid_size)
    up = _up(tris)
    dist, normal, closest = _point_contacts(centre, radius, tris, up)
    first = jnp.argmin(dist)
    # Another face: both the contact normal and the triangle's own normal differ (on a flat
    # field the neighbouring triangle's nearest point is its edge, with a tilted normal).
    other = ((jnp.sum(normal * normal[first], axis=-1) < SECOND_NORMAL_COS)
             & (jnp.sum(up * up[first], axis=-1) < SECOND_NORMAL_COS) & jnp.isfinite(dist))
    second = jnp.argmin(jnp.where(other, dist, jnp.inf))
    idx = jnp.array([first, second])
    dist = jnp.where(jnp.array([True, jnp.any(other)]), dist[idx], 1.0)
    normal = normal[idx]
    pos = _midpoint(closest[idx], centre, normal, radius)
    return _to_world(h, dist, pos, normal)


@collider(ncon=2)
def sphere_hfield(h, s, subgrid_size: tuple[int, int]):
    """MJX collision function (height field, sphere): 2 contacts per pair."""
    dist, pos, normal = _sphere_hfield(h, s, subgrid_size)
    return dist, pos, jax.vmap(mjx_math.make_frame)(normal)


def _capsule_hfield(h, cap, subgrid_size: tuple[int, int], sphere_cells: tuple[int, int]):
    """Contacts (dist [3], pos [3, 3], normal [3, 3]) of capsule ``cap`` with height field ``h``:
    the deepest contact of each end's sphere (as a capsule on a plane has, in MuJoCo), and
    that of the sphere at the axis point nearest a triangle edge, where it is deeper than
    both or touches more than a radius from both (a stair nose or a ridge under the middle
    of the capsule; inactive, distance 1, otherwise). Every contact is that of a sphere
    inside the capsule. The middle point is the axis point nearest any triangle edge, so
    where the capsule is closer to an edge near one end, a second support under its middle
    is not found (measured against native MuJoCo's deepest contact only:
    bench/hfield_contacts.py).

    The edges searched for the middle are those of the cells around the whole capsule
    (``subgrid_size``, each edge once); each of the three spheres is then collided with the
    triangles of the ``sphere_cells`` around it, which hold every triangle a sphere of the
    capsule's radius can touch (MJX sizes a sphere's cells so). Where a sphere's centre is
    more than a radius under the surface, the nearest surface point is sought among those
    cells only, as ``sphere_hfield`` does."""
    radius, half = cap.size[0], cap.size[1]
    centre = h.mat.T @ (cap.pos - h.pos)
    axis = h.mat.T @ cap.mat[:, 2]
    ends = jnp.stack([centre - half * axis, centre + half * axis])
    tris = _triangles(h, centre, radius + half, subgrid_size)
    edges = jnp.stack([tris, jnp.roll(tris, -1, axis=1)], axis=2).reshape(-1, 2, 3)
    edges = edges[_unique_edges(subgrid_size)]
    on_axis, on_edge = jax.vmap(mjx_math.closest_segment_to_segment_points,
                                in_axes=(None, None, 0, 0))(ends[0], ends[1], edges[:, 0],
                                                            edges[:, 1])
    # The sphere (the capsule's radius) at the axis point nearest a triangle edge: its
    # deepest contact, like the ends', so that the sign and normal are those of the surface.
    middle = on_axis[jnp.argmin(jnp.linalg.norm(on_axis - on_edge, axis=-1))]
    spheres = jnp.concatenate([ends, middle[None]])
    if tuple(sphere_cells) == tuple(subgrid_size):  # the capsule's own cells: no fewer
        dist, normal, closest = jax.vmap(_point_contacts, in_axes=(0, None, None, None))(
            spheres, radius, tris, _up(tris))
    else:
        cells = jax.vmap(_triangles, in_axes=(None, 0, None, None))(h, spheres, radius,
                                                                      sphere_cells)
        dist, normal, closest = jax.vmap(_point_contacts, in_axes=(0, None, 0, 0))(
            spheres, radius, cells, jax.vmap(_up)(cells))
    deepest = jnp.argmin(dist, axis=1)
    rows = jnp.arange(3)
    dist, normal = dist[rows, deepest], normal[rows, deepest]
    pos = _midpoint(closest[rows, deepest], spheres, normal, radius)
    # the middle: deeper than both ends, or a support of its own (a nose under the middle,
    # more than a radius from either end) from its first touch rather than once it is the
    # deepest
    apart = jnp.all(jnp.linalg.norm(ends - middle, axis=-1) > radius)
    mid_active = (dist[2] < jnp.min(dist[:2]) - 1e-4) | ((dist[2] < 0) & apart)
    return _to_world(h, dist.at[2].set(jnp.where(mid_active, dist[2], 1.0)), pos, normal)


def capsule_collider(sphere_cells: tuple[int, int]):
    """MJX collision function (height field, capsule): 3 contacts per pair, each sphere of
    the capsule collided with the ``sphere_cells`` (at most the capsule's own) around it; the
    function keeps them as its ``sphere_cells``."""

    @collider(ncon=3)
    def capsule_hfield(h, cap, subgrid_size: tuple[int, int]):
        cells = tuple(min(a, b) for a, b in zip(sphere_cells, subgrid_size))
        dist, pos, normal = _capsule_hfield(h, cap, subgrid_size, cells)
        return dist, pos, jax.vmap(mjx_math.make_frame)(normal)

    capsule_hfield.sphere_cells = tuple(sphere_cells)
    return capsule_hfield


def _cells_spanned(radius: float, half_size: float, vertices: int) -> int:
    """MJX's count of height-field cells along one axis (``half_size``, ``vertices``) that a
    shape of bounding radius ``radius`` spans (``collision_driver._geom_groups``)."""
    tick = 2 * half_size / (vertices - 1)
    return min(int(np.ceil(2 * radius / tick)) + 1, vertices)


def sphere_cells(model: mujoco.MjModel) -> tuple[int, int]:
    """Cells (x, y) around a sphere of the widest capsule that collides with a height field
    of ``model``, on the finest such field: MJX's sizing of a sphere's cells (2 x 2 for every
    H1 leg capsule, radius 0.014-0.03 m, on 0.1 m cells; (1, 1) where no capsule meets a
    height field)."""
    cells = (1, 1)
    for g1, g2, _ in collision_driver.geom_pairs(model):
        if (model.geom_type[g1] != mujoco.mjtGeom.mjGEOM_HFIELD
                or model.geom_type[g2] != mujoco.mjtGeom.mjGEOM_CAPSULE):
            continue
        field, radius = model.geom_dataid[g1], model.geom_size[g2][0]
        x = _cells_spanned(radius, model.hfield_size[field][0], model.hfield_ncol[field])
        y = _cells_spanned(radius, model.hfield_size[field][1], model.hfield_nrow[field])
        cells = (max(cells[0], x), max(cells[1], y))
    return cells


@contextlib.contextmanager
def use(enabled: bool, cells: tuple[int, int]) -> Iterator[None]:
    """Within this block MJX collides spheres and capsules with height fields through
    ``sphere_hfield`` and ``capsule_collider(cells)`` (``enabled``; ``cells``: the model's
    ``sphere_cells``) or through its own colliders; the table is restored afterwards. Wrap
    both ``mjx.make_data`` (it sizes the contact arrays) and the tracing of every step with
    it."""
    table = collision_driver._COLLISION_FUNC
    before = {key: table[key] for key in MJX_FUNCTIONS}
    if enabled:
        table.update({SPHERE: sphere_hfield, CAPSULE: capsule_collider(cells)})
    else:
        table.update(MJX_FUNCTIONS)
    try:
        yield
    finally:
        table.update(before)
