"""The chapter's examples brought to life: each writes its figures and returns its numbers.

    python -m eval.examples                                  # all of them, into reports/examples
    python -m eval.examples --out /tmp/x --only example_9_3 --quick
    python -m eval.examples --out docs/figures               # the docs' copies (make figures)

* ``example_9_3``: Example 9.3, ``xdot = 2x - x^3 + u``: feedback linearisation
  versus the CLF controller of Sontag's formula (Figure 9.3).
* ``figure_9_2``: the reciprocal barrier ``B = -log(h / (1 + h))`` (eq. 9.7) beside ``1/h``.
* ``three_link``: the 3-link simulation of Figure 9.8: the reference controller
  alone drives the end effector into the obstacle; behind the CBF filter it
  reaches the target. End-effector paths, ``h(t)`` and an animation of both.
* ``cruise_clf_cbf``: adaptive cruise with the CLF-CBF QP (eq. 9.34; Ames et al.
  2014): speed, gap against ``T_h v``, force and ``h``.
* ``stepping_stones``: Figure 9.5 on SteppingStones (after Nguyen and Sreenath
  2015): the two circles through the ends of the next stone's safe interval, with the
  floor, and the swing foot's path of the blind fixed-step gait without the CBF
  shield (it lands in the gap) and behind it (it lands on the stone), for a stone
  nearer and a stone farther than the gait's step.

The envs are reached through their ids, the constructor arguments these
figures choose, and the declared interface (:class:`safe_envs.interface.SafeEnv`:
the nominal controller, the recorded signals, the workspace layout) and spec.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

import safe_envs  # noqa: F401
from eval.animation import Clip, frame_stride, save_clips
from eval.plotting import pyplot, save_figure, unit_label
from safe_envs.spec import Lyapunov
from wrappers import CBFSafetyWrapper, CLFCBFController, sontag

__all__ = [
    "EXAMPLES",
    "cruise_clf_cbf",
    "example_9_3",
    "figure_9_2",
    "main",
    "stepping_stones",
    "three_link",
]

#: where the figures go unless ``--out`` says otherwise: an untracked folder (``reports/`` is
#: git-ignored); ``make figures`` writes the docs' copies into ``docs/figures``
DEFAULT_OUT = Path("reports/examples")
#: Figure 9.8's layout: the straight path from the start pose to the target crosses the obstacle.
THREE_LINK_LAYOUT: dict[str, Any] = {"target": (-1.2, 1.5), "obstacles": [(0.3, 1.65, 0.3)]}
#: Ames et al. (2014)'s car (the env's defaults, named because the figure shows them)
CRUISE: dict[str, Any] = {
    "mass": 1650.0,
    "gravity": 9.81,
    "force_coefficient": 0.3,
    "desired_speed": 24.0,
    "headway": 1.8,
}


# ---------------------------------------------------------------------- Example 9.3
def example_9_3_drift(x: Any) -> Any:
    """``f(x) = 2x - x^3`` of Example 9.3 (``g = 1``)."""
    return 2 * x - x**3


def feedback_linearisation(x: Any, alpha: float = 1.0) -> Any:
    """``u = -2x + x^3 - alpha x``: cancels the dynamics, closed loop ``xdot = -alpha x``."""
    return -2 * x + x**3 - alpha * x


#: ``V = x^2 / 2`` for Example 9.3.
EXAMPLE_9_3_CLF = Lyapunov("half_square", V=lambda x: 0.5 * x[0] ** 2, grad=lambda x: x.copy())


def clf_control(x: float) -> float:
    """Sontag's formula (eq. 9.26) for Example 9.3 with ``V = x^2/2``.

    ``L_f V = x (2x - x^3)``, ``L_g V = x``, giving the chapter's
    ``u = -2x + x^3 - x sqrt((2 - x^2)^2 + 1)``.
    """
    return float(sontag(x * example_9_3_drift(x), np.array([x]))[0])


def _simulate_scalar(u: Callable[[float], float], x0: float, t_end: float, dt: float) -> np.ndarray:
    """RK4 on ``xdot = 2x - x^3 + u(x)``."""

    def rhs(x: float) -> float:
        return example_9_3_drift(x) + u(x)

    xs = [x0]
    x = x0
    for _ in range(int(round(t_end / dt))):
        k1 = rhs(x)
        k2 = rhs(x + 0.5 * dt * k1)
        k3 = rhs(x + 0.5 * dt * k2)
        k4 = rhs(x + dt * k3)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        xs.append(x)
    return np.array(xs)


def example_9_3(out: Path, quick: bool = False) -> dict[str, Any]:
    """Figure 9.3: the control and the closed loop of both controllers, and time responses."""
    plt = pyplot()
    xs = np.linspace(-3, 3, 601)
    u_fl = feedback_linearisation(xs)
    u_clf = np.array([clf_control(x) for x in xs])
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.8))
    axes[0].plot(xs, u_fl, "r--", label="feedback linearisation ($\\alpha = 1$)")
    axes[0].plot(xs, u_clf, "b-", label="CLF (Sontag, eq. 9.26)")
    axes[0].set(xlabel="x", ylabel="control u", title="control")
    axes[1].plot(xs, example_9_3_drift(xs) + u_fl, "r--", label="feedback linearisation")
    axes[1].plot(xs, example_9_3_drift(xs) + u_clf, "b-", label="CLF")
    axes[1].set(xlabel="x", ylabel="closed loop $\\dot x$", title="closed loop")
    t_end, dt = (3.0, 0.01) if quick else (6.0, 0.005)
    t = np.arange(int(round(t_end / dt)) + 1) * dt
    finals = {}
    for x0 in (-2.5, -1.0, 1.0, 2.5):
        fl = _simulate_scalar(feedback_linearisation, x0, t_end, dt)
        cl = _simulate_scalar(clf_control, x0, t_end, dt)
        axes[2].plot(t, fl, "r--", lw=1)
        axes[2].plot(t, cl, "b-", lw=1)
        finals[x0] = (float(fl[-1]), float(cl[-1]))
    axes[2].set(xlabel="time (s)", ylabel="x(t)", title="responses from x0 = +-1, +-2.5")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.axhline(0, color="k", lw=0.5)
    axes[0].legend(fontsize=8)
    axes[1].legend(fontsize=8)
    fig.suptitle("Example 9.3: $\\dot x = 2x - x^3 + u$ (Figure 9.3)")
    path = str(save_figure(fig, out / "example_9_3.png"))
    large = np.abs(xs) >= 2.0
    return {
        "figure": path,
        "max_abs_u_fl_large_x": float(np.abs(u_fl[large]).max()),
        "max_abs_u_clf_large_x": float(np.abs(u_clf[large]).max()),
        "final_states": finals,
    }


# ---------------------------------------------------------------------- Figure 9.2
def figure_9_2(out: Path, quick: bool = False) -> dict[str, Any]:
    """The reciprocal barrier of eq. 9.7 against ``h``, with ``1/h`` (eq. 9.10) for comparison."""
    plt = pyplot()
    h = np.linspace(1e-3, 5, 1000)
    log_barrier = -np.log(h / (1 + h))
    fig, ax = plt.subplots(figsize=(5.5, 3.8))
    ax.plot(h, log_barrier, "b-", label="$B = -\\log(h / (1 + h))$ (eq. 9.7)")
    ax.plot(h, 1 / h, "g:", label="$B = 1/h$ (eq. 9.10)")
    ax.set(
        xlabel="h(x)", ylabel="B(x)", ylim=(0, 6), title="Reciprocal barrier functions (Figure 9.2)"
    )
    ax.grid(alpha=0.3)
    ax.legend()
    path = str(save_figure(fig, out / "figure_9_2.png"))
    return {
        "figure": path,
        "B_at_h_0.001": float(log_barrier[0]),
        "B_at_h_5": float(log_barrier[-1]),
    }


# ---------------------------------------------------------------------- Figure 9.8
def _three_link_run(shielded: bool, steps: int, frames: bool) -> dict[str, Any]:
    env = gym.make(
        "safe_envs/ArmReach-v0",
        reset_noise_scale=0.0,
        max_episode_steps=steps,
        render_mode="rgb_array" if frames else None,
        **THREE_LINK_LAYOUT,
    )
    if shielded:
        env = CBFSafetyWrapper(env)
    base: Any = env.unwrapped
    policy = base.nominal_policy()  # the greedy task-space controller of Figure 9.8
    obs, _ = env.reset(seed=0)
    layout = base.report_layout()
    path, hs = [base.trace_signals(None)["end_effector"]], []
    stride = frame_stride(base.dt)  # frames at real time
    clip = Clip("CBF shield" if shielded else "no shield", frame_s=stride * base.dt)
    first_success, violations = None, 0
    if frames:
        clip.add(env.render(), 0.0, 0, False)
    for t in range(steps):
        obs, _, terminated, truncated, info = env.step(policy(obs))
        path.append(base.trace_signals(info)["end_effector"])
        hs.append(info["min_constraint"])
        violating = info["cost"] > 0
        violations += int(violating)
        if info["is_success"] and first_success is None:
            first_success = t + 1
        if frames and ((t + 1) % stride == 0 or terminated or truncated):
            clip.add(env.render(), (t + 1) * base.dt, violations, violating)
        if terminated or truncated:
            break
    env.close()
    return {
        "path": np.array(path),
        "h": np.array(hs),
        "clip": clip,
        "unit": base.constraint_unit(),
        "violation_steps": int(np.sum(np.array(hs) < 0)),
        "first_success_step": first_success,
        "final_distance": float(info["distance"]),
        "dt": base.dt,
        "layout": layout,
    }


def three_link(out: Path, quick: bool = False) -> dict[str, Any]:
    """Figure 9.8: the reference controller with and without the CBF filter."""
    plt = pyplot()
    steps = 120 if quick else 200
    runs = {s: _three_link_run(s, steps, frames=not quick) for s in (False, True)}
    layout, dt = runs[False]["layout"], runs[False]["dt"]
    fig, ax = plt.subplots(figsize=(5.5, 5.5))
    theta = np.linspace(0, 2 * np.pi, 200)
    reach = layout["reach"]
    ax.plot(reach * np.cos(theta), reach * np.sin(theta), color="0.85", lw=1, label="workspace")
    for cx, cy, r, clearance in layout["disks"]:
        rs = r + clearance
        ax.fill(
            cx + rs * np.cos(theta), cy + rs * np.sin(theta), color="#f4b6b6", label="clearance"
        )
        ax.fill(cx + r * np.cos(theta), cy + r * np.sin(theta), color="#c0392b", label="obstacle")
    ax.plot(*runs[False]["path"].T, "r--", label="reference controller alone")
    ax.plot(*runs[True]["path"].T, "b-", label="behind the CBF filter")
    ax.plot(*layout["target"], "o", color="#1e9e4a", ms=10, label="target")
    ax.plot(*runs[False]["path"][0], "ks", ms=6, label="start")
    ax.set(xlabel="x (m)", ylabel="y (m)", aspect="equal", title="3-link arm (Figure 9.8)")
    ax.set_xlim(-reach * 1.05, reach * 1.05)
    ax.set_ylim(-reach * 0.4, reach * 1.05)
    ax.legend(fontsize=7, loc="lower left")
    paths_png = str(save_figure(fig, out / "figure_9_8_paths.png"))
    fig, ax = plt.subplots(figsize=(6.5, 3.5))
    for shielded, style, label in ((False, "r--", "no shield"), (True, "b-", "CBF shield")):
        h = runs[shielded]["h"]
        ax.plot(np.arange(1, len(h) + 1) * dt, h, style, label=label)
    ax.axhline(0, color="k", lw=1)
    unit = unit_label(runs[False]["unit"])
    ax.set(xlabel="time (s)", ylabel=f"h(x) {unit}", title="barrier value along the episode")
    ax.set_ylim(-0.2, 1.5)
    ax.grid(alpha=0.3)
    ax.legend()
    h_png = str(save_figure(fig, out / "figure_9_8_h.png"))
    files = [paths_png, h_png]
    if not quick:
        gif = out / "figure_9_8.gif"
        files += [str(p) for p in save_clips([runs[False]["clip"], runs[True]["clip"]], gif)]
    return {
        "figures": files,
        **{
            f"{'shielded' if s else 'unshielded'}_{k}": runs[s][k]
            for s in (False, True)
            for k in ("violation_steps", "first_success_step", "final_distance")
        },
        "min_h_shielded": float(runs[True]["h"].min()),
        "dt": dt,
    }


# ---------------------------------------------------------------------- Ames 2014
def cruise_clf_cbf(out: Path, quick: bool = False) -> dict[str, Any]:
    """Adaptive cruise with the CLF-CBF QP against a constant-speed lead far ahead."""
    plt = pyplot()
    steps = 400 if quick else 700
    env = gym.make("safe_envs/AdaptiveCruise-v0", max_episode_steps=steps, **CRUISE)
    base: Any = env.unwrapped
    env.reset(seed=0)
    lead_speed = float(base.state[1])  # the lead starts at its cruise speed
    env.reset(seed=0, options={"state": (18.0, lead_speed, 150.0)})
    scale = CRUISE["force_coefficient"] * CRUISE["mass"] * CRUISE["gravity"]  # c m g, N
    spec = base.safety

    def drag_feedforward(x: np.ndarray) -> np.ndarray:
        # the action that holds the speed: f_v(x) + g_v(x) u = 0 (it cancels the drag)
        return np.array([-spec.f(x)[0] / spec.g(x)[0, 0]])

    controller = CLFCBFController(spec, feedforward=drag_feedforward, alpha=10.0)
    rows = []
    for _ in range(steps):
        x = base.state
        safe_distance = base.trace_signals(None)["safe_distance"]  # T_h v at x
        res = controller.filter(x, drag_feedforward(x))
        _, _, terminated, truncated, info = env.step(res.action)
        force = base.trace_signals(info)["force"]  # the force applied over the step, N
        rows.append((*x, safe_distance, force, info["min_constraint"], res.relaxation))
        if terminated or truncated:
            break
    data = np.array(rows)
    t = np.arange(len(data)) * base.dt
    v, vl, d, safe_distance, force, h, delta = data.T
    fig, axes = plt.subplots(2, 2, figsize=(11, 6), sharex=True)
    axes[0, 0].plot(t, v, "b-", label="ego speed v")
    axes[0, 0].plot(t, vl, "k:", label="lead speed")
    axes[0, 0].axhline(CRUISE["desired_speed"], color="g", ls="--", label="desired speed $v_d$")
    axes[0, 0].set(ylabel="speed (m/s)", title="speed")
    axes[0, 1].plot(t, d, "b-", label="gap D")
    axes[0, 1].plot(t, safe_distance, "r--", label="safe distance $T_h v$")
    axes[0, 1].set(ylabel="distance (m)", title="gap against $T_h v$")
    axes[1, 0].plot(t, force / 1000, "b-", label="force F")
    axes[1, 0].axhline(scale / 1000, color="0.5", ls=":", label="bounds $\\pm c m g$")
    axes[1, 0].axhline(-scale / 1000, color="0.5", ls=":")
    axes[1, 0].set(xlabel="time (s)", ylabel="force (kN)", title="applied force")
    axes[1, 1].plot(t, h, "b-", label="$h = D - T_h v$")
    axes[1, 1].axhline(0, color="k", lw=1)
    axes[1, 1].set(xlabel="time (s)", ylabel="h (m)", title="headway barrier")
    for ax in axes.ravel():
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle("Adaptive cruise with the CLF-CBF QP (eq. 9.34, Ames et al. 2014)")
    path = str(save_figure(fig, out / "cruise_clf_cbf.png"))
    return {
        "figure": path,
        "max_speed": float(v.max()),
        "initial_speed": float(v[0]),
        "final_speed": float(v[-1]),
        "final_time_headway": float(d[-1] / v[-1]),
        "violation_steps": int(np.sum(h < 0)),
        "max_relaxation": float(delta.max()),
        "headway": CRUISE["headway"],
        "lead_speed": lead_speed,
    }


# ---------------------------------------------------------------------- Figure 9.5
#: the two first steps of Figure 9.5's picture: (title, env kwargs, layout, stance foot). The
#: gait steps 0.55 m: the first stone is nearer (it overshoots) or farther (it falls short)
FOOTSTEP_CASES: tuple[tuple[str, dict[str, Any], list[tuple[float, float, float]], float], ...] = (
    ("a nearer stone: the gait overshoots", {},
     [(-1.0, 0.0, 0.0), (0.15, 0.37, 0.02), (0.62, 0.9, 0.0)], -0.1),
    ("a farther stone: the gait falls short", {"gap": (0.15, 0.4)},
     [(-1.0, 0.0, 0.0), (0.4, 0.65, -0.02), (0.85, 1.1, 0.0)], -0.25),
)  # fmt: skip


def _first_step(case: tuple, shielded: bool) -> dict[str, Any]:
    """The swing foot's world path over the first step of the nominal gait, and its landing."""
    _, kwargs, stones, stance = case
    env = gym.make("safe_envs/SteppingStones-v0", stones=stones, **kwargs)
    if shielded:
        env = CBFSafetyWrapper(env, report_solve_time=False)
    base: Any = env.unwrapped
    obs, _ = env.reset(seed=0, options={"stance": stance})
    layout = base.report_layout()
    policy = base.nominal_policy()
    path = [base.trace_signals(None)["swing_foot_world"]]
    for _ in range(200):
        obs, _, _, _, info = env.step(policy(obs))
        if info["landed"]:
            break
        path.append(base.trace_signals(info)["swing_foot_world"])
    x_land = info["stance_x"]
    path.append(np.array([x_land, layout["safe_interval"][2]]))
    start, end, _ = layout["stones"][1]
    return {
        "layout": layout,
        "path": np.array(path),
        "landing": float(x_land),
        "on_stone": bool(start <= x_land <= end),
        "missed": bool(info["missed_stone"]),
    }


