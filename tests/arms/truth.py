"""The arms' constraints from the true state, computed here and not by the package.

A campaign counts violations twice: by the spec's own ``is_safe`` and by this
module's plain geometry (joint positions from cumulative angles, the distance of
a point or a segment to each disk), so a mistake in the package's kinematics or
barriers cannot hide a collision. ``TOL`` absorbs rounding only (one nanometre,
one nano-radian).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

TOL = 1e-9


def joint_points(q: np.ndarray, lengths: tuple[float, ...]) -> list[tuple[float, float]]:
    """The base, every joint and the tip of a planar arm at absolute angles ``cumsum(q)``."""
    points = [(0.0, 0.0)]
    theta = x = y = 0.0
    for angle, length in zip(q.tolist(), lengths, strict=True):
        theta += angle
        x += length * math.cos(theta)
        y += length * math.sin(theta)
        points.append((x, y))
    return points


def segment_distance(
    a: tuple[float, float], b: tuple[float, float], c: tuple[float, float]
) -> float:
    """The distance from point ``c`` to the segment ``a b``."""
    ax, ay = a
    dx, dy = b[0] - ax, b[1] - ay
    span = dx * dx + dy * dy
    t = 0.0 if span == 0.0 else min(1.0, max(0.0, ((c[0] - ax) * dx + (c[1] - ay) * dy) / span))
    return math.hypot(c[0] - (ax + t * dx), c[1] - (ay + t * dy))


def violated(base: Any) -> list[str]:
    """Which constraints the arm ``base`` (ArmReach or TorqueArmReach) violates now."""
    n = base.n_links
    x = np.asarray(base.state, dtype=np.float64)
    q = x[:n]
    points = joint_points(q, tuple(base.link_lengths))
    links = getattr(base, "collision", "end_effector") == "links"
    out = []
    for k, (cx, cy, r, delta) in enumerate(base.report_layout()["disks"]):
        need = r + delta
        if links:
            gap = min(segment_distance(points[i], points[i + 1], (cx, cy)) for i in range(n))
        elif hasattr(base, "braking_torque"):  # the torque arm's tip mode: the last link
            gap = segment_distance(points[n - 1], points[n], (cx, cy))
        else:
            gap = math.hypot(points[n][0] - cx, points[n][1] - cy)
        if gap < need - TOL:
            out.append(f"obstacle {k}: clearance {gap - need:.3g} m")
    if x.shape[0] == 2 * n:  # the torque arm: joint speeds and relative joint angles
        speed = np.broadcast_to(np.asarray(base.max_joint_speed, dtype=np.float64), (n,))
        for i in range(n):
            if abs(x[n + i]) > speed[i] + TOL:
                out.append(f"joint {i} speed {x[n + i]:.6g} rad/s beyond {speed[i]:.6g}")
        for i in range(1, n):
            if abs(q[i]) > base.joint_limit + TOL:
                out.append(f"joint {i} angle {q[i]:.6g} rad beyond {base.joint_limit:.6g}")
    return out
