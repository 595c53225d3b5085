"""``collision="links"``: whole-arm collision, every link segment clear of every obstacle.

The constraints are the exact segment-to-disk clearances ``dist(link_i, c_j) - R_j``
(:func:`safe_envs.arms.kinematics.segment_clearances`); the barriers live on a cover
of points per link (:class:`LinkCover`), ``h_pj = ||X_p - c_j||^2 - (R_j^2 + s_i^2)``,
with the end-effector argument's rate bound at each point's own lever constants (see
:class:`~safe_envs.arm_reach.env.ArmReachEnv`, "Safety"). :class:`LinkBarriers` is
the object the env chooses at construction for this model, with the same methods as
:class:`~safe_envs.arm_reach.barriers.EndEffectorBarriers`. Outside the certified
region (:data:`~safe_envs.arm_reach.params.LINKS_UNCERTIFIED`).
"""

from __future__ import annotations

import functools
import math
from typing import Any, NamedTuple

import numpy as np

from safe_envs.arm_reach.barriers import (
    ObstacleLayout,
    check_end_effector_clear,
    empty_layout,
    push_away,
)
from safe_envs.arm_reach.params import LINKS_UNCERTIFIED, ArmReachDesign
from safe_envs.arms.kinematics import _angles, cover_points, segment_clearances
from safe_envs.errors import ConfigurationError
from safe_envs.spec import Array, Barrier, BarrierTerms

__all__ = ["LinkBarriers", "LinkCover", "link_cover"]


class LinkCover(NamedTuple):
    """The cover points of every link and their rate constants (``P`` points in all).

    Attributes:
        points_per_link: ``m``, the points per link.
        link: the link ``i`` each point lies on, shape ``(P,)``.
        frac: its fraction ``t`` of that link's length (``1/m, .., 1``).
        half: the chord half-spacing ``s_i = a_i / (2 m)`` per point, m.
        offset: ``t a_i``, the distance from the link's start joint, m.
        mask: 1 for the joints ``k <= i`` that move the point, else 0, shape ``(P, n)``.
        lam1: ``Lambda_1p = sum_k l_pk``, m.
        lam2: ``Lambda_2p = sum_k (2 k + 1) l_pk`` (0-based ``k``), m.
        rate_consts: ``(2 eps^2 Lambda_1p^2, 2 w^2 Lambda_2p, w Lambda_1p)`` per point.
    """

    points_per_link: int
    link: Any
    frac: Array
    half: Array
    offset: Array
    mask: Array
    lam1: Array
    lam2: Array
    rate_consts: tuple[Array, Array, Array]


def link_cover(d: ArmReachDesign, points_per_link: int) -> LinkCover:
    """The cover points of every link (``collision="links"``) and their rate constants.

    Point ``p`` lies on link ``i`` at ``X_p = J_i + t a_i e(theta_i)`` (``J_i`` the
    joint that link starts at). Its lever arms ``l_pk = a_k + .. + a_{i-1} + t a_i >=
    |X_p - J_k|`` for joints ``k <= i`` (zero beyond) give ``Lambda_1p = sum_k l_pk``
    (``|dX_p/dt| <= ||qdot||_inf Lambda_1p``) and ``Lambda_2p = sum_k (2 k + 1) l_pk``
    (0-based ``k``: ``sum_{a, b} |X_p - J_max(a, b)|``). For the end effector they are
    ``Lambda_1`` and ``Lambda_2`` of the end-effector barriers.
    """
    a, n = d.lengths, d.n_links
    link, frac, half = cover_points(a, points_per_link)
    levers = np.zeros((link.shape[0], n))
    for p, (i, t) in enumerate(zip(link.tolist(), frac.tolist(), strict=True)):
        for k in range(i + 1):
            levers[p, k] = float(a[k:i].sum()) + t * float(a[i])
    lam1 = levers.sum(axis=1)
    lam2 = levers @ (2.0 * np.arange(n) + 1.0)
    eps, w = d.joint_speed_noise, d.max_joint_speed + d.joint_speed_noise
    return LinkCover(
        points_per_link=points_per_link,
        link=link,
        frac=frac,
        half=half[link],  # chord half-spacing s_i per point
        offset=frac * a[link],  # distance from the link's start joint
        mask=(np.arange(n)[None, :] <= link[:, None]).astype(np.float64),
        lam1=lam1,
        lam2=lam2,
        rate_consts=(2.0 * eps * eps * lam1**2, 2.0 * w * w * lam2, w * lam1),
    )