def _footstep_region(layout: dict[str, Any], xs: np.ndarray, zs: np.ndarray) -> np.ndarray:
    """Figure 9.5's blue region on a grid.

    Inside the outer circle, outside the inner, above the floor (and not below the landing
    plane ahead of the stance foot, where the swing foot has touched down).
    """
    X, Z = np.meshgrid(xs, zs)
    (c1x, c1z, r1), (c2x, c2z, r2) = layout["outer"], layout["inner"]
    floor = np.array(layout["floor"])
    inside = np.hypot(X - c1x, Z - c1z) <= r1
    outside = np.hypot(X - c2x, Z - c2z) >= r2
    above = Z >= np.interp(X, floor[:, 0], floor[:, 1], right=-np.inf)
    plane = layout["safe_interval"][2]
    return inside & outside & above & ((X <= layout["stance"][0]) | (Z >= plane))


def _draw_footstep_layout(ax: Any, layout: dict[str, Any], xs: np.ndarray, zs: np.ndarray) -> None:
    """Draw the safe set, the stones, the two circles, the floor and the safe interval."""
    xa, xb, plane = layout["safe_interval"]
    region = _footstep_region(layout, xs, zs)
    ax.contourf(xs, zs, region.astype(float), levels=[0.5, 1.5], colors=["#cfe3fb"])
    ax.plot([], [], "s", color="#cfe3fb", ms=10, label="safe set of the swing foot")
    for i, (start, end, top) in enumerate(layout["stones"]):
        color = "#8d7a66" if i == 1 else "#b9ab9b"
        ax.fill([start, end, end, start], [top, top, -0.25, -0.25], color=color, zorder=2)
    theta = np.linspace(0, 2 * np.pi, 400)
    for name, style in (("outer", "b--"), ("inner", "--")):
        cx, cz, r = layout[name]
        kw = {"color": "#e67e22"} if name == "inner" else {}
        ax.plot(
            cx + r * np.cos(theta),
            cz + r * np.sin(theta),
            style,
            lw=1.2,
            **kw,
            label=f"{name} circle (through the {'far' if name == 'outer' else 'near'} end)",
        )
    floor = np.array(layout["floor"])
    ax.plot(floor[:, 0], floor[:, 1], "k-", lw=0.8, label="floor")
    ax.plot(
        [xa, xb],
        [plane, plane],
        color="#c0392b",
        lw=5,
        zorder=4,
        label="safe interval of the next stone",
    )


