"""ArmReach's certified region: which configurations and layouts it covers, and why not.

The parameter conditions (:func:`parameter_reasons`), the layout conditions
(the radial test and the crevice gap of :mod:`safe_envs.arm_reach.certificate`:
:func:`layout_certified`, :func:`layout_reasons`), the sampler's acceptance test
(:func:`layout_ok`), the construction trial of sampled layouts
(:func:`trial_layouts`, :func:`sampling_reasons`), the largest certified
``max_joint_speed * dt`` (:func:`layout_step_limit`, :func:`sampling_step_limit`)
and the generic tools' draws across the region and its edges
(:func:`draw_certified_kwargs`, :func:`region_edges`) and the grid of the region map
(:func:`map_grid`). See
:class:`~safe_envs.arm_reach.env.ArmReachEnv`, "Certified Region".
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from typing import Any, NamedTuple

import numpy as np

from safe_envs.arm_reach.barriers import EndEffectorBarriers
from safe_envs.arm_reach.certificate import (
    crevice_gap,
    crevice_step_limit,
    push_speed_table,
    radial_ratios,
    radial_step_limits,
)
from safe_envs.arm_reach.links import LinkBarriers
from safe_envs.arm_reach.params import (
    CERTIFIED_N_LINKS,
    MAX_NOISE_RATIO,
    MAX_STEP_ANGLE,
    NOISE_MODES,
    RADIAL_SAFETY,
    SAMPLING_HITS,
    SAMPLING_TRIALS,
    ArmReachDesign,
)
from safe_envs.arms.kinematics import forward_kinematics
from safe_envs.arms.layout import draw_layout
from safe_envs.errors import METHOD, ConfigurationError, method_reason
from safe_envs.region_grid import RegionGrid, grid_slice, sweep
from safe_envs.spec import Array

__all__ = [
    "LayoutSetup",
    "draw_certified_kwargs",
    "layout_certified",
    "layout_ok",
    "layout_reasons",
    "layout_step_limit",
    "parameter_reasons",
    "radial",
    "region_edges",
    "map_grid",
    "rows_parameter_reasons",
    "sampling_reasons",
    "sampling_step_limit",
    "trial_layouts",
]

_EDGES: list[dict[str, Any]] | None = None  # region_edges, computed once


class LayoutSetup(NamedTuple):
    """What a configuration's layouts depend on (the sampler's and the trial's input).

    Attributes:
        design: the arm's :class:`~safe_envs.arm_reach.params.ArmReachDesign`.
        barriers: the collision model (its extra sampling rule).
        home: ``initial_joint_angles``, rad.
        reset_noise_scale: the start-pose noise, rad.
        n_obstacles: the number of obstacles.
        target: the fixed target ``(x, y)`` or None (sampled).
        obstacles: the fixed obstacles ``((x, y, r), ...)`` or None (sampled).
    """

    design: ArmReachDesign
    barriers: EndEffectorBarriers | LinkBarriers
    home: Array
    reset_noise_scale: float
    n_obstacles: int
    target: tuple[float, ...] | None
    obstacles: tuple[tuple[float, float, float], ...] | None


# ---------------------------------------------------------------------- conditions 1-5
def rows_parameter_reasons(
    d: ArmReachDesign, barriers: EndEffectorBarriers | LinkBarriers
) -> list[str]:
    """The parameter conditions under which the rows are always jointly feasible, violated.

    Conditions 1-3 of the noisy certificate (the radial test is tabulated for these);
    each reason is the method's (:func:`~safe_envs.errors.method_reason`).
    """
    n, speed, noise = d.n_links, d.max_joint_speed, d.joint_speed_noise
    reasons = []
    if n not in CERTIFIED_N_LINKS:
        reasons.append(
            f"n_links={n} with joint_speed_noise={noise!r} rad/s: the noisy certificate (the "
            f"radial test, tabulated over the arm's poses) covers n_links in "
            f"{list(CERTIFIED_N_LINKS)}; without noise every n_links is certified"
        )
    if noise > MAX_NOISE_RATIO * speed:
        reasons.append(
            f"joint_speed_noise={noise!r} is out of range of the certified region: allowed "
            f"[0, {MAX_NOISE_RATIO} max_joint_speed] = [0, {MAX_NOISE_RATIO * speed:g}] rad/s "
            f"for max_joint_speed={speed!r}"
        )
    if d.step_angle > MAX_STEP_ANGLE:
        reasons.append(
            f"max_joint_speed * dt = {speed!r} * {d.dt!r} = {d.step_angle:.4g} rad per "
            f"step with joint_speed_noise={noise!r} rad/s is outside the certified region: "
            f"allowed <= {MAX_STEP_ANGLE} rad (without noise any step is certified)"
        )
    return [method_reason(r) for r in reasons + barriers.uncertified()]


def parameter_reasons(d: ArmReachDesign, barriers: EndEffectorBarriers | LinkBarriers) -> list[str]:
    """The parameter conditions of the certified region that this configuration violates.

    None without noise: every configuration is then certified by the stop argument
    (:class:`~safe_envs.arm_reach.env.ArmReachEnv`, "Certified Region"); with noise,
    :func:`rows_parameter_reasons`.
    """
    if d.joint_speed_noise == 0.0:
        return []
    return rows_parameter_reasons(d, barriers)


def radial(d: ArmReachDesign, centre_dist: Array, safe_radius: Array) -> tuple[Array, Array]:
    """Each obstacle's radial certificate: its worst ratio and where (:func:`radial_ratios`)."""
    return radial_ratios(
        push_speed_table(d.link_lengths),
        d.reach,
        d.lams,
        d.step_angle,
        d.noise_ratio,
        centre_dist,
        safe_radius,
    )