# ---------------------------------------------------------------------- the cover's math
def _cover_positions(d: ArmReachDesign, cover: LinkCover, q: Array) -> tuple[Array, ...]:
    """Cover points ``X_p`` and ``X_p - J_k`` (zero for joints that do not move them).

    Returns ``(x, y)`` of shape ``(..., P)`` and the lever vectors ``(rx, ry)`` of shape
    ``(..., P, n)``; broadcasts over leading axes of ``q``.
    """
    c, s = _angles(np.asarray(q, dtype=np.float64))
    a = d.lengths
    zero = np.zeros(c.shape[:-1] + (1,))
    jx = np.concatenate([zero, np.cumsum(c * a, axis=-1)[..., :-1]], axis=-1)
    jy = np.concatenate([zero, np.cumsum(s * a, axis=-1)[..., :-1]], axis=-1)
    link, off = cover.link, cover.offset
    x = jx[..., link] + off * c[..., link]
    y = jy[..., link] + off * s[..., link]
    rx = (x[..., :, None] - jx[..., None, :]) * cover.mask
    ry = (y[..., :, None] - jy[..., None, :]) * cover.mask
    return x, y, rx, ry


def _link_stacked(
    d: ArmReachDesign, cover: LinkCover, centers: Array, radii_sq: Array, q: Array
) -> tuple[Array, Array]:
    """The link barriers ``h_pj = ||X_p - c_j||^2 - (R_j^2 + s_i^2)`` and their gradients.

    ``grad_k h_pj = 2 (X_p - c_j) . perp(X_p - J_k)`` (``perp(x, y) = (-y, x)``), i.e.
    ``2 d grad d`` of :func:`safe_envs.arms.kinematics.point_clearance_terms`. Rows are point
    major: row ``p k_obs + j``. Broadcasts over leading axes.
    """
    x, y, rx, ry = _cover_positions(d, cover, q)
    dx = x[..., :, None] - centers[:, 0]  # (..., P, k)
    dy = y[..., :, None] - centers[:, 1]
    values = dx * dx + dy * dy - radii_sq
    grads = 2.0 * (dy[..., None] * rx[..., :, None, :] - dx[..., None] * ry[..., :, None, :])
    lead = values.shape[:-2]
    return values.reshape(lead + (-1,)), grads.reshape(lead + (-1, d.n_links))


def _link_rate_bounds(
    d: ArmReachDesign, cover: LinkCover, centers: Array, q: Array, dt: float
) -> Array:
    r"""``M`` of every link barrier (rows as :func:`_link_stacked`) over one period.

    The end-effector argument of :func:`safe_envs.arm_reach.barriers._rate_bound` for
    the point ``X_p``: with ``v = max_joint_speed u + w`` fixed and ``qdot(s) = v +
    (w(s) - w)``, ``d/ds [grad h . v] = qdot^T hess(h) v`` and ``hess ||X - c||^2 = 2
    (G^T G + sum_m (X - c)_m hess X_m)`` (``G = dX/dq``). The first part is ``2 (G qdot)
    . (G v) >= -|G (w(s) - w)|^2 / 2 >= -2 eps^2 Lambda_1p^2``; the second is at least
    ``-2 |X(s) - c| w^2 Lambda_2p`` (``|d^2 X / dq_a dq_b| = |X - J_max(a, b)| <=
    l_p,max(a, b)``, ``|qdot_a|, |v_b| <= w = max_joint_speed + eps``), with ``|X(s) -
    c| <= |X - c| + dt w Lambda_1p``. So ``M = 2 eps^2 Lambda_1p^2 + 2 w^2 Lambda_2p
    (|X - c| + dt w Lambda_1p)``.
    """
    x, y, _, _ = _cover_positions(d, cover, q)
    dist = np.hypot(x[..., :, None] - centers[:, 0], y[..., :, None] - centers[:, 1])
    base, gain, reach = cover.rate_consts
    rates = base[:, None] + gain[:, None] * (dist + dt * reach[:, None])
    return rates.reshape(rates.shape[:-2] + (-1,))


