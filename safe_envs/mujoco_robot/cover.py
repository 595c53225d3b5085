"""The robot's cover points and the keep-out shapes: the geometry the barrier rows see.

**The robot.** Each collision geom of a moving body is enclosed in a capsule (segment
``A B`` and radius ``rho`` in its body's frame, :func:`enclosing_capsule`): a sphere is its
own, a capsule or cylinder its axis and radius, a box its longest axis and the half-diagonal
of the other two, an ellipsoid its longest semi-axis and the larger other one, a mesh (which
MuJoCo collides as its convex hull) the principal axis of its vertices, spanning their
projections, and the largest distance of a vertex from that axis. A capsule is convex and
holds every vertex, so it holds the hull. The segment is cut into ``n`` chords of half-length
``s <= spacing / 2``; its ``n + 1`` ends are the **cover points**, each carrying ``(rho,
s)``.

**The keep-outs.** A sphere ``(C, R)``; a plane, the allowed side ``nu . p >= o``; a box,
covered by the spheres circumscribing a grid of cells (each cell's half-diagonal as the
radius, cells of half-size at most ``box_cell``): their union holds the box.

**Why the rows imply clearance** (TorqueArmReach's cover argument, in 3-D): a chord of
length ``2 s`` whose ends keep ``sqrt((R + rho)^2 + s^2)`` from ``C`` cannot come within
``R + rho`` of it (the closest point of the chord is at most ``s`` from an end, and the
triangle with the centre gives the bound), so no point of the capsule enters the sphere; a
segment whose ends keep ``nu . p - o >= rho`` keeps it along its length (linear).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from safe_envs.spec import Array

__all__ = ["CoverPoints", "KeepOut", "cover_points", "enclosing_capsule", "keep_out_from_geom"]

_T = mujoco.mjtGeom


def _quat_matrix(quat: Array) -> Array:
    mat = np.zeros(9)
    mujoco.mju_quat2Mat(mat, np.asarray(quat, dtype=np.float64))
    return mat.reshape(3, 3)


def enclosing_capsule(model: mujoco.MjModel, geom: int) -> tuple[Array, Array, float]:
    """``(A, B, rho)`` in the geom's body frame: a capsule holding geom ``geom``.

    Raises ``ValueError`` for a plane, a height field or an SDF (not a robot's link).
    """
    kind = int(model.geom_type[geom])
    size = np.asarray(model.geom_size[geom], dtype=np.float64)
    if kind == _T.mjGEOM_SPHERE:
        a, b, rho = np.zeros(3), np.zeros(3), size[0]
    elif kind in (_T.mjGEOM_CAPSULE, _T.mjGEOM_CYLINDER):
        a, b, rho = np.array([0, 0, -size[1]]), np.array([0, 0, size[1]]), size[0]
    elif kind in (_T.mjGEOM_BOX, _T.mjGEOM_ELLIPSOID):
        axis = int(np.argmax(size))
        others = np.delete(size, axis)
        rho = math.hypot(*others) if kind == _T.mjGEOM_BOX else float(np.max(others))
        a, b = np.zeros(3), np.zeros(3)
        a[axis], b[axis] = -size[axis], size[axis]
    elif kind == _T.mjGEOM_MESH:
        mesh = int(model.geom_dataid[geom])
        start, count = model.mesh_vertadr[mesh], model.mesh_vertnum[mesh]
        verts = np.asarray(model.mesh_vert[start : start + count], dtype=np.float64)
        centre = verts.mean(axis=0)
        _, _, vt = np.linalg.svd(verts - centre, full_matrices=False)
        axis = vt[0]
        t = (verts - centre) @ axis
        radial = np.linalg.norm((verts - centre) - np.outer(t, axis), axis=1)
        a, b, rho = centre + t.min() * axis, centre + t.max() * axis, float(radial.max())
    else:
        raise ValueError(f"geom {geom} of type {kind} has no enclosing capsule")
    rot = _quat_matrix(model.geom_quat[geom])
    pos = np.asarray(model.geom_pos[geom], dtype=np.float64)
    # (a mesh's vertices are in its geom's frame, which the compiler put at the mesh's frame)
    return pos + rot @ a, pos + rot @ b, float(rho)


@dataclass(frozen=True)
class CoverPoints:
    """The robot's cover points: ``P`` points fixed in their bodies.

    Attributes:
        body: the body id of each point, ``(P,)``.
        local: each point in its body's frame, ``(P, 3)``.
        rho: the capsule radius each point carries, ``(P,)``.
        half: the half-length ``s`` of the chords each point ends, ``(P,)``.
        geom: the collision geom each point covers, ``(P,)``.
    """

    body: Array
    local: Array
    rho: Array
    half: Array
    geom: Array

    @property
    def count(self) -> int:
        """``P``."""
        return int(self.body.shape[0])


def cover_points(model: mujoco.MjModel, geoms: list[int], spacing: float) -> CoverPoints:
    """The cover points of ``geoms`` (moving bodies' collision geoms), chords <= ``spacing``."""
    body, local, rho, half, owner = [], [], [], [], []
    for g in geoms:
        a, b, r = enclosing_capsule(model, g)
        length = float(np.linalg.norm(b - a))
        chords = max(1, math.ceil(length / spacing)) if length > 0 else 0
        s = length / (2 * chords) if chords else 0.0
        for i in range(chords + 1):
            body.append(int(model.geom_bodyid[g]))
            local.append(a + (b - a) * (i / chords if chords else 0.0))
            rho.append(r)
            half.append(s)
            owner.append(g)
    return CoverPoints(
        np.array(body, dtype=np.int64), np.array(local).reshape(-1, 3), np.array(rho),
        np.array(half), np.array(owner, dtype=np.int64),
    )  # fmt: skip


@dataclass(frozen=True)
class KeepOut:
    """One keep-out geom of the model, as the barrier rows see it.

    Attributes:
        geom: its geom id (the judge: ``mj_geomDistance`` to it).
        name: its name.
        centres: the covering spheres' centres, ``(K, 3)`` (none for a plane).
        radii: their radii plus the clearance, ``(K,)``.
        normal: a plane's unit normal (zeros otherwise).
        offset: a plane's ``o`` plus the clearance: the allowed side is ``nu . p >= o``.
    """

    geom: int
    name: str
    centres: Array
    radii: Array
    normal: Array
    offset: float

    @property
    def is_plane(self) -> bool:
        """Whether this keep-out is a half-space (its rows are linear in the point)."""
        return bool(np.any(self.normal))


def keep_out_from_geom(
    model: mujoco.MjModel, data: mujoco.MjData, geom: int, clearance: float, box_cell: float
) -> KeepOut:
    """The keep-out shape of geom ``geom`` at its pose in ``data`` (world-fixed geoms).

    Raises ``ValueError`` for a type other than sphere, box or plane.
    """
    name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, geom) or f"#{geom}"
    kind = int(model.geom_type[geom])
    pos = np.asarray(data.geom_xpos[geom], dtype=np.float64).copy()
    rot = np.asarray(data.geom_xmat[geom], dtype=np.float64).reshape(3, 3)
    size = np.asarray(model.geom_size[geom], dtype=np.float64)
    none = np.zeros((0, 3))
    if kind == _T.mjGEOM_SPHERE:
        return KeepOut(geom, name, pos[None], np.array([size[0] + clearance]), np.zeros(3), 0.0)
    if kind == _T.mjGEOM_PLANE:
        normal = rot[:, 2].copy()
        return KeepOut(geom, name, none, np.zeros(0), normal, float(normal @ pos) + clearance)
    if kind == _T.mjGEOM_BOX:
        cells = np.maximum(1, np.ceil(size / box_cell)).astype(int)
        cell_half = size / cells
        axes = [(-size[i] + cell_half[i] * (2 * np.arange(cells[i]) + 1)) for i in range(3)]
        grid = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
        centres = pos + grid @ rot.T
        radius = float(np.linalg.norm(cell_half)) + clearance
        return KeepOut(geom, name, centres, np.full(len(centres), radius), np.zeros(3), 0.0)
    raise ValueError(f"keep-out geom {name!r} has type {kind}: spheres, boxes and planes only")