def layout_certified(d: ArmReachDesign, obstacles: Array) -> bool:
    """Whether a layout meets the certificate's layout conditions (the sampler's test)."""
    centres, safe = obstacles[:, :2], obstacles[:, 2] + d.clearance
    k = safe.shape[0]
    if k > 1:
        i, j = np.triu_indices(k, 1)
        gaps = np.hypot(*(centres[i] - centres[j]).T) - safe[i] - safe[j]
        need = crevice_gap(d.step_angle, d.noise_ratio, d.lams, np.minimum(safe[i], safe[j]))
        if np.any(gaps < need):
            return False
    ratios, _ = radial(d, np.hypot(*centres.T), safe)
    return bool(np.all(ratios >= RADIAL_SAFETY))


def layout_reasons(d: ArmReachDesign, obstacles: Array) -> list[str]:
    """Why a layout lies outside the certified region (empty: certified)."""
    centres, safe = obstacles[:, :2], obstacles[:, 2] + d.clearance
    dist = np.hypot(*centres.T)
    ratios, where = radial(d, dist, safe)
    reasons = [
        method_reason(_radial_reason(d, obstacles, j, dist, safe, ratios, where))
        for j in map(int, np.flatnonzero(ratios < RADIAL_SAFETY))
    ]
    sigma, rho = d.step_angle, d.noise_ratio
    k = safe.shape[0]
    for i in range(k):
        for j in range(i + 1, k):
            gap = float(np.hypot(*(centres[i] - centres[j])) - safe[i] - safe[j])
            need = float(crevice_gap(sigma, rho, d.lams, np.minimum(safe[i], safe[j])))
            if gap < need:
                reasons.append(
                    METHOD + f"obstacles {i} and {j}: their inflated disks are {gap:.3f} m apart"
                    f"{' (they overlap)' if gap < 0 else ''}, the certificate needs at "
                    f"least {need:.3f} m for max_joint_speed * dt = {sigma:.4g} rad and "
                    f"joint_speed_noise / max_joint_speed = {rho:.3g} (in the crevice "
                    "between two disks their barrier conditions push opposite ways)"
                )
    return reasons