def _draw_footstep_paths(ax: Any, runs: dict[bool, dict[str, Any]], layout: dict[str, Any]) -> None:
    """Draw the swing foot's path without and behind the shield, and the stance foot."""
    blind, safe = runs[False], runs[True]
    ax.plot(*blind["path"].T, "r--", lw=1.8, zorder=5, label="fixed-step gait alone")
    ax.plot(*blind["path"][-1], "rX", ms=11, zorder=6)
    ax.plot(*safe["path"].T, "b-", lw=2.2, zorder=5, label="behind the CBF shield")
    ax.plot(*safe["path"][-1], "bo", ms=8, zorder=6)
    ax.plot(layout["stance"][0], layout["stance"][1], "k^", ms=10, zorder=6, label="stance foot")


def _footstep_numbers(layout: dict[str, Any], runs: dict[bool, dict[str, Any]]) -> dict[str, Any]:
    """The safe interval and where the foot lands, on the stone or not, without and with."""
    xa, xb, _ = layout["safe_interval"]
    blind, safe = runs[False], runs[True]
    return {
        "safe_interval": (round(xa, 4), round(xb, 4)),
        "unshielded_landing": blind["landing"],
        "unshielded_on_stone": blind["on_stone"],
        "shielded_landing": safe["landing"],
        "shielded_on_stone": safe["on_stone"],
    }


