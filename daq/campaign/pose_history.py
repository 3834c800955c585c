"""The run engine's pose history: the robots' tracked poses, and a pose at any time between
polls (linear interpolation) for samples taken while moving. A mixin of `RunEngine`.
"""


from __future__ import annotations

import math

from daq.campaign.engine_state import EngineState
from daq.campaign.robot import RobotPose
from daq.geometry import wrap_deg


class PoseHistory(EngineState):
    """The run engine's pose history: the robots' tracked poses, and a pose at any time between."""

    def _track(self, name: str) -> RobotPose:
        pose = self.robots[name].pose()
        last = self._last_pose.get(name)
        if last is not None:
            self._distance_m[name] += math.dist(last.xy_m, pose.xy_m)
        self._last_pose[name] = pose
        history = self._history[name]
        if not history or pose.t_s > history[-1].t_s:
            history.append(pose)
        return pose

    def _pose_at(self, name: str, t_s: float) -> RobotPose:
        """The robot's pose at `t_s`, linearly interpolated between tracked poses."""
        history = self._history[name]
        if not history or t_s >= history[-1].t_s:
            return self._track(name)
        # samples come in time order, close to the newest pose: search from the end
        i = len(history) - 1
        while i > 0 and history[i - 1].t_s >= t_s:
            i -= 1
        if i == 0:
            return history[0]
        a, b = history[i - 1], history[i]
        f = 0.0 if b.t_s <= a.t_s else (t_s - a.t_s) / (b.t_s - a.t_s)
        turn = wrap_deg(b.heading_deg - a.heading_deg)
        heading = wrap_deg(a.heading_deg + f * turn)
        return RobotPose(a.x_m + f * (b.x_m - a.x_m), a.y_m + f * (b.y_m - a.y_m), heading, t_s)