def _radial_reason(
    d: ArmReachDesign,
    obstacles: Array,
    j: int,
    dist: Array,
    safe: Array,
    ratios: Array,
    where: Array,
) -> str:
    """Why obstacle ``j`` fails the radial test, where, and the step angle it passes at."""
    singular = d.singular_radii
    x, y, r = obstacles[j]
    text = (
        f"obstacle {j} (x={x:g}, y={y:g}, r={r:g}, inflated by the clearance to "
        f"{safe[j]:.3f} m): the radial certificate fails ({ratios[j]:.3f} < "
        f"{RADIAL_SAFETY}) at end-effector radius {where[j]:.3f} m"
    )
    near = float(singular[np.argmin(np.abs(singular - where[j]))])
    if abs(where[j] - near) < 0.1 * d.reach:
        text += (
            f", close to the radius {near:.3f} m of a straightened or folded arm "
            f"(singular radii {np.round(singular, 3).tolist()} m), where joint motion "
            "barely moves the end effector away from it"
        )
    limit = float(
        radial_step_limits(
            push_speed_table(d.link_lengths),
            d.reach,
            d.lams,
            d.noise_ratio,
            dist[j : j + 1],
            safe[j : j + 1],
        )[0]
    )
    return text + (
        f"; its disk spans radii {max(dist[j] - safe[j], 0.0):.3f} to "
        f"{dist[j] + safe[j]:.3f} m. Keep its nearest and farthest radii away from the "
        "singular radii, make it larger, or lower max_joint_speed * dt = "
        f"{d.step_angle:.4g} rad"
        + (
            f" (certified for this obstacle up to about {limit:.3g} rad)"
            if limit > 0
            else " (no max_joint_speed * dt certifies this obstacle)"
        )
    )


def layout_ok(
    d: ArmReachDesign,
    barriers: EndEffectorBarriers | LinkBarriers,
    target: Array,
    obstacles: Array,
    *,
    p0: Array,
    margin: float,
    certify: bool = False,
    q0: Array | None = None,
) -> bool:
    """The sampler's acceptance test; ``certify`` adds the region's layout conditions.

    Every inflated disk inside the workspace, ``margin`` clear of the start end-effector
    position ``p0`` and of the target, and away from the singular radii (by ``margin /
    2``, more with noise where the noisy certificate reads the layout: 2-3 links,
    end-effector collision). With ``collision="links"`` (and the start pose ``q0``) the base
    and every cover point of the start pose must also keep ``margin / 2`` beyond their
    cover radius ``sqrt(R_j^2 + s_i^2)``.
    """
    centers, radii = obstacles[:, :2], obstacles[:, 2] + d.clearance
    if q0 is not None and not barriers.start_clear(centers, radii, q0, 0.5 * margin):
        return False
    dist_c = np.linalg.norm(centers, axis=1)
    if np.any(dist_c + radii > d.reach - margin):
        return False
    if np.any(np.linalg.norm(centers - p0, axis=1) < radii + margin):
        return False
    if np.any(np.linalg.norm(centers - target, axis=1) < radii + margin):
        return False
    ring = np.abs(dist_c[:, None] - d.singular_radii[None, :]).min(axis=1)
    # with noise a certified layout needs its disks well away from the singular radii;
    # where the certificate does not read the layout that only starves the sampler
    readable = d.n_links in CERTIFIED_N_LINKS and isinstance(barriers, EndEffectorBarriers)
    rho = min(d.joint_speed_noise / d.max_joint_speed, MAX_NOISE_RATIO) * readable
    ring_margin = 0.5 * margin * (1.0 + 8.0 * rho)
    if not np.all(ring > radii + ring_margin):
        return False
    return not certify or layout_certified(d, obstacles)


# ---------------------------------------------------------------------- condition 6, limits
def trial_layouts(s: LayoutSetup) -> Iterator[Array]:
    """The sampler's draws from a fixed seed that pass its rules other than the certificate.

    They do not depend on ``max_joint_speed * dt`` (only the certificate does), so the
    trial at construction and the largest certified step angle both read them.
    """
    d = s.design
    rng = np.random.default_rng(0)
    target = None if s.target is None else np.asarray(s.target, dtype=np.float64)
    noise = s.reset_noise_scale
    for _ in range(SAMPLING_TRIALS):
        q0 = s.home + rng.uniform(-noise, noise, size=d.n_links)
        p0 = forward_kinematics(q0, d.lengths)
        layout = draw_layout(rng, p0, target, s.n_obstacles, d.reach, d.inner_radius)
        if layout is not None and layout_ok(
            d, s.barriers, *layout, p0=p0, margin=0.1 * d.reach, q0=q0
        ):
            yield layout[1]