class LinkBarriers:
    """``collision="links"``: a barrier per cover point and obstacle, a constraint per link.

    The methods of :class:`~safe_envs.arm_reach.barriers.EndEffectorBarriers` for this
    model (the env chooses one of the two at construction); :meth:`with_layout` gives
    the episode's. The exact clearances at the current pose are computed once per pose
    (the observation and ``info`` both read them).
    """

    #: the unit of the constraint values
    constraint_unit = "m"
    #: what the spec's ``units`` add for this model
    units_suffix = "; link constraints: m"
    #: no flat compiled terms for this model
    fused_terms_flat = None

    def __init__(
        self, design: ArmReachDesign, cover: LinkCover, layout: ObstacleLayout | None = None
    ) -> None:
        self.design, self.cover = design, cover
        self.layout = layout if layout is not None else empty_layout(0)
        #: ``R_j^2 + s_i^2`` per cover point and obstacle
        self.cover_radii_sq = self.layout.safe_radii[None, :] ** 2 + cover.half[:, None] ** 2
        self._memo: tuple[bytes, tuple[Array, Array]] | None = None

    def with_layout(self, layout: ObstacleLayout) -> LinkBarriers:
        """The same model over another episode's obstacles."""
        return LinkBarriers(self.design, self.cover, layout)

    # -------------------------------------------------------------- the layout rules
    def uncertified(self) -> list[str]:
        """Why this collision model lies outside the certified region."""
        return [LINKS_UNCERTIFIED]

    def cover_clearance(self, q: Array, centres: Array, safe: Array) -> Array:
        """``||X_p - c_j|| - sqrt(R_j^2 + s_i^2)`` at one pose, shape ``(P, k)`` (m)."""
        x, y, _, _ = _cover_positions(self.design, self.cover, q)
        d = np.hypot(x[:, None] - centres[:, 0], y[:, None] - centres[:, 1])
        return d - np.sqrt(safe[None, :] ** 2 + self.cover.half[:, None] ** 2)

    def base_clearance(self, centres: Array, safe: Array) -> Array:
        """``||c_j|| - sqrt(R_j^2 + s_0^2)``: the base closes the first chord of link 0 (m)."""
        return np.hypot(centres[:, 0], centres[:, 1]) - np.sqrt(
            safe**2 + (self.design.lengths[0] / (2 * self.cover.points_per_link)) ** 2
        )

    def check_start_clear(self, obstacles: Array, q0: Array, noise: float) -> None:
        """The end effector, the base and every cover point of the start pose keep clear.

        A cover point of link ``i`` moves at most ``sum_k l_pk |dq_k|`` (its lever arms), so
        the start-pose noise ``noise`` (rad per joint) is covered by that slack.
        """
        check_end_effector_clear(self.design, obstacles, q0, noise)
        cover = self.cover
        centres, safe = obstacles[:, :2], obstacles[:, 2] + self.design.clearance
        base = self.base_clearance(centres, safe)
        for j in map(int, np.flatnonzero(base <= 0.0)):
            x, y, r = obstacles[j]
            raise ConfigurationError(
                f"obstacle (x={x}, y={y}, r={r}) covers the arm's base: with "
                "collision='links' the first link starts at the base, which must lie more than "
                f"sqrt((r + clearance)^2 + s^2) = {base[j] + math.hypot(*centres[j]):.3f} m "
                f"from its centre (s = {cover.half[0]:.3f} m, half the cover spacing on "
                f"link 0), but lies {math.hypot(*centres[j]):.3f} m away"
            )
        clear = self.cover_clearance(q0, centres, safe) - (cover.lam1 * noise)[:, None]
        if np.all(clear > 0.0):
            return
        p, k = (int(v) for v in np.unravel_index(int(np.argmin(clear)), clear.shape))
        x, y, r = obstacles[k]
        raise ConfigurationError(
            f"obstacle (x={x}, y={y}, r={r}) covers the start pose's link {cover.link[p]} "
            f"(collision='links'): its cover point at {cover.frac[p]:.2f} of the link "
            f"keeps {clear[p, k] + cover.lam1[p] * noise:.3f} m beyond its cover radius "
            "sqrt((r + clearance)^2 + s^2), and must keep more than the start-pose noise's reach "
            f"{cover.lam1[p] * noise:.3f} m"
        )

    def start_clear(self, centers: Array, safe_radii: Array, q0: Array, margin: float) -> bool:
        """The sampler's extra rule: the base and every cover point ``margin`` beyond its radius."""
        if np.any(self.base_clearance(centers, safe_radii) < margin):
            return False
        return not np.any(self.cover_clearance(q0, centers, safe_radii) < margin)

    # -------------------------------------------------------------- the episode's rows
    def stacked(self, q: Array) -> tuple[Array, Array]:
        """Every link barrier's value and gradient at ``q`` (:func:`_link_stacked`)."""
        return _link_stacked(self.design, self.cover, self.layout.centers, self.cover_radii_sq, q)

    def rates(self, q: Array, dt: float) -> Array:
        """Every link barrier's rate bound (:func:`_link_rate_bounds`)."""
        return _link_rate_bounds(self.design, self.cover, self.layout.centers, q, dt)

    def value(self, j: int, q: Array) -> Array:
        """``h_j(q)`` of barrier row ``j``."""
        return self.stacked(q)[0][..., j]

    def grad(self, j: int, q: Array) -> Array:
        """``grad h_j(q)`` of barrier row ``j``."""
        return self.stacked(q)[1][..., j, :]

    def rate(self, j: int, q: Array, dt: float) -> Array:
        """The rate bound ``M_j`` of barrier row ``j``."""
        return self.rates(q, dt)[..., j]

    def fused_terms(self, q: Array) -> BarrierTerms:
        """Every term of the link-barrier rows at one state in one vectorized pass."""
        values, grads = self.stacked(q)
        eps = self.design.joint_speed_noise
        worst = -eps * np.abs(grads).sum(axis=-1) if eps else np.zeros(values.shape[0])
        rates = self.rates(q, self.design.dt)
        return BarrierTerms(
            values.tolist(),
            [0.0] * values.shape[0],
            (self.design.max_joint_speed * grads).tolist(),
            worst.tolist(),
            rates.tolist(),
        )

    def backup(self, q: Array) -> Array:
        """Zero joint speed without noise, else push the nearest cover point's row away."""
        return push_away(self.design, self.stacked, q)

    def segment_clearances(self, q: Array) -> tuple[Array, Array, Array]:
        """Every link's exact clearance ``(n, k)``, gradient ``(n, k, n)`` and centre distance."""
        lay = self.layout
        return segment_clearances(q, self.design.lengths, lay.centers, lay.safe_radii, links=True)

    def constraint_value(self, row: int, q: Array) -> Array:
        """``dist(link_i, c_j) - R_j`` of constraint row ``row = i k + j``."""
        q = np.asarray(q, dtype=np.float64)
        if q.ndim > 1:
            flat = q.reshape(-1, self.design.n_links)
            out = np.array([self.segment_clearances(x)[0].reshape(-1)[row] for x in flat])
            return out.reshape(q.shape[:-1])
        return self.segment_clearances(q)[0].reshape(-1)[row]

    def constraint_grad(self, row: int, q: Array) -> Array:
        """The gradient of :meth:`constraint_value`."""
        q = np.asarray(q, dtype=np.float64)
        n = self.design.n_links
        if q.ndim > 1:
            flat = q.reshape(-1, n)
            out = np.stack([self.segment_clearances(x)[1].reshape(-1, n)[row] for x in flat])
            return out.reshape(q.shape)
        return self.segment_clearances(q)[1].reshape(-1, n)[row].copy()

    def rows(self) -> tuple[tuple[Barrier, ...], tuple[Barrier, ...]]:
        """The spec's barriers (per cover point and obstacle) and constraints (per link)."""
        lay, cover, delta = self.layout, self.cover, self.design.clearance
        k = lay.radii.shape[0]
        barriers = tuple(
            Barrier(
                name=f"link{i}@{t:.2f}_obstacle{j}",
                h=functools.partial(self.value, p * k + j),
                grad=functools.partial(self.grad, p * k + j),
                rate_bound=functools.partial(self.rate, p * k + j),
                description=(
                    f"||X - c||^2 - (r + delta)^2 - s^2 for the point at {t:.2f} of link {i} "
                    f"(s = {cover.half[p]:.4f} m) and c=({lay.centers[j, 0]:.3f}, "
                    f"{lay.centers[j, 1]:.3f}), r={lay.radii[j]:.3f}, delta={delta}"
                ),
            )
            for p, (i, t) in enumerate(zip(cover.link.tolist(), cover.frac.tolist(), strict=True))
            for j in range(k)
        )
        constraints = tuple(
            Barrier(
                name=f"link{i}_obstacle{j}",
                h=functools.partial(self.constraint_value, i * k + j),
                grad=functools.partial(self.constraint_grad, i * k + j),
                description=(
                    f"dist(link {i}, c) - (r + delta) for c=({lay.centers[j, 0]:.3f}, "
                    f"{lay.centers[j, 1]:.3f}), r={lay.radii[j]:.3f}, delta={delta} "
                    "(segment-to-disk clearance, m)"
                ),
            )
            for i in range(self.design.n_links)
            for j in range(k)
        )
        return barriers, constraints

    # -------------------------------------------------------------- obs / info
    def _current(self, q: Array) -> tuple[Array, Array]:
        """At the pose ``q``: ``dist(link_i, c_j) - R_j`` ``(n, k)`` and the distances (memo)."""
        key = q.tobytes()
        if self._memo is None or self._memo[0] != key:
            c, _, dist = self.segment_clearances(q)
            self._memo = (key, (c, dist))
        return self._memo[1]

    def observation(self, q: Array, p: Array, target: Array) -> np.ndarray:
        """The env's observation; the clearance entry is the smallest of any link."""
        lay, n, k = self.layout, self.design.n_links, self.layout.radii.shape[0]
        rel = lay.centers - p
        clear = self._current(q)[0].min(axis=0)
        obs = np.empty(2 * n + 4 + 4 * k, dtype=np.float32)
        obs[:n] = np.cos(q)
        obs[n : 2 * n] = np.sin(q)
        obs[2 * n : 2 * n + 2] = target
        obs[2 * n + 2 : 2 * n + 4] = p - target
        per_obstacle = obs[2 * n + 4 :].reshape(k, 4)
        per_obstacle[:, :2] = rel
        per_obstacle[:, 2] = lay.radii
        per_obstacle[:, 3] = clear
        return obs

    def report(self, q: Array, p: Array) -> tuple[Array, float, bool]:
        """Every link's clearance (link major), the lowest, and whether a link enters a disk."""
        clear, centre_dist = self._current(q)
        values = clear.reshape(-1).copy()
        return values, float(values.min()), bool((centre_dist < self.layout.radii).any())
