"""The run engine's checkpoints and suspenders: pauses, low battery, lost links and the stop
button stop the robots, wait for the condition to clear, or end the run. A mixin of `RunEngine`.
"""


from __future__ import annotations

import signal
import threading

from daq.campaign.engine_state import EngineState
from daq.campaign.plans import summarize
from daq.campaign.robot import RobotError
from daq.campaign.run_state import (
    POLL_S,
    RunAborted,
)


class Suspenders(EngineState):
    """The run engine's checkpoints and suspenders: pauses, low battery, lost links and the stop."""

    def _checkpoint(self) -> None:
        if self._abort_requested.is_set():
            raise RunAborted("abort", self._abort_reason)
        reason = self._suspend_reason()
        if reason is not None:
            self._suspend(reason, step_id=None)
        if self._pause_requested.is_set():
            self._stop_all()
            if self._journal is not None:
                self._journal.checkpoint()
            self._status_all("paused")
            self.progress.finish()
            resume = self._ask_to_resume()
            if not resume or self._abort_requested.is_set():
                self._paused = True
                raise RunAborted("abort", self._abort_reason or (
                    f"paused by operator at a checkpoint; continue with "
                    f"`daq campaign resume {self.run_dir}`"))
            self._pause_requested.clear()
            self.progress.start(self.spec.name, len(self.steps),
                                summarize(self.spec, self.steps).total_distance_m)

    def _ask_to_resume(self) -> bool:
        """The pause handler, with Ctrl-C raising KeyboardInterrupt (= abort) while it waits."""
        in_main = threading.current_thread() is threading.main_thread()
        previous = None
        if self.handle_signals and in_main:
            previous = signal.signal(signal.SIGINT, signal.default_int_handler)
        try:
            return self.pause_handler()
        except KeyboardInterrupt:
            self.request_abort("aborted by operator while paused")
            return False
        finally:
            if previous is not None:
                signal.signal(signal.SIGINT, previous)

    def _suspend_reason(self) -> str | None:
        limits = self.spec.suspenders
        for name, robot in self.robots.items():
            try:
                health = robot.health()
            except RobotError as exc:
                return f"robot {name}: {exc}"
            if not health.link_ok:
                return f"robot {name}: link lost ({health.detail or 'no reply'})"
            if health.stop_button:
                return f"robot {name}: stop button pressed"
            if health.battery_v is not None and health.battery_v < limits.low_battery_v:
                return (f"robot {name}: battery {health.battery_v:.1f} V below "
                        f"{limits.low_battery_v:.1f} V")
        return None

    def _clear(self) -> bool:
        limits = self.spec.suspenders
        for robot in self.robots.values():
            try:
                health = robot.health()
                if not health.link_ok:
                    if not robot.recover():
                        return False
                    health = robot.health()
            except RobotError:
                return False
            if not health.link_ok or health.stop_button:
                return False
            if health.battery_v is not None and health.battery_v < limits.resume_battery_v:
                return False
        return True

    def _suspend(self, reason: str, step_id: str | None) -> None:
        """Stop, wait for the condition to clear (or abort), then return to redo the step."""
        self._stop_all()
        self._status_all(f"[yellow]suspended: {reason}")
        self.progress.message(f"[yellow]suspended: {reason}")
        self._event("suspender", {"state": "suspended", "reason": reason}, step_id=step_id)
        began = self.clock.now()
        limit_s = self.spec.suspenders.max_suspend_s
        while True:
            if self._abort_requested.is_set():
                raise RunAborted("abort", self._abort_reason)
            if self._clear():
                break
            waited = self.clock.now() - began
            if waited > limit_s:
                self._event("suspender", {"state": "gave up", "reason": reason,
                                          "duration_s": waited}, step_id=step_id)
                raise RunAborted("fail", f"{reason}; not cleared within {limit_s:g} s")
            self._stop_all()
            self.clock.sleep(max(POLL_S, 0.2))
        waited = self.clock.now() - began
        self._event("suspender", {"state": "resumed", "reason": reason, "duration_s": waited},
                    step_id=step_id)
        self.progress.message(f"[green]resumed after {waited:.1f} s: {reason}")

    def _interrupt(self) -> bool:
        return (self._abort_requested.is_set() or self._cancel.is_set()
                or self._suspend_reason() is not None)

    def _status_all(self, text: str) -> None:
        for name in self.robots:
            self.progress.robot_status(name, text)
