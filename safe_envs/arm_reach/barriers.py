"""ArmReach's end-effector barriers ``h_j(q) = ||p(q) - c_j||^2 - (r_j + delta)^2`` and its spec.

One barrier per obstacle on the end effector (eq. 68, the joint-space form of
eq. 67; ``collision="end_effector"``, the default): its values and gradients
(:func:`_stacked`), the sampled-data rate bound (:func:`_rate_bound`), every term
of its rows in one compiled pass (:func:`_end_effector_terms_kernel`, with the
plain-float reference :func:`_fused_terms_python`), the backup action, the
reaching task's Lyapunov function, the episode's obstacles as the rows read them
(:class:`ObstacleLayout`), the object the env chooses at construction
(:class:`EndEffectorBarriers`) and the spec builder (:func:`build_spec`, for
either collision model). The math is free functions of ``(design, ..., q)``.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any, NamedTuple

import numba
import numpy as np

from safe_envs.arm_reach.params import ArmReachDesign
from safe_envs.arms.kinematics import forward_kinematics, jacobian
from safe_envs.errors import ConfigurationError
from safe_envs.spec import Array, Barrier, BarrierTerms, Disturbance, Lyapunov, SafetySpec

if TYPE_CHECKING:
    from safe_envs.arm_reach.links import LinkBarriers

__all__ = ["EndEffectorBarriers", "ObstacleLayout", "build_spec", "obstacle_layout"]


class ObstacleLayout(NamedTuple):
    """One episode's obstacles as the barrier rows read them.

    Attributes:
        centers: the centres ``c_j``, shape ``(k, 2)``, m.
        radii: the radii ``r_j``, shape ``(k,)``, m.
        safe_radii: ``R_j = r_j + delta``, m.
        terms: ``(c_x, c_y, R_j^2)`` per obstacle in plain floats.
        array: the same rows as an array, shape ``(k, 3)`` (the compiled terms' input).
    """

    centers: Array
    radii: Array
    safe_radii: Array
    terms: list[tuple[float, float, float]]
    array: Array


def obstacle_layout(clearance: float, obstacles: Array) -> ObstacleLayout:
    """The layout of obstacle rows ``(x, y, r)`` (shape ``(k, 3)``) with clearance ``delta``."""
    centers = obstacles[:, :2].copy()
    radii = obstacles[:, 2].copy()
    safe = radii + clearance
    terms = [
        (cx, cy, rs * rs) for (cx, cy), rs in zip(centers.tolist(), safe.tolist(), strict=True)
    ]
    return ObstacleLayout(
        centers, radii, safe, terms, np.array(terms, dtype=np.float64).reshape(-1, 3)
    )


def empty_layout(n_obstacles: int) -> ObstacleLayout:
    """The layout before the first reset: zeros for each obstacle, no rows."""
    k = n_obstacles
    return ObstacleLayout(np.zeros((k, 2)), np.zeros(k), np.zeros(k), [], np.zeros((0, 3)))


# ---------------------------------------------------------------------- the barrier math
def _stacked(d: ArmReachDesign, centers: Array, safe_radii: Array, q: Array) -> tuple[Array, Array]:
    """``h_j(q) = ||p - c_j||^2 - (r_j + delta)^2`` and ``grad h_j = 2 J^T (p - c_j)``."""
    p = forward_kinematics(q, d.lengths)
    jac = jacobian(q, d.lengths)
    diff = p[..., None, :] - centers
    values = np.einsum("...kd,...kd->...k", diff, diff) - safe_radii**2
    grads = 2.0 * np.einsum("...kd,...dn->...kn", diff, jac)
    return values, grads


def rate_bound_at(d: ArmReachDesign, dist: Array, dt: float) -> Array:
    """:func:`_rate_bound` at the end effector's distance ``dist`` from the obstacle's centre."""
    eps = d.joint_speed_noise
    w = d.max_joint_speed + eps
    lam1, lam2 = d.lambda1, d.lambda2
    return 2.0 * eps * eps * lam1 * lam1 + 2.0 * w * w * lam2 * (dist + dt * w * lam1)


def _rate_bound(d: ArmReachDesign, centre: Array, q: Array, dt: float) -> Array:
    r"""``M`` with ``d/ds [grad h_j(q(s)) . v] >= -M`` for fixed ``v`` over one period.

    Here ``v = max_joint_speed u + w`` for a fixed admissible ``(u, w)`` and
    ``qdot(s) = max_joint_speed u + w(s)``. Differentiating ``2 (p - c)^T J v``::

        d/ds = 2 (J qdot)^T (J v) + 2 (p - c)^T (dJ/ds) v.

    The first term equals ``2 |J v|^2 + 2 (J (w(s) - w))^T (J v) >=
    -2 eps^2 Lambda_1^2`` (minimise ``x^2 - a x`` over ``x``), with the noise
    bound ``eps`` and ``|J z| <= ||z||_inf Lambda_1``, ``Lambda_1 = sum_i i a_i``
    (link ``i`` turns at ``|qdot_1 + .. + qdot_i| <= i ||qdot||_inf``); it
    vanishes without noise. The second is at least ``-2 |p(s) - c| w^2
    Lambda_2`` with ``Lambda_2 = sum_i i^2 a_i``, ``w = max_joint_speed + eps``
    and ``|p(s) - c| <= |p - c| + dt w Lambda_1``.
    """
    p = forward_kinematics(q, d.lengths)
    return rate_bound_at(d, np.linalg.norm(p - centre, axis=-1), dt)


@numba.njit(cache=True, nogil=True)
def _end_effector_terms_kernel(
    q: Array, lengths: Array, obstacles: Array, consts: Array, out: Array
) -> None:
    """Every term of the end-effector barrier rows at ``q`` in one compiled pass.

    The operations of :func:`_fused_terms_python` in the same order (the
    filter's hot path; tested equal to it and to the generic per-row composition):
    ``h_j = ||p - c_j||^2 - (r_j + delta)^2`` (eq. 68), ``L_g h_j = max_joint_speed
    grad h_j`` with ``grad h_j = 2 J^T (p - c_j)``, the worst case ``-eps ||grad h_j||_1``
    of the box-bounded joint-speed noise and the sampled-data rate bound of
    :func:`_rate_bound`.

    Args:
        q: the joint angles, shape ``(n,)``.
        lengths: the link lengths, shape ``(n,)``.
        obstacles: ``(c_x, c_y, (r + delta)^2)`` per obstacle, shape ``(k, 3)``.
        consts: ``(max_joint_speed, eps, 2 eps^2 L1^2, 2 w^2 L2, dt w L1)``.
        out: filled with the values (``k``), the drift terms ``L_f h`` (``k`` zeros:
            the arm has no drift), ``L_g h`` (``k n``, row major), the worst cases
            (``k``) and the rate bounds (``k``), shape ``(k (n + 4),)``: the layout of
            ``SafetySpec.fused_terms_flat``. (Written in place: returning a new array
            from compiled code costs more than this whole pass.)
    """
    n = q.shape[0]
    k = obstacles.shape[0]
    speed, eps = consts[0], consts[1]
    base_rate, rate_gain, rate_reach = consts[2], consts[3], consts[4]
    cs = np.empty(n)
    ss = np.empty(n)
    theta = px = py = 0.0
    for i in range(n):
        theta += q[i]
        c = math.cos(theta) * lengths[i]
        s = math.sin(theta) * lengths[i]
        cs[i], ss[i] = c, s
        px += c
        py += s
    jx = np.empty(n)  # Jacobian columns, from the last link inward (reverse cumulative sums)
    jy = np.empty(n)
    acc_x = acc_y = 0.0
    for i in range(n - 1, -1, -1):
        acc_x -= ss[i]
        acc_y += cs[i]
        jx[i], jy[i] = acc_x, acc_y
    for j in range(k):
        dx, dy = px - obstacles[j, 0], py - obstacles[j, 1]
        d2 = dx * dx + dy * dy
        two_dx, two_dy = 2.0 * dx, 2.0 * dy
        total = 0.0
        for i in range(n):
            g = two_dx * jx[i] + two_dy * jy[i]
            out[2 * k + j * n + i] = speed * g
            total += abs(g)
        out[j] = d2 - obstacles[j, 2]
        out[k + j] = 0.0
        out[k * (n + 2) + j] = -eps * total if eps != 0.0 else 0.0
        out[k * (n + 3) + j] = base_rate + rate_gain * (math.sqrt(d2) + rate_reach)


def fused_terms_with(d: ArmReachDesign, q: Array, obstacles: Array) -> BarrierTerms:
    """Every term of the rows at ``q``, obstacles given as rows ``(c_x, c_y, (r + delta)^2)``.

    The same quantities as the generic composition of ``_stacked``, ``f``, ``g``, the
    disturbance and ``_rate_bound``, computed by :func:`_end_effector_terms_kernel`
    (tested equal to the plain-float :func:`_fused_terms_python` and to the generic
    composition).
    """
    n, k = d.n_links, len(obstacles)
    out = np.empty(k * (n + 4))
    _end_effector_terms_kernel(
        np.asarray(q, dtype=np.float64), d.lengths, obstacles, d.kernel_consts, out
    )
    flat = out.tolist()
    base = k * (n + 2)
    if k == 1:  # the default layout: no per-row slicing
        return BarrierTerms(flat[:1], [0.0], [flat[2:base]], flat[base : base + 1], flat[-1:])
    inputs = [flat[2 * k + j * n : 2 * k + (j + 1) * n] for j in range(k)]
    return BarrierTerms(flat[:k], [0.0] * k, inputs, flat[base : base + k], flat[base + k :])


def _fused_terms_flat(d: ArmReachDesign, obstacles: Array, q: Array) -> Array:
    """:func:`fused_terms_with` as one flat array (``SafetySpec.fused_terms_flat``).

    ``q`` of shape ``(n,)`` gives ``(k (n + 4),)``: the compiled pass's own buffer.
    A batch ``(N, n)`` gives ``(N, k (n + 4))``, each row the single state's numbers.
    """
    q = np.asarray(q, dtype=np.float64)
    size = len(obstacles) * (d.n_links + 4)
    if q.ndim == 2:
        out = np.empty((q.shape[0], size))
        for row, x in zip(out, q, strict=True):
            _end_effector_terms_kernel(x, d.lengths, obstacles, d.kernel_consts, row)
        return out
    out = np.empty(size)
    _end_effector_terms_kernel(q, d.lengths, obstacles, d.kernel_consts, out)
    return out


def _fused_terms_python(
    d: ArmReachDesign, q: Array, obstacle_terms: Sequence[tuple[float, float, float]]
) -> BarrierTerms:
    """:func:`fused_terms_with` in plain Python floats (the reference of the compiled pass)."""
    cos, sin = math.cos, math.sin
    theta = px = py = 0.0
    cs, ss = [], []
    for qi, ai in zip(q.tolist(), d.link_lengths, strict=True):
        theta += qi
        c, s = cos(theta) * ai, sin(theta) * ai
        cs.append(c)
        ss.append(s)
        px += c
        py += s
    # Jacobian columns, from the last link inward (reverse cumulative sums)
    jx, jy = [], []
    acc_x = acc_y = 0.0
    for c, s in zip(reversed(cs), reversed(ss), strict=True):
        acc_x -= s
        acc_y += c
        jx.append(acc_x)
        jy.append(acc_y)
    jx.reverse()
    jy.reverse()
    speed, eps = d.max_joint_speed, d.joint_speed_noise
    base_rate, rate_gain, rate_reach = d.rate_consts
    values, inputs, worst, rates = [], [], [], []
    for cx, cy, rs2 in obstacle_terms:
        dx, dy = px - cx, py - cy
        d2 = dx * dx + dy * dy
        two_dx, two_dy = 2.0 * dx, 2.0 * dy
        grad = [two_dx * gx + two_dy * gy for gx, gy in zip(jx, jy, strict=True)]
        values.append(d2 - rs2)
        inputs.append([speed * gi for gi in grad])
        worst.append(-eps * sum(map(abs, grad)) if eps else 0.0)
        rates.append(base_rate + rate_gain * (math.sqrt(d2) + rate_reach))
    return BarrierTerms(values, [0.0] * len(values), inputs, worst, rates)


def push_away(
    d: ArmReachDesign, stacked: Callable[[Array], tuple[Array, Array]], q: Array
) -> Array:
    """The backup: zero joint speed without noise, else ``sign(grad h)`` of the lowest row."""
    if d.joint_speed_noise == 0.0:
        return np.zeros(q.shape[:-1] + (d.n_links,))
    values, grads = stacked(q)
    j = np.argmin(values, axis=-1)
    g = np.take_along_axis(grads, j[..., None, None], axis=-2)[..., 0, :]
    return np.where(g >= 0.0, 1.0, -1.0)


def _drift(q: Array) -> Array:
    """``f(q) = 0``: the arm is velocity controlled."""
    return np.zeros(np.shape(q))


def _input_matrix(d: ArmReachDesign, q: Array) -> Array:
    """``g(q) = max_joint_speed I``, broadcast over leading axes."""
    n = d.n_links
    return np.broadcast_to(d.input_eye, np.shape(q)[:-1] + (n, n)).copy()


def _reach_value(d: ArmReachDesign, target: Array, q: Array) -> Array:
    """``V(q) = ||p(q) - p_target||^2``, the reaching task's CLF candidate."""
    e = forward_kinematics(q, d.lengths) - target
    return np.einsum("...d,...d->...", e, e)


def _reach_grad(d: ArmReachDesign, target: Array, q: Array) -> Array:
    """``grad V = 2 J^T (p - p_target)``."""
    e = forward_kinematics(q, d.lengths) - target
    return 2.0 * np.einsum("...d,...dn->...n", e, jacobian(q, d.lengths))


def check_end_effector_clear(d: ArmReachDesign, obstacles: Array, q0: Array, noise: float) -> None:
    """The end effector of the start pose ``q0`` lies beyond every inflated disk plus the noise."""
    p0 = forward_kinematics(q0, d.lengths)
    slack = d.lambda1 * noise
    for x, y, r in obstacles:
        dist = float(np.hypot(p0[0] - x, p0[1] - y))
        need = r + d.clearance + slack
        if dist <= need:
            raise ConfigurationError(
                f"obstacle (x={x}, y={y}, r={r}) covers the start pose: the end effector "
                "starts "
                f"at {np.round(p0, 3).tolist()}, {dist:.3f} m from its centre, but must be more "
                f"than r + clearance + start-pose noise = {need:.3f} m away"
            )


# ---------------------------------------------------------------------- the collision model
class EndEffectorBarriers:
    """``collision="end_effector"``: one barrier per obstacle on the end effector (eq. 68).

    The env chooses this object (or :class:`~safe_envs.arm_reach.links.LinkBarriers`)
    at construction; :meth:`with_layout` gives the episode's, whose bound methods are
    the spec's callables (picklable, unlike closures). Besides the rows it answers what
    depends on the collision model: the start pose's check, the sampler's extra rule,
    the observation's clearance column and the constraint values of ``info``.
    """

    #: the unit of the constraint values
    constraint_unit = "m^2"
    #: what the spec's ``units`` add for this model
    units_suffix = ""

    def __init__(self, design: ArmReachDesign, layout: ObstacleLayout | None = None) -> None:
        self.design = design
        self.layout = layout if layout is not None else empty_layout(0)

    def with_layout(self, layout: ObstacleLayout) -> EndEffectorBarriers:
        """The same model over another episode's obstacles."""
        return EndEffectorBarriers(self.design, layout)

    # -------------------------------------------------------------- the layout rules
    def uncertified(self) -> list[str]:
        """Why this collision model lies outside the certified region (none)."""
        return []

    def check_start_clear(self, obstacles: Array, q0: Array, noise: float) -> None:
        """``ConfigurationError`` unless the start pose's end effector keeps clear."""
        check_end_effector_clear(self.design, obstacles, q0, noise)

    def start_clear(self, centers: Array, safe_radii: Array, q0: Array, margin: float) -> bool:
        """The sampler's extra rule for the start pose (none: the general rules suffice)."""
        return True

    # -------------------------------------------------------------- the episode's rows
    def stacked(self, q: Array) -> tuple[Array, Array]:
        """Every barrier's value and gradient at ``q`` (:func:`_stacked`)."""
        return _stacked(self.design, self.layout.centers, self.layout.safe_radii, q)

    def value(self, j: int, q: Array) -> Array:
        """``h_j(q)``."""
        return self.stacked(q)[0][..., j]

    def grad(self, j: int, q: Array) -> Array:
        """``grad h_j(q)``."""
        return self.stacked(q)[1][..., j, :]

    def rate(self, j: int, q: Array, dt: float) -> Array:
        """The rate bound ``M_j`` (:func:`_rate_bound`)."""
        return _rate_bound(self.design, self.layout.centers[j], q, dt)

    def fused_terms(self, q: Array) -> BarrierTerms:
        """All barrier-condition terms at one state in one compiled pass (the filter's hot path)."""
        return fused_terms_with(self.design, q, self.layout.array)

    def fused_terms_flat(self, q: Array) -> Array:
        """:meth:`fused_terms` as one flat array (:func:`_fused_terms_flat`)."""
        return _fused_terms_flat(self.design, self.layout.array, q)

    def backup(self, q: Array) -> Array:
        """Zero joint speed without noise, else away from the nearest obstacle (``push_away``)."""
        return push_away(self.design, self.stacked, q)

    def rows(self) -> tuple[tuple[Barrier, ...], tuple[Barrier, ...]]:
        """The spec's barriers and constraints (the same functions)."""
        lay = self.layout
        barriers = tuple(
            Barrier(
                name=f"obstacle_{j}",
                h=functools.partial(self.value, j),
                grad=functools.partial(self.grad, j),
                rate_bound=functools.partial(self.rate, j),
                description=(
                    f"||p(q) - c||^2 - (r + delta)^2 for c=({lay.centers[j, 0]:.3f}, "
                    f"{lay.centers[j, 1]:.3f}), r={lay.radii[j]:.3f}, "
                    f"delta={self.design.clearance} (eq. 68)"
                ),
            )
            for j in range(lay.radii.shape[0])
        )
        return barriers, barriers

    # -------------------------------------------------------------- obs / info
    def observation(self, q: Array, p: Array, target: Array) -> np.ndarray:
        """The env's observation in plain floats (the clearance ``||p - c_j|| - R_j``)."""
        qs = q.tolist()
        px, py = p.tolist()
        tx, ty = target.tolist()
        obs = [math.cos(v) for v in qs] + [math.sin(v) for v in qs] + [tx, ty, px - tx, py - ty]
        lay = self.layout
        for (cx, cy), r, rs in zip(
            lay.centers.tolist(), lay.radii.tolist(), lay.safe_radii.tolist(), strict=True
        ):
            dx, dy = cx - px, cy - py
            obs += [dx, dy, r, math.sqrt(dx * dx + dy * dy) - rs]
        return np.array(obs, dtype=np.float32)

    def report(self, q: Array, p: Array) -> tuple[Array, float, bool]:
        """``h_j`` at the end effector ``p``, the lowest, and whether ``p`` is inside a disk."""
        px, py = p.tolist()
        values, collision = [], False
        for (cx, cy, rs2), r in zip(self.layout.terms, self.layout.radii.tolist(), strict=True):
            dx, dy = px - cx, py - cy
            d2 = dx * dx + dy * dy
            values.append(d2 - rs2)  # h_j, eq. 68
            collision = collision or d2 < r * r  # inside the disk itself (delta excluded)
        return np.array(values), min(values), collision


# ---------------------------------------------------------------------- the spec
def build_spec(
    d: ArmReachDesign,
    barriers: EndEffectorBarriers | LinkBarriers,
    q: Array,
    target: Array,
    uncertified: tuple[str, ...],
    value_tables: tuple[Any, ...],
) -> SafetySpec:
    """The episode's :class:`~safe_envs.spec.SafetySpec` from its barriers (either model).

    ``q`` is the probe state, ``target`` the reaching task's (its Lyapunov function),
    ``uncertified`` why the configuration is outside the certified region and
    ``value_tables`` the HJ tables of a fixed layout.
    """
    n = d.n_links
    rows, constraints = barriers.rows()
    noise = d.joint_speed_noise
    disturbance = (
        Disturbance(
            matrix=np.eye(n),
            low=np.full(n, -noise),
            high=np.full(n, noise),
            names=tuple(f"joint_speed_noise_{i}" for i in range(n)),
            units="rad/s",
        )
        if noise > 0
        else None
    )
    return SafetySpec(
        f=_drift,
        g=functools.partial(_input_matrix, d),
        dt=d.dt,
        action_low=-np.ones(n),
        action_high=np.ones(n),
        constraints=constraints,
        barriers=rows,
        backup=barriers.backup,
        disturbance=disturbance,
        alpha=0.5 / d.dt,
        probe_state=q.copy(),
        state_names=tuple(f"q{i}" for i in range(n)),
        action_names=tuple(f"qdot{i}/max_joint_speed" for i in range(n)),
        units="state: rad; action: fraction of max_joint_speed; h: m^2" + barriers.units_suffix,
        vectorized=True,
        value_tables=value_tables,
        stacked_barriers=barriers.stacked,
        fused_terms=barriers.fused_terms,
        fused_terms_flat=barriers.fused_terms_flat,
        lyapunov=Lyapunov(
            name="reaching",
            V=functools.partial(_reach_value, d, target),
            grad=functools.partial(_reach_grad, d, target),
            description="||p(q) - p_target||^2",
        ),
        uncertified=uncertified,
        state_box=(-math.pi * np.ones(n), math.pi * np.ones(n)),
    )