def _step_limits(d: ArmReachDesign, layouts: Array, coarse: bool = False) -> Array:
    """Per layout (``(layouts, k, 3)``), its largest certified ``max_joint_speed * dt``."""
    k = layouts.shape[1]
    centres, safe = layouts[..., :2], layouts[..., 2] + d.clearance
    table, rho = push_speed_table(d.link_lengths), d.noise_ratio
    radial_limits = radial_step_limits(
        table,
        d.reach,
        d.lams,
        rho,
        np.hypot(*centres.reshape(-1, 2).T),
        safe.ravel(),
        coarse,
    )
    limits = radial_limits.reshape(-1, k).min(axis=1)
    if k > 1:
        i, j = np.triu_indices(k, 1)
        gaps = np.linalg.norm(centres[:, i] - centres[:, j], axis=-1) - safe[:, i] - safe[:, j]
        crevice = crevice_step_limit(rho, d.lams, gaps, np.minimum(safe[:, i], safe[:, j]))
        limits = np.minimum(limits, crevice.min(axis=1))
    return limits


def layout_step_limit(d: ArmReachDesign, obstacles: Array) -> float:
    """The largest ``max_joint_speed * dt`` that certifies a layout (the rest fixed)."""
    return float(_step_limits(d, obstacles[None])[0])


def sampling_step_limit(s: LayoutSetup) -> float:
    """The largest ``max_joint_speed * dt`` at which the construction trial still passes."""
    layouts = list(trial_layouts(s))
    if len(layouts) < SAMPLING_HITS:
        return 0.0
    stacked = np.stack(layouts)  # (layouts, k, 3)
    rough = _step_limits(s.design, stacked, coarse=True)
    order = np.argsort(rough)[::-1]
    exact = np.zeros(0)
    for start in range(0, len(order), 8):  # exact limits, best rough bounds first
        exact = np.r_[exact, _step_limits(s.design, stacked[order[start : start + 8]])]
        third = np.sort(exact)[::-1][SAMPLING_HITS - 1] if len(exact) >= SAMPLING_HITS else 0
        if start + 8 >= len(order) or rough[order[start + 8]] <= third:
            return float(third)
    return 0.0  # pragma: no cover


def sampling_reasons(s: LayoutSetup) -> list[str]:
    """Empty if the sampler finds certified layouts (a trial, own seed), else why not."""
    d = s.design
    hits = 0
    for arr in trial_layouts(s):
        if layout_certified(d, arr):
            hits += 1
            if hits >= SAMPLING_HITS:
                return []
    limit = sampling_step_limit(s)
    why = (
        f"for these parameters sampled layouts are certified up to max_joint_speed * dt of "
        f"about {limit:.3g} rad"
        if limit > 0
        else "no max_joint_speed * dt certifies enough of them (for these links the noise, "
        "the obstacles or the clearance are too large)"
    )
    return [
        METHOD + f"sampled layouts: only {hits} of {SAMPLING_TRIALS} trial layouts are certified "
        f"(at least {SAMPLING_HITS} must be) for n_links={d.n_links}, link_lengths="
        f"{list(d.link_lengths)}, clearance={d.clearance:g}, n_obstacles="
        f"{s.n_obstacles}, max_joint_speed * dt = {d.step_angle:.4g} rad and "
        f"joint_speed_noise / max_joint_speed = {d.noise_ratio:.3g}: {why}. Lower "
        "max_joint_speed, dt or the noise, or pass obstacles=[(x, y, r), ...] that are "
        "certified"
    ]


