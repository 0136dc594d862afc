"""A coverage route as files: GeoJSON (one LineString per leg), CSV (one row per point) and nav2's
``FollowWaypoints`` goal (ROS 2 message YAML), in the route graph's frame."""

from __future__ import annotations

import math

import numpy as np

from .model import CoveragePlan

__all__ = ["QUANTUM", "coverage_feature_collection", "coverage_csv", "nav2_waypoints"]

#: coordinates are written as multiples of this (metres): exact float32 values below 2 ** 14 m
QUANTUM = 2.0 ** -10


def _q(v, offset) -> float:
    """A coordinate minus the frame offset, rounded to a multiple of QUANTUM (exact in float32 for |v| < 16384)."""
    return float(np.round((float(v) - offset) / QUANTUM) * QUANTUM)


def coverage_feature_collection(plan: CoveragePlan, *, frame: str, offset=(0.0, 0.0), name: str = "cover") -> dict:
    """The route as GeoJSON: one ``LineString`` per leg (``properties``: ``leg`` index, ``kind``, ``length_m``,
    ``parcel``/``corridor`` for corridor legs, ``sharp`` for transfers), in ``frame`` (the map frame minus
    ``offset``, as :func:`vinemap.routes.route_feature_collection` writes the route graph); coordinates are
    multiples of 2^-10 m, so float32 holds them exactly.  ``vinemap`` beside the features holds the frame, its
    origin and the report (:meth:`CoveragePlan.to_dict`)."""
    ox, oy = float(offset[0]), float(offset[1])
    feats = []
    for k, leg in enumerate(plan.legs):
        props = {"leg": k, "kind": leg.kind, "length_m": round(leg.length_m, 3)}
        if leg.kind == "corridor":
            props.update(parcel=leg.parcel, corridor=leg.corridor)
        if leg.kind == "transfer":
            props["sharp"] = bool(leg.sharp)
        coords = [[_q(x, ox), _q(y, oy)] for x, y in leg.xy]
        feats.append({"type": "Feature", "properties": props,
                      "geometry": {"type": "LineString", "coordinates": coords if len(coords) > 1 else coords * 2}})
    return {"type": "FeatureCollection", "name": name,
            "vinemap": {"kind": "coverage", "frame": frame, "frame_origin": [ox, oy], "report": plan.to_dict()},
            "features": feats}


def coverage_csv(plan: CoveragePlan, *, offset=(0.0, 0.0)) -> bytes:
    """The route as CSV: ``x,y,heading,leg,kind,reverse`` per point (metres in the frame of ``offset``, heading
    in radians counter-clockwise from +x, the leg's index and kind, 1 where the robot reverses)."""
    ox, oy = float(offset[0]), float(offset[1])
    lines = ["x,y,heading,leg,kind,reverse"]
    for k, leg in enumerate(plan.legs):
        for (x, y), h, r in zip(leg.xy, leg.heading, leg.reverse):
            lines.append(f"{_q(x, ox):.4f},{_q(y, oy):.4f},{float(h):.5f},{k},{leg.kind},{int(bool(r))}")
    return ("\n".join(lines) + "\n").encode("ascii")


def nav2_waypoints(plan: CoveragePlan, *, frame: str, offset=(0.0, 0.0), spacing: float = 5.0) -> str:
    """The route as the goal of nav2's ``FollowWaypoints`` action, in ROS 2 message YAML.

    ``poses``: a list of ``geometry_msgs/PoseStamped`` (``header.frame_id`` = ``frame``; ``pose.position``
    x, y, z = 0; ``pose.orientation`` the quaternion of the heading about z: x = y = 0, z = sin(h / 2),
    w = cos(h / 2)): every leg's end points and points every ``spacing`` metres along it (every metre on turns,
    which bend).  ``ros2 action send_goal /follow_waypoints nav2_msgs/action/FollowWaypoints "$(cat FILE)"``
    sends it as it is."""
    ox, oy = float(offset[0]), float(offset[1])
    poses = []
    for leg in plan.legs:
        step = 1.0 if leg.kind == "turn" else spacing
        s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(leg.xy, axis=0).T))])
        marks, nxt = [], 0.0
        for i, v in enumerate(s):
            if v >= nxt or i == len(s) - 1:
                marks.append(i)
                nxt = v + step
        for i in marks:
            x, y, h = _q(leg.xy[i, 0], ox), _q(leg.xy[i, 1], oy), float(leg.heading[i])
            if poses and abs(poses[-1][0] - x) < 1e-6 and abs(poses[-1][1] - y) < 1e-6:
                continue
            poses.append((x, y, h))
    out = ["# nav2_msgs/action/FollowWaypoints goal written by vinemap cover", "poses:"]
    for x, y, h in poses:
        out += [f"- header: {{frame_id: {frame}}}",
                "  pose:",
                f"    position: {{x: {x!r}, y: {y!r}, z: 0.0}}",
                f"    orientation: {{x: 0.0, y: 0.0, z: {math.sin(h / 2):.9f}, w: {math.cos(h / 2):.9f}}}"]
    return "\n".join(out) + "\n"