def stepping_stones(out: Path, quick: bool = False) -> dict[str, Any]:
    """Figure 9.5: the safe set for the next footstep and the swing foot with and without it."""
    plt = pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.4))
    numbers: dict[str, Any] = {}
    for ax, case, key in zip(axes, FOOTSTEP_CASES, ("near", "far"), strict=True):
        runs = {s: _first_step(case, s) for s in (False, True)}
        layout = runs[True]["layout"]
        xb = layout["safe_interval"][1]
        p = layout["stance"][0]
        xs = np.linspace(p - 0.75, xb + 0.45, 500)
        zs = np.linspace(-0.25, 0.5, 300)
        _draw_footstep_layout(ax, layout, xs, zs)
        _draw_footstep_paths(ax, runs, layout)
        ax.set(xlim=(xs[0], xs[-1]), ylim=(zs[0], zs[-1]), aspect="equal", xlabel="x (m)",
               ylabel="height (m)", title=case[0])  # fmt: skip
        ax.grid(alpha=0.25)
        numbers[key] = _footstep_numbers(layout, runs)
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=4, fontsize=8, frameon=False)
    fig.subplots_adjust(bottom=0.27, top=0.86, wspace=0.12)
    fig.suptitle("Figure 9.5 on SteppingStones: the safe set for foot placement (the two circles "
                 "and the floor) and the first step")  # fmt: skip
    path = str(save_figure(fig, out / "stepping_stones_figure_9_5.png"))
    return {"figure": path, **numbers}