# ---------------------------------------------------------------------- draws for the tools
def _slow_probe(make: Callable[..., Any], kwargs: dict[str, Any], rho: float, dt: float) -> Any:
    """The configuration at a tiny step (1e-3 rad): its layout setup."""
    env = make(**kwargs, max_joint_speed=1e-3 / dt, joint_speed_noise=rho * 1e-3 / dt)
    setup: LayoutSetup = env._layouts
    return setup


def draw_certified_kwargs(make: Callable[..., Any], rng: np.random.Generator) -> dict[str, Any]:
    """``gym.make`` kwargs drawn at random across the accepted and certified region.

    ``make`` is the env class. ``n_links`` 2 or 3; link lengths ``None`` (1 m each) or
    drawn in ``[0.5, 1]`` times a scale in ``[0.5, 2]`` m; 1 to 3 sampled obstacles; the
    clearance ``0`` or up to ``0.05`` reach; the noise ratio ``0``, ``0.2`` (the edge) or in
    between, any noise mode; ``dt`` the default or in ``[0.01, 0.2]`` s; then
    ``max_joint_speed * dt`` up to the largest value the construction trial certifies for
    these parameters (at ``0.97`` of it a quarter of the time). Half the draws are
    noise-free instead (:func:`_draw_still_kwargs`: certified by the stop argument over
    the whole accepted range). The result is certified (its spec's ``uncertified`` is
    empty; checked), so every reset samples certified layouts.
    """
    if rng.random() < 0.5:
        return _draw_still_kwargs(make, rng)
    while True:
        n = int(rng.choice(CERTIFIED_N_LINKS))
        kwargs: dict[str, Any] = {"n_links": n}
        if rng.random() < 0.7:
            scale = float(rng.uniform(0.5, 2.0))
            kwargs["link_lengths"] = tuple(
                round(scale * float(v), 2) for v in rng.uniform(0.5, 1.0, n)
            )
        reach = float(sum(kwargs.get("link_lengths", (1.0,) * n)))
        kwargs["n_obstacles"] = int(rng.integers(1, 4))
        kwargs["clearance"] = (
            0.0 if rng.random() < 0.15 else round(float(rng.uniform(0.0, 0.05 * reach)), 4)
        )
        u = rng.random()
        rho = 0.0 if u < 0.35 else MAX_NOISE_RATIO if u < 0.55 else float(rng.uniform(0, 0.2))
        kwargs["noise_mode"] = str(rng.choice(NOISE_MODES))
        dt = 0.05 if rng.random() < 0.3 else round(float(rng.uniform(0.01, 0.2)), 4)
        kwargs["dt"] = dt
        limit = sampling_step_limit(_slow_probe(make, kwargs, rho, dt))
        if limit <= 2e-3:
            continue
        sigma = limit * (0.97 if rng.random() < 0.25 else float(rng.uniform(0.1, 0.97)))
        kwargs["max_joint_speed"] = sigma / dt
        kwargs["joint_speed_noise"] = rho * kwargs["max_joint_speed"]
        try:
            if make(**kwargs)._uncertified:
                continue
        except ConfigurationError:
            continue
        return kwargs


def _draw_still_kwargs(make: Callable[..., Any], rng: np.random.Generator) -> dict[str, Any]:
    """Noise-free ``gym.make`` kwargs drawn across the accepted range (all certified).

    ``n_links`` 2 to 8; end-effector or (a third of the time) whole-arm collision with
    1 to 8 cover points per link; link lengths 1 m or drawn as in
    :func:`draw_certified_kwargs`; 1 to 4 obstacles; ``dt`` in ``[0.01, 1]`` s and
    ``max_joint_speed`` log-uniform in ``[0.05, 20]`` rad/s (a step of up to 20 rad).
    Configurations whose layouts the sampler cannot draw are drawn again.
    """
    while True:
        n = int(rng.integers(2, 9))
        kwargs: dict[str, Any] = {"n_links": n}
        if rng.random() < 0.5:
            scale = float(rng.uniform(0.5, 2.0))
            kwargs["link_lengths"] = tuple(
                round(scale * float(v), 2) for v in rng.uniform(0.5, 1.0, n)
            )
        if rng.random() < 1 / 3:
            kwargs["collision"] = "links"
            kwargs["points_per_link"] = int(rng.integers(1, 9))
        kwargs["n_obstacles"] = int(rng.integers(1, 5))
        kwargs["dt"] = round(float(rng.uniform(0.01, 1.0)), 4)
        kwargs["max_joint_speed"] = round(float(math.exp(rng.uniform(math.log(0.05), 3.0))), 4)
        try:
            env = make(**kwargs)
            env.reset(seed=int(rng.integers(2**31)))
        except ConfigurationError:
            continue
        if not env.uncertified:
            return kwargs


