"""The run engine's step executor: reach the targets, face the heading, align the antennas,
measure (stationary or while moving), attempt by attempt. A mixin of `RunEngine`.
"""


from __future__ import annotations

import threading
from collections.abc import Callable
from functools import partial
from typing import Any

from daq.campaign.engine_state import EngineState
from daq.campaign.plans import Step, transit_path
from daq.campaign.robot import Robot, RobotError
from daq.campaign.run_state import (
    MAX_ATTEMPTS,
    POLL_S,
    RunAborted,
    _Interrupted,
    log,
)
from daq.store.documents import (
    step_done_document,
)
from daq.store.sample import RssiSample


class StepExecutor(EngineState):
    """The run engine's step executor: reach the targets, face the heading, align the antennas."""

    def _run_step(self, step: Step) -> None:
        self.progress.step_started(step.step_id)
        heard_before = self.n_rssi_heard
        attempt = 0
        while True:
            self._cancel.clear()
            try:
                n_events = self._attempt(step, attempt)
                break
            except (_Interrupted, RobotError) as exc:
                self._stop_all()
                if self._abort_requested.is_set():
                    raise RunAborted("abort", self._abort_reason) from None
                reason = exc.reason if isinstance(exc, _Interrupted) else str(exc)
                reason = self._suspend_reason() or reason
                if attempt + 1 >= MAX_ATTEMPTS:
                    raise RunAborted("fail", f"step {step.step_id} failed {MAX_ATTEMPTS} "
                                     f"times; last: {reason}") from None
                self._suspend(reason, step.step_id)
                attempt += 1
        assert self._journal is not None
        self._journal.checkpoint()  # the step's events are durable before step_done says so
        extra: dict[str, Any] = {}
        if step.sampling != "stationary" and self.n_rssi_heard == heard_before:
            extra["warning"] = (f"step {step.step_id}: the continuous leg heard no packet: "
                                f"{n_events} samples, all lost (receiver silent, or every packet "
                                f"below its sensitivity?)")
            log.warning("%s", extra["warning"])
            self.warnings.append(extra["warning"])
            self.progress.robot_status(self._rx_name(), "no sample on this leg")
        self._write(step_done_document(run_start=self.uid, step_id=step.step_id,
                                       time_s=self.clock.wall_time(), n_events=n_events,
                                       attempt=attempt, **extra))
        driven = sum(self._distance_m.values())
        self._distance_m = {name: 0.0 for name in self.robots}
        self.progress.step_finished(step.step_id, driven)

    def _parallel(self, work: dict[str, Callable[[], bool]]) -> None:
        """Run one action per robot concurrently; raise `_Interrupted` if any was cut short."""
        results: dict[str, bool] = {}
        errors: list[BaseException] = []

        def run(name: str, fn: Callable[[], bool]) -> None:
            try:
                results[name] = fn()
            except BaseException as exc:  # re-raised in the caller's thread
                errors.append(exc)
                self._abort_robots_motion()

        threads = [self.clock.thread(run, args=(n, f), name=f"robot-{n}")
                   for n, f in work.items()]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        if errors:
            raise errors[0]
        if not all(results.values()):
            raise _Interrupted(self._abort_reason if self._abort_requested.is_set()
                               else (self._suspend_reason() or "interrupted"))

    def _abort_robots_motion(self) -> None:
        self._cancel.set()
        self._stop_all()

    def _attempt(self, step: Step, attempt: int) -> int:
        speed = self.spec.plan.speed_m_s
        # 1. reach the start of the step
        moves: dict[str, Callable[[], bool]] = {}
        for t in step.targets:
            robot = self.robots[t.robot]
            self.progress.robot_status(t.robot, f"to ({t.start_xy_m[0]:.2f}, "
                                       f"{t.start_xy_m[1]:.2f}) m")
            here = self._track(t.robot)
            path = [*transit_path(self.spec, here.xy_m, t.start_xy_m), t.start_xy_m]
            moves[t.robot] = partial(self._follow, robot, path, speed)
        self._parallel(moves)
        # 2. face the measuring heading, align the antennas
        turns: dict[str, Callable[[], bool]] = {}
        for t in step.targets:
            robot = self.robots[t.robot]
            turns[t.robot] = partial(robot.turn_to, t.heading_deg, interrupt=self._interrupt)
        self._parallel(turns)
        for t in step.targets:
            if t.servo_deg is None:
                continue
            reported = self.robots[t.robot].point_antenna(t.servo_deg)
            self._servo_deg[t.robot] = reported if reported is not None else t.servo_deg
            self._event("servo", {"robot": t.robot, "target_deg": t.servo_deg,
                                  "reported_deg": reported, "bearing_deg": t.antenna_bearing_deg},
                        step_id=step.step_id, attempt=attempt)
        for t in step.targets:
            self._pose_event(t.robot, step, attempt, t.start_xy_m)
        # 3. measure
        if step.sampling == "stationary":
            n_events = self._measure_stationary(step, attempt)
        else:
            n_events = self._measure_moving(step, attempt)
        for t in step.targets:
            self._pose_event(t.robot, step, attempt, t.final_xy_m)
        return n_events

    def _follow(self, robot: Robot, path: list[tuple[float, float]], speed_m_s: float) -> bool:
        """Drive through the waypoints of `path` (m); False as soon as one move was interrupted."""
        return all(robot.move_to(xy, speed_m_s, interrupt=self._interrupt) for xy in path)

    def _rx_name(self) -> str:
        return self.spec.rx_robot.name

    def _measure_stationary(self, step: Step, attempt: int) -> int:
        m = self.spec.measurement
        rx = self.robots[self._rx_name()]
        self.clock.sleep(m.dwell_s)
        rx.read_rssi()  # drop what arrived while moving and settling
        self._status_all(f"measuring {m.packets_per_stop} packets")
        wanted = m.packets_per_stop
        timeout_s = 3.0 * wanted / m.sample_rate_hz + 2.0
        began = last_s = self.clock.now()
        n = 0
        while n < wanted:
            if self._interrupt():
                raise _Interrupted(self._abort_reason if self._abort_requested.is_set()
                                   else (self._suspend_reason() or "interrupted"))
            samples = rx.read_rssi()[: wanted - n]
            n += self._record(samples, step, attempt, not_before_s=began)
            last_s = max([last_s, *(sample.t_s for sample in samples)])
            if n < wanted and self.clock.now() - began > timeout_s:
                # nothing heard: the link is below the receiver's sensitivity here; each packet
                # not heard is a sample of its own, spread after the last one heard
                missing = wanted - n
                now = self.clock.now()
                lost = [RssiSample.lost_packet(last_s + (now - last_s) * (k + 1) / missing)
                        for k in range(missing)]
                log.info("step %s: %d of %d packets not heard in %.1f s", step.step_id,
                         wanted - n, wanted, timeout_s)
                n += self._record(lost, step, attempt, not_before_s=began)
            if n < wanted:
                self.clock.sleep(POLL_S)
        return n

    def _measure_moving(self, step: Step, attempt: int) -> int:
        m = self.spec.measurement
        speed = min(self.spec.plan.speed_m_s, self.spec.spacing_m * m.sample_rate_hz)
        rx = self.robots[self._rx_name()]
        rx.read_rssi()
        legs = {t.robot: (self.robots[t.robot], t.end_xy_m) for t in step.targets
                if t.end_xy_m is not None}
        done = threading.Event()
        outcome: dict[str, Any] = {}

        def drive() -> None:
            try:
                self._parallel({name: partial(r.move_to, xy, speed, interrupt=self._interrupt,
                                              allow_reverse=False)
                                for name, (r, xy) in legs.items()})
            except BaseException as exc:  # handed to the sampling loop
                outcome["error"] = exc
            finally:
                done.set()

        self._status_all(f"sampling at {speed:.2f} m/s")
        leg_start_s = last_s = self.clock.now()
        driver = self.clock.thread(drive, name="leg")
        driver.start()
        n = 0
        self._waiting = []
        try:
            while not done.is_set():
                for name in legs:
                    self._track(name)
                samples = rx.read_rssi()
                last_s = max([last_s, *(sample.t_s for sample in samples)])
                n += self._record(samples, step, attempt, wait_for_pose=True,
                                  not_before_s=leg_start_s)
                self.clock.sleep(POLL_S)
        except BaseException:
            self._stop_all()
            driver.join()
            self._waiting = []
            raise
        driver.join()
        if "error" in outcome:
            self._waiting = []
            raise outcome["error"]
        for name in legs:
            self._track(name)
        samples = rx.read_rssi()
        last_s = max([last_s, *(sample.t_s for sample in samples)])
        samples += self._silent_tail(step, last_s, m.sample_rate_hz)
        n += self._record(samples, step, attempt, wait_for_pose=True, final=True,
                          not_before_s=leg_start_s)
        return n

    def _silent_tail(self, step: Step, last_s: float, rate_hz: float) -> list[RssiSample]:
        """Lost samples for the packets of a leg's end that nothing was heard of (none of them
        has a later heard packet to reveal the gap before the step is closed): one per packet
        interval after the last heard one, up to one interval before now."""
        interval_s = 1.0 / rate_hz
        silence_s = self.clock.now() - last_s
        count = int(silence_s / interval_s) - 1
        if silence_s <= 2.0 * interval_s or count <= 0:
            return []
        log.info("step %s: nothing heard for the last %.1f s of the leg: %d packets lost",
                 step.step_id, silence_s, count)
        return [RssiSample.lost_packet(last_s + k * interval_s) for k in range(1, count + 1)]
