"""Antenna alignment: the servo angle that points a robot's directional antenna at a peer.

Frames: world x/y in metres, headings in degrees counter-clockwise from world +x. On the robot,
+x is forward and +y left; the antenna's servo axis sits at the mount offset (x_m, y_m) and the
beam at servo angle 0° points along the mount yaw (robot +x when yaw_deg = 0). Positive servo
angles turn the beam counter-clockwise seen from above (as in the servo calibration tables).
The beam's phase centre is taken on the servo axis, so turning the servo does not move it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from daq.errors import ConfigError
from daq.geometry import PoseM, wrap_deg

MAX_ITERATIONS = 50


class AlignmentError(ConfigError, ValueError):
    """The geometry has no answer (peer on the antenna, or an impossible servo travel)."""


@dataclass(frozen=True)
class AntennaMount:
    """Where the servo axis sits on the robot (m, robot frame) and where 0° points (deg)."""

    x_m: float = 0.0
    y_m: float = 0.0
    yaw_deg: float = 0.0


@dataclass(frozen=True)
class Alignment:
    """Result of aligning one antenna at a peer point."""

    servo_angle_deg: float  # servo angle at the (possibly turned) heading, inside the travel
    heading_change_deg: float  # robot turn in place needed first (0 when already in travel)
    heading_deg: float  # robot heading after the turn
    bearing_deg: float  # world bearing from the antenna to the peer
    distance_m: float  # antenna to peer

    @property
    def needs_turn(self) -> bool:
        return self.heading_change_deg != 0.0




def antenna_position(pose: PoseM, mount: AntennaMount) -> tuple[float, float]:
    """World position (m) of the servo axis."""
    h = math.radians(pose.heading_deg)
    return (pose.x_m + mount.x_m * math.cos(h) - mount.y_m * math.sin(h),
            pose.y_m + mount.x_m * math.sin(h) + mount.y_m * math.cos(h))


def beam_direction_deg(pose: PoseM, mount: AntennaMount, servo_angle_deg: float) -> float:
    """World direction (deg) of the beam at a servo angle."""
    return wrap_deg(pose.heading_deg + mount.yaw_deg + servo_angle_deg)


def _servo_angle_for(pose: PoseM, mount: AntennaMount, peer_xy: tuple[float, float]
                     ) -> tuple[float, float, float]:
    ax, ay = antenna_position(pose, mount)
    dx, dy = peer_xy[0] - ax, peer_xy[1] - ay
    distance = math.hypot(dx, dy)
    if distance < 1e-9:
        raise AlignmentError(f"peer {peer_xy} is on the antenna itself: no direction to point")
    bearing = math.degrees(math.atan2(dy, dx))
    return wrap_deg(bearing - pose.heading_deg - mount.yaw_deg), bearing, distance


def align(
    pose: PoseM,
    mount: AntennaMount,
    peer_xy: tuple[float, float],
    travel_deg: tuple[float, float] = (-60.0, 60.0),
    *,
    margin_deg: float = 5.0,
) -> Alignment:
    """Servo angle pointing the beam at `peer_xy`; outside `travel_deg`, the turn that fixes it.

    The turn is the smallest that brings the angle `margin_deg` inside the nearer travel end
    (turning in place moves an off-centre antenna, which the iteration accounts for).
    """
    lo, hi = travel_deg
    if not hi > lo:
        raise AlignmentError(f"servo travel {travel_deg} must be (min_deg, max_deg) with max > min")
    margin = min(max(margin_deg, 0.0), (hi - lo) / 2)
    angle, bearing, distance = _servo_angle_for(pose, mount, peer_xy)
    if lo <= angle <= hi:
        return Alignment(angle, 0.0, pose.heading_deg, bearing, distance)
    heading = pose.heading_deg
    for _ in range(MAX_ITERATIONS):
        target = min(max(angle, lo + margin), hi - margin)
        heading = heading + (angle - target)
        turned = PoseM(pose.x_m, pose.y_m, heading)
        angle, bearing, distance = _servo_angle_for(turned, mount, peer_xy)
        if lo <= angle <= hi:
            change = wrap_deg(heading - pose.heading_deg)
            return Alignment(angle, change, wrap_deg(pose.heading_deg + change), bearing, distance)
    raise AlignmentError(
        f"no heading brings the peer {peer_xy} inside the servo travel {travel_deg}: it is too "
        f"close to an off-centre antenna")


def align_pair(
    pose_a: PoseM, mount_a: AntennaMount, pose_b: PoseM, mount_b: AntennaMount,
    travel_a_deg: tuple[float, float] = (-60.0, 60.0),
    travel_b_deg: tuple[float, float] = (-60.0, 60.0),
    *, margin_deg: float = 5.0, tolerance_m: float = 1e-9,
) -> tuple[Alignment, Alignment]:
    """Align two antennas at each other; a turn of one robot moves its antenna, so iterate."""
    a, b = pose_a, pose_b
    for _ in range(MAX_ITERATIONS):
        al_a = align(a, mount_a, antenna_position(b, mount_b), travel_a_deg, margin_deg=margin_deg)
        a_new = PoseM(a.x_m, a.y_m, al_a.heading_deg)
        al_b = align(b, mount_b, antenna_position(a_new, mount_a), travel_b_deg,
                     margin_deg=margin_deg)
        b_new = PoseM(b.x_m, b.y_m, al_b.heading_deg)
        moved = max(math.dist(antenna_position(a, mount_a), antenna_position(a_new, mount_a)),
                    math.dist(antenna_position(b, mount_b), antenna_position(b_new, mount_b)))
        a, b = a_new, b_new
        if moved <= tolerance_m:
            final_a = align(a, mount_a, antenna_position(b, mount_b), travel_a_deg,
                            margin_deg=margin_deg)
            final_b = align(b, mount_b, antenna_position(a, mount_a), travel_b_deg,
                            margin_deg=margin_deg)
            change_a = wrap_deg(a.heading_deg - pose_a.heading_deg)
            change_b = wrap_deg(b.heading_deg - pose_b.heading_deg)
            return (Alignment(final_a.servo_angle_deg, change_a, a.heading_deg, final_a.bearing_deg,
                              final_a.distance_m),
                    Alignment(final_b.servo_angle_deg, change_b, b.heading_deg, final_b.bearing_deg,
                              final_b.distance_m))
    raise AlignmentError("pair alignment did not converge: robots too close for their mounts")