def region_edges(make: Callable[..., Any]) -> list[dict[str, Any]]:
    """``gym.make`` kwargs at the edges and corners of the certified region (the hard cases).

    ``make`` is the env class. Each at the largest certified ``max_joint_speed * dt`` for
    its other parameters (``0.98`` of the computed limit; ``dt`` fixed, the speed set): the
    default arm; the largest noise ratio (``0.2``) with 1 and 3 obstacles; 2 links with 3
    obstacles; a short-forearm 2-link arm with the largest noise and no clearance (at
    ``MAX_STEP_ANGLE``); a 3-link arm with a short upper arm, 2 obstacles and
    adversarial noise (ratio 0.1); a 2-link arm with a long forearm, 2 obstacles,
    extreme noise and ``dt = 0.2``; the fixed layout straddling the singular radius
    1 m of the default arm; and the fixed Figure 9.8 layout with
    ``joint_speed_noise = 0.1`` at the default speed (its radial test passes by 1%);
    and noise-free corners the stop argument certifies (8 links; whole-arm collision
    with 8 links, with 6 links and 2 obstacles, and with one cover point per link at
    ``dt = 1``; a 20 rad step; the layout straddling the singular radius at the
    default speed). Computed on the first
    call (about 2 s), then cached.
    """
    global _EDGES
    if _EDGES is None:
        _EDGES = _compute_edges(make)
    return [dict(e) for e in _EDGES]


def _compute_edges(make: Callable[..., Any]) -> list[dict[str, Any]]:
    bases: list[tuple[dict[str, Any], float]] = [  # (kwargs, noise ratio)
        ({}, 0.0),
        ({}, MAX_NOISE_RATIO),
        ({"n_obstacles": 3}, MAX_NOISE_RATIO),
        ({"n_links": 2, "n_obstacles": 3}, 0.0),
        ({"n_links": 2, "link_lengths": (1.0, 0.5), "clearance": 0.0}, MAX_NOISE_RATIO),
        (
            {"link_lengths": (0.8, 1.0, 1.0), "n_obstacles": 2, "noise_mode": "adversarial"},
            0.1,
        ),
        (
            {"n_links": 2, "link_lengths": (0.6, 1.0), "n_obstacles": 2, "dt": 0.2}
            | {"noise_mode": "extreme"},
            MAX_NOISE_RATIO,
        ),
        ({"target": (1.0, -1.5), "obstacles": [(0.0, -1.0, 0.2)]}, 0.0),
    ]
    still = [  # noise-free: certified by the stop argument whatever the step
        {"n_links": 8},
        {"n_links": 8, "collision": "links"},
        {"n_links": 6, "collision": "links", "n_obstacles": 2},
        {"n_links": 4, "collision": "links", "points_per_link": 1, "dt": 1.0},
        {"n_links": 2, "max_joint_speed": 20.0, "dt": 1.0, "n_obstacles": 3},
        {"target": (-1.2, 1.5), "obstacles": [(0.3, 1.65, 0.3)]},
    ]
    edges = []
    for base, rho in bases:
        dt = float(base.get("dt", 0.05))
        probe = _slow_probe(make, base, rho, dt)
        if probe.obstacles is None:
            limit = sampling_step_limit(probe)
        else:
            limit = layout_step_limit(probe.design, np.asarray(probe.obstacles))
        if limit <= 0:  # pragma: no cover - a bug in the list above
            raise RuntimeError(f"no certified max_joint_speed * dt for the edge {base}")
        sigma = 0.98 * limit
        for _ in range(20):  # the limit is computed on a grid: step down until certified
            speed = sigma / dt
            kwargs = {**base, "max_joint_speed": speed}
            if rho:
                kwargs["joint_speed_noise"] = rho * speed
            try:
                if not make(**kwargs)._uncertified:
                    break
            except ConfigurationError:
                pass
            sigma *= 0.98
        edges.append(kwargs)
    edges.extend(still)
    edges.append({"target": (-1.2, 1.5), "obstacles": [(0.3, 1.65, 0.3)], "joint_speed_noise": 0.1})
    return edges