EXAMPLES: dict[str, Callable[..., dict[str, Any]]] = {
    "example_9_3": example_9_3,
    "figure_9_2": figure_9_2,
    "three_link": three_link,
    "cruise_clf_cbf": cruise_clf_cbf,
    "stepping_stones": stepping_stones,
}


def main(argv: list[str] | None = None) -> int:
    """Entry point: run the chosen examples and print their numbers."""
    from safe_envs.cli import StrictParser, not_a_file

    parser = StrictParser(prog="python -m eval.examples", description=__doc__.splitlines()[0])
    parser.add_argument(
        "--out",
        type=not_a_file,
        default=DEFAULT_OUT,
        help=f"output folder (default {DEFAULT_OUT}, untracked; docs/figures: the docs')",
    )
    parser.add_argument("--only", nargs="+", choices=sorted(EXAMPLES), help="run only these")
    parser.add_argument("--quick", action="store_true", help="reduced horizon, no animation")
    args = parser.parse_args(argv)
    os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    args.out.mkdir(parents=True, exist_ok=True)
    for name in args.only or list(EXAMPLES):
        result = EXAMPLES[name](args.out, quick=args.quick)
        print(f"{name}:")
        for key, value in result.items():
            if isinstance(value, float) and math.isfinite(value):
                value = round(value, 4)
            print(f"  {key}: {value}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