# ---------------------------------------------------------------------- the region map
#: the fixed obstacle of the noise x obstacle-size slice: its centre 2 m from the base,
#: between the default arm's singular radii 1 and 3 m and clear of the start pose
MAP_OBSTACLE_CENTRE = (-1.2, 1.6)


def map_grid() -> RegionGrid:
    """The grid ``python -m eval.region_map`` maps ArmReach's certified region on.

    Two sweeps: from the defaults (noise-free: certified by the stop argument) and with
    ``joint_speed_noise=0.05`` rad/s (0.1 of the default speed: the noisy certificate's
    conditions apply); ``n_links`` 2-8, both collision models, ``max_joint_speed``,
    ``dt`` up to its end 1 s, ``joint_speed_noise`` to 0.2 of the speed and beyond,
    ``n_obstacles`` over its range 1-8 and ``clearance`` up to the reach. Two slices:
    ``dt`` x ``max_joint_speed`` at the noise ratio 0.1, and ``joint_speed_noise`` x the
    radius of one fixed obstacle (:data:`MAP_OBSTACLE_CENTRE`). Every point runs the
    adversarial noise (``noise_mode`` does not enter the certificate, which covers the
    worst case).
    """
    base = {"noise_mode": "adversarial"}
    shared = {
        "n_links": list(range(2, 9)),
        "collision": ["end_effector", "links"],
        "max_joint_speed": [0.05, 0.25, 0.5, 1.0, 2.0, 5.0, 20.0],
        "dt": [0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0],
    }
    layouts = {"n_obstacles": list(range(1, 9)), "clearance": [0.0, 0.05, 0.1, 0.25, 0.5, 1.0, 3.0]}
    noise = {"joint_speed_noise": [0.0, 0.025, 0.05, 0.1, 0.15, 0.25, 0.5, 1.0]}
    noisy = {**base, "joint_speed_noise": 0.05}
    cx, cy = MAP_OBSTACLE_CENTRE
    return RegionGrid(
        sweeps=(
            sweep("from the defaults", {**shared, **noise, **layouts}, base=base),
            sweep("with joint_speed_noise=0.05 rad/s", {**shared, **layouts}, base=noisy),
        ),
        slices=(
            grid_slice(
                "ArmReach_dt_speed",
                "dt x max_joint_speed, joint_speed_noise = 0.1 max_joint_speed",
                ("dt", [0.01, 0.025, 0.05, 0.1, 0.2, 0.5, 1.0]),
                ("max_joint_speed", [0.1, 0.25, 0.5, 1.0, 2.0, 4.0]),
                base=base,
                kwargs_of={
                    "max_joint_speed": lambda v: {"max_joint_speed": v, "joint_speed_noise": v / 10}
                },
            ),
            grid_slice(
                "ArmReach_noise_obstacle",
                f"joint_speed_noise x radius of one obstacle at ({cx:g}, {cy:g}) m",
                ("joint_speed_noise", [0.0, 0.025, 0.05, 0.075, 0.1, 0.125, 0.15, 0.25]),
                ("obstacle radius", [0.05, 0.1, 0.2, 0.4, 0.6, 0.8, 0.9]),
                base=base,
                kwargs_of={"obstacle radius": lambda r: {"obstacles": [(cx, cy, r)]}},
            ),
        ),
        episode_seconds=3.0,
        note='Every point runs `noise_mode="adversarial"` (the noise pushes the end effector '
        "toward the nearest obstacle; the certificate covers that worst case, so the mode does "
        "not change a verdict).",
    )
