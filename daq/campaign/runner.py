"""The run engine: executes a campaign's steps on robots and journals every document.

For each step not already done: reach the targets (go-to on the robots' fused odometry), turn,
align the antennas, measure, fsync the journal, then write `step_done`. Between steps is a
checkpoint: a requested pause takes effect there. Suspenders (low battery, lost link, stop
button) stop the robots at once, wait for the condition to clear and redo the step (a new
attempt); if it does not clear within `max_suspend_s` the run aborts with a clean stop
document. The first Ctrl-C pauses at the next checkpoint, the second aborts. However the run
ends, every robot is told to stop.
"""

from __future__ import annotations

import logging
import math
import signal
import sys
import threading
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from daq import __version__
from daq.campaign.plans import Step, expand, summarize, transit_path
from daq.campaign.progress import RunProgress
from daq.campaign.robot import Robot, RobotError, RobotPose, RssiSample
from daq.campaign.spec import CampaignSpec
from daq.clock import Clock
from daq.errors import DaqError
from daq.geometry import wrap_deg
from daq.store.catalog import Catalog
from daq.store.documents import (
    DataKey,
    descriptor_document,
    event_document,
    new_uid,
    start_document,
    step_done_document,
    stop_document,
)
from daq.store.journal import JOURNAL_NAME, JournalDiskFull, JournalError, JournalWriter
from daq.yamlsafe import YamlError, read_yaml_file

log = logging.getLogger(__name__)

POLL_S = 0.05  # control-loop period of the runner (clock seconds)
POSE_HISTORY = 4096  # poses kept per robot to place samples between polls
MAX_ATTEMPTS = 5  # a step failing this often (with healthy robots) ends the run

RSSI_KEYS: dict[str, DataKey] = {
    "rssi_dbm": DataKey("number", "dBm", source="rx rssi reader"),
    "rx_x_m": DataKey("number", "m"), "rx_y_m": DataKey("number", "m"),
    "rx_heading_deg": DataKey("number", "deg"), "rx_z_m": DataKey("number", "m"),
    "tx_x_m": DataKey("number", "m"), "tx_y_m": DataKey("number", "m"),
    "tx_heading_deg": DataKey("number", "deg"), "tx_z_m": DataKey("number", "m"),
    "rx_servo_deg": DataKey("number", "deg"), "tx_servo_deg": DataKey("number", "deg"),
    "tx_id": DataKey("string", ""), "rx_id": DataKey("string", ""),
    "antenna": DataKey("string", ""), "route": DataKey("string", ""),
    "channel_mhz": DataKey("number", "MHz"), "seq": DataKey("integer", ""),
    "noise_dbm": DataKey("number", "dBm"), "angle_deg": DataKey("number", "deg"),
}
POSE_KEYS: dict[str, DataKey] = {
    "robot": DataKey("string", ""), "x_m": DataKey("number", "m"), "y_m": DataKey("number", "m"),
    "heading_deg": DataKey("number", "deg"), "battery_v": DataKey("number", "V"),
    "target_x_m": DataKey("number", "m"), "target_y_m": DataKey("number", "m"),
}
SERVO_KEYS: dict[str, DataKey] = {
    "robot": DataKey("string", ""), "target_deg": DataKey("number", "deg"),
    "reported_deg": DataKey("number", "deg"), "bearing_deg": DataKey("number", "deg"),
}
SUSPENDER_KEYS: dict[str, DataKey] = {
    "state": DataKey("string", ""), "reason": DataKey("string", ""),
    "duration_s": DataKey("number", "s"),
}


class RunAborted(DaqError):
    """The run must end now: `exit_status` and a reason for the stop document."""

    def __init__(self, exit_status: str, reason: str) -> None:
        super().__init__(reason)
        self.exit_status = exit_status
        self.reason = reason


class _Interrupted(Exception):
    """A step was cut short by a suspender or an abort; the robots are stopped."""

    def __init__(self, reason: str) -> None:
        super().__init__(reason)
        self.reason = reason


@dataclass
class RunResult:
    """How a run ended. `exit_status` is None when the stop document could not be written."""

    uid: str
    run_dir: Path
    exit_status: str | None
    reason: str
    steps_planned: int
    steps_done: int
    steps_skipped: int
    n_rssi: int
    disk_full: bool = False
    problems: list[str] = field(default_factory=list)
    paused: bool = False  # ended at a checkpoint on the operator's request (Ctrl-C)


PauseHandler = Callable[[], bool]
"""Called at a checkpoint after a pause was requested; True resumes, False ends the run."""


def tty_pause_handler() -> bool:
    """Wait for Enter on an interactive terminal (Ctrl-C aborts); elsewhere end the run."""
    if not sys.stdin.isatty():
        return False
    try:
        input("paused at a checkpoint: press Enter to resume, Ctrl-C to abort ")
    except (KeyboardInterrupt, EOFError):
        return False
    return True


class RunEngine:
    """Run `spec` on `robots` (name -> Robot), journaling into `runs_root/<uid>/`."""

    def __init__(
        self,
        spec: CampaignSpec,
        robots: Mapping[str, Robot],
        *,
        runs_root: str | Path,
        clock: Clock,
        steps: Sequence[Step] | None = None,
        resumes: Sequence[str] = (),
        skip_step_ids: Sequence[str] = (),
        progress: RunProgress | None = None,
        pause_handler: PauseHandler | None = None,
        handle_signals: bool = True,
        start_extra: Mapping[str, Any] | None = None,
        campaign_file: str | None = None,
        uid: str | None = None,
        fsync_interval_s: float = 2.0,
        next_step: Callable[[Path], Step | None] | None = None,
    ) -> None:
        missing = [name for name in spec.robots if name not in robots]
        if missing:
            raise ValueError(f"no robot object for {missing} of campaign {spec.name!r}")
        self.spec = spec
        self.robots = dict(robots)
        self.runs_root = Path(runs_root)
        self.clock = clock
        self.steps = list(steps) if steps is not None else expand(spec)
        self.resumes = list(resumes)
        self.skip = set(skip_step_ids)
        self.progress = progress or RunProgress()
        self.pause_handler = pause_handler or tty_pause_handler
        self.handle_signals = handle_signals
        self.start_extra = dict(start_extra or {})
        self.campaign_file = campaign_file
        self.uid = uid or new_uid(spec.name, clock.wall_time())
        self.run_dir = self.runs_root / self.uid
        self.fsync_interval_s = fsync_interval_s
        # online plans: after the listed steps, called with the run directory once the journal
        # holds every step_done so far; returns the next step, or None to end the run
        self.next_step = next_step
        self._pause_requested = threading.Event()
        self._abort_requested = threading.Event()
        self._abort_reason = ""
        self._journal: JournalWriter | None = None
        self._descriptors: dict[str, dict[str, Any]] = {}
        self._seq: dict[str, int] = {}
        self._servo_deg: dict[str, float | None] = {}
        self._last_pose: dict[str, RobotPose] = {}
        self._history: dict[str, deque[RobotPose]] = {n: deque(maxlen=POSE_HISTORY)
                                                      for n in self.robots}
        self._distance_m: dict[str, float] = {name: 0.0 for name in self.robots}
        self._write_lock = threading.Lock()
        self._cancel = threading.Event()  # set when one robot's action failed mid-step
        self._waiting: list[RssiSample] = []  # samples newer than the latest odometry
        self._robots_closed = False
        self._paused = False
        self.n_rssi = 0
        self.warnings: list[str] = []  # for the run result (each also in its step_done)

    # ---- operator requests -----------------------------------------------------------------
    def request_pause(self) -> None:
        """Pause at the next checkpoint (the current step completes)."""
        self._pause_requested.set()

    def request_abort(self, reason: str = "aborted by operator") -> None:
        """Stop the robots now and end the run with exit_status abort."""
        self._abort_reason = reason
        self._abort_requested.set()

    def _on_sigint(self, signum: int, frame: Any) -> None:
        if self._pause_requested.is_set() or self._abort_requested.is_set():
            self.request_abort("aborted by operator (second Ctrl-C)")
            self.progress.message("[red]second Ctrl-C: stopping the robots and aborting")
        else:
            self._pause_requested.set()
            self.progress.message("[yellow]Ctrl-C: pausing at the next checkpoint "
                                  "(press Ctrl-C again to abort now)")

    # ---- the journal -------------------------------------------------------------------------
    def _write(self, doc: dict[str, Any]) -> None:
        assert self._journal is not None
        with self._write_lock:
            self._journal.write(doc)

    def _event(self, stream: str, data: dict[str, Any], *, step_id: str | None,
               attempt: int = 0, time_s: float | None = None,
               clock_s: float | None = None) -> None:
        desc = self._descriptors[stream]
        with self._write_lock:
            self._seq[stream] = self._seq.get(stream, 0) + 1
            doc = event_document(descriptor=desc, seq_num=self._seq[stream],
                                 time_s=self.clock.wall_time() if time_s is None else time_s,
                                 data={k: v for k, v in data.items() if v is not None},
                                 step_id=step_id)
            doc["attempt"] = attempt
            # the run clock's reading (virtual seconds in simulation): what the table's t_s uses
            doc["clock_s"] = self.clock.now() if clock_s is None else float(clock_s)
            assert self._journal is not None
            self._journal.write(doc)

    def _calibration_snapshot(self) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for name, robot in self.spec.robots.items():
            if robot.calibration is None:
                continue
            try:
                out[name] = read_yaml_file(robot.calibration, what="calibration file")
            except YamlError as exc:
                out[name] = {"error": str(exc)}
        return out

    def _open_journal(self) -> None:
        self.run_dir.mkdir(parents=True, exist_ok=True)
        if (self.run_dir / JOURNAL_NAME).exists():
            raise JournalError(f"{self.run_dir} already holds a journal; a run never appends "
                               f"to another run's journal")
        self._journal = JournalWriter(self.run_dir / JOURNAL_NAME,
                                      fsync_interval_s=self.fsync_interval_s)
        summary = summarize(self.spec, self.steps)
        now = self.clock.wall_time()
        self._write(start_document(
            uid=self.uid, time_s=now, campaign=self.spec.name, campaign_yaml=self.spec.yaml_text,
            robots={name: robot.describe() for name, robot in self.robots.items()},
            calibration=self._calibration_snapshot(),
            plan={"kind": self.spec.plan.kind, "n_steps": len(self.steps),
                  "distance_m": summary.distance_m, "estimated_duration_s": summary.duration_s},
            step_ids=[s.step_id for s in self.steps], resumes=self.resumes,
            version=__version__, campaign_file=self.campaign_file,
            clock=self.clock.kind, clock_s=self.clock.now(), time_scale=self.clock.time_scale,
            skipped_step_ids=sorted(self.skip),
            **self.start_extra))
        for name, keys in (("rssi", RSSI_KEYS), ("pose", POSE_KEYS), ("servo", SERVO_KEYS),
                           ("suspender", SUSPENDER_KEYS)):
            desc = descriptor_document(run_start=self.uid, name=name, data_keys=keys, time_s=now)
            self._descriptors[name] = desc
            self._write(desc)
        self._journal.checkpoint()

    # ---- the run -----------------------------------------------------------------------------
    def _attach_log(self) -> logging.Handler:
        """Driver warnings of this run go to `<run_dir>/run.log` (not over the progress bar)."""
        self.run_dir.mkdir(parents=True, exist_ok=True)
        handler = logging.FileHandler(self.run_dir / "run.log", encoding="utf-8")
        handler.setLevel(logging.INFO)
        handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s"))
        logger = logging.getLogger("daq")
        logger.addHandler(handler)
        if logger.getEffectiveLevel() > logging.INFO:
            logger.setLevel(logging.INFO)
        return handler

    def run(self) -> RunResult:
        """Connect, execute every step not skipped, and end with a stop document."""
        self._connect_all()
        try:
            log_handler = self._attach_log()
        except OSError:
            self._close_all()
            raise
        try:
            return self._run_connected()
        except BaseException:
            self._close_all()
            raise
        finally:
            logging.getLogger("daq").removeHandler(log_handler)
            log_handler.close()

    def _run_connected(self) -> RunResult:
        previous_handler = None
        if self.handle_signals and threading.current_thread() is threading.main_thread():
            previous_handler = signal.signal(signal.SIGINT, self._on_sigint)
        steps_done = 0
        skipped = sum(1 for s in self.steps if s.step_id in self.skip)
        exit_status, reason = "success", f"all {len(self.steps)} steps done"
        problems: list[str] = []
        try:
            try:
                self._open_journal()
                self.progress.start(self.spec.name, len(self.steps),
                                    summarize(self.spec, self.steps).total_distance_m, skipped)
                for step in self.steps:
                    if step.step_id in self.skip:
                        continue
                    self._checkpoint()
                    self._run_step(step)
                    steps_done += 1
                while self.next_step is not None:
                    self._checkpoint()
                    assert self._journal is not None
                    self._journal.checkpoint()
                    step = self.next_step(self.run_dir)
                    if step is None:
                        break
                    if any(s.step_id == step.step_id for s in self.steps):
                        raise RunAborted("fail", f"the step source repeated step id "
                                         f"{step.step_id!r}")
                    self.steps.append(step)
                    self._run_step(step)
                    steps_done += 1
                    reason = f"all {len(self.steps)} steps done"
                if skipped:
                    reason = (f"{steps_done} steps done here, {skipped} done by the runs "
                              f"resumed; all {len(self.steps)} steps done")
            except RunAborted as exc:
                exit_status, reason = exc.exit_status, exc.reason
            except JournalDiskFull:
                raise
            except JournalError:
                raise
            except BaseException as exc:  # an unexpected failure still ends the run cleanly
                self._stop_all()
                if isinstance(exc, KeyboardInterrupt):
                    exit_status, reason = "abort", "interrupted (KeyboardInterrupt)"
                else:
                    exit_status, reason = "fail", f"{type(exc).__name__}: {exc}"
                try:
                    self._write_stop(exit_status, reason, steps_done)
                finally:
                    self._close_journal(problems)
                    self.progress.finish()
                raise
            self._stop_all()
            self._write_stop(exit_status, reason, steps_done)
        except JournalDiskFull as exc:
            self._stop_all()
            problems.append(str(exc))
            self._close_journal(problems)
            self.progress.finish()
            self._close_all()
            return RunResult(self.uid, self.run_dir, None, f"disk full: {exc}", len(self.steps),
                             steps_done, skipped, self.n_rssi, disk_full=True, problems=problems)
        finally:
            self._stop_all()
            if previous_handler is not None:
                signal.signal(signal.SIGINT, previous_handler)
        self._close_journal(problems)
        self.progress.finish()
        self._close_all()
        problems.extend(self.warnings)
        try:
            with Catalog(self.runs_root) as catalog:
                problems.extend(catalog.refresh())
        except Exception as exc:  # the catalog is a cache; the journal is complete
            problems.append(f"catalog not updated: {exc}")
        return RunResult(self.uid, self.run_dir, exit_status, reason, len(self.steps),
                         steps_done, skipped, self.n_rssi, problems=problems,
                         paused=self._paused or self._abort_requested.is_set())

    def _write_stop(self, exit_status: str, reason: str, steps_done: int) -> None:
        if self._journal is None or self._journal.closed:
            return
        doc = stop_document(
            run_start=self.uid, time_s=self.clock.wall_time(), exit_status=exit_status,
            reason=reason, num_events=dict(self._seq),
            steps_done=steps_done, steps_planned=len(self.steps))
        doc["clock_s"] = self.clock.now()
        self._write(doc)

    def _close_journal(self, problems: list[str]) -> None:
        if self._journal is None:
            return
        try:
            self._journal.close()
        except JournalError as exc:
            problems.append(str(exc))

    def _connect_all(self) -> None:
        connected: list[Robot] = []
        try:
            for robot in self.robots.values():
                robot.connect()
                connected.append(robot)
        except BaseException:
            for robot in connected:
                robot.close()
            raise

    def _stop_all(self) -> None:
        for robot in self.robots.values():
            robot.stop()

    def _close_all(self) -> None:
        if self._robots_closed:
            return
        self._robots_closed = True
        for robot in self.robots.values():
            robot.close()

    # ---- checkpoints, suspenders -------------------------------------------------------------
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

    # ---- one step ----------------------------------------------------------------------------
    def _run_step(self, step: Step) -> None:
        self.progress.step_started(step.step_id)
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
        if step.sampling != "stationary" and n_events == 0:
            extra["warning"] = (f"step {step.step_id}: the continuous leg recorded no RSSI sample "
                                f"(receiver silent, or every packet below its sensitivity?)")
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

    def _attempt(self, step: Step, attempt: int) -> int:
        speed = self.spec.plan.speed_m_s
        # 1. reach the start of the step
        moves = {}
        for t in step.targets:
            robot = self.robots[t.robot]
            self.progress.robot_status(t.robot, f"to ({t.start_xy_m[0]:.2f}, "
                                       f"{t.start_xy_m[1]:.2f}) m")
            here = self._track(t.robot)
            path = [*transit_path(self.spec, here.xy_m, t.start_xy_m), t.start_xy_m]
            moves[t.robot] = (lambda r=robot, p=path: all(
                r.move_to(xy, speed, interrupt=self._interrupt) for xy in p))
        self._parallel(moves)
        # 2. face the measuring heading, align the antennas
        turns = {}
        for t in step.targets:
            robot = self.robots[t.robot]
            turns[t.robot] = (lambda r=robot, h=t.heading_deg:
                              r.turn_to(h, interrupt=self._interrupt))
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

    def _pose_event(self, name: str, step: Step, attempt: int,
                    target: tuple[float, float]) -> None:
        pose = self._track(name)
        health = self.robots[name].health()
        self._event("pose", {"robot": name, "x_m": pose.x_m, "y_m": pose.y_m,
                             "heading_deg": pose.heading_deg, "battery_v": health.battery_v,
                             "target_x_m": target[0], "target_y_m": target[1]},
                    step_id=step.step_id, attempt=attempt)

    def _rx_name(self) -> str:
        return self.spec.rx_robot.name

    def _sample_row(self, sample: RssiSample, step: Step) -> dict[str, Any]:
        spec = self.spec
        rx = spec.rx_robot
        # robots standing still are where they are now; moving ones where they were at t_s
        at_rest = step.sampling == "stationary"
        rx_pose = self._track(rx.name) if at_rest else self._pose_at(rx.name, sample.t_s)
        row: dict[str, Any] = {
            "rssi_dbm": sample.rssi_dbm if not math.isnan(sample.rssi_dbm) else None,
            "rx_x_m": rx_pose.x_m, "rx_y_m": rx_pose.y_m, "rx_heading_deg": rx_pose.heading_deg,
            "rx_z_m": rx.antenna.height_m, "rx_id": rx.name,
            "rx_servo_deg": self._servo_deg.get(rx.name),
            "channel_mhz": sample.channel_mhz if sample.channel_mhz is not None
            else spec.frequency_mhz,
            "seq": sample.seq, "noise_dbm": sample.noise_dbm,
            "route": step.meta.get("route"), "angle_deg": step.meta.get("angle_deg"),
        }
        tx_robot = spec.tx_robot
        if tx_robot is not None:
            tx_pose = (self._track(tx_robot.name) if at_rest
                       else self._pose_at(tx_robot.name, sample.t_s))
            row.update({"tx_x_m": tx_pose.x_m, "tx_y_m": tx_pose.y_m,
                        "tx_heading_deg": tx_pose.heading_deg,
                        "tx_z_m": tx_robot.antenna.height_m, "tx_id": tx_robot.name,
                        "tx_servo_deg": self._servo_deg.get(tx_robot.name),
                        "antenna": f"{tx_robot.antenna.type}/{rx.antenna.type}"})
        else:
            assert spec.transmitter is not None
            tx = spec.transmitter
            row.update({"tx_x_m": tx.position_m[0], "tx_y_m": tx.position_m[1],
                        "tx_z_m": tx.antenna.height_m, "tx_id": tx.id,
                        "antenna": f"{tx.antenna.type}/{rx.antenna.type}"})
        return row

    def _record(self, samples: list[RssiSample], step: Step, attempt: int, *,
                wait_for_pose: bool = False, final: bool = False) -> int:
        """Journal RSSI samples with the robots' poses at their times.

        With `wait_for_pose` (moving robots) a sample waits until an odometry update later than
        it has arrived, so its position is interpolated, not the last one known; `final`
        flushes whatever waits (the robots are at rest).
        """
        if not wait_for_pose:
            ready = list(samples)
        else:
            self._waiting.extend(samples)
            names = [t.robot for t in step.targets]
            if final:
                horizon = math.inf
            else:
                horizon = min((self._history[n][-1].t_s if self._history[n] else -math.inf)
                              for n in names)
            ready = [s for s in self._waiting if s.t_s <= horizon]
            self._waiting = [s for s in self._waiting if s.t_s > horizon]
        for sample in ready:
            self._event("rssi", self._sample_row(sample, step), step_id=step.step_id,
                        attempt=attempt, time_s=self._wall_of(sample.t_s), clock_s=sample.t_s)
        self.n_rssi += len(ready)
        return len(ready)

    def _wall_of(self, t_s: float) -> float:
        """Wall time of a sample stamped on the run clock's monotonic scale."""
        return self.clock.wall_time() - (self.clock.now() - t_s)

    def _measure_stationary(self, step: Step, attempt: int) -> int:
        m = self.spec.measurement
        rx = self.robots[self._rx_name()]
        self.clock.sleep(m.dwell_s)
        rx.read_rssi()  # drop what arrived while moving and settling
        self._status_all(f"measuring {m.packets_per_stop} packets")
        wanted = m.packets_per_stop
        timeout_s = 3.0 * wanted / m.sample_rate_hz + 2.0
        began = self.clock.now()
        n = 0
        while n < wanted:
            if self._interrupt():
                raise _Interrupted(self._abort_reason if self._abort_requested.is_set()
                                   else (self._suspend_reason() or "interrupted"))
            samples = rx.read_rssi()[: wanted - n]
            n += self._record(samples, step, attempt)
            if n < wanted and self.clock.now() - began > timeout_s:
                # nothing heard: the link is below the receiver's sensitivity here
                lost = [RssiSample(self.clock.now(), math.nan, source="lost")] * (wanted - n)
                log.info("step %s: %d of %d packets not heard in %.1f s", step.step_id,
                         wanted - n, wanted, timeout_s)
                n += self._record(lost, step, attempt)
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
                self._parallel({name: (lambda r=r, xy=xy: r.move_to(
                    xy, speed, interrupt=self._interrupt, allow_reverse=False))
                    for name, (r, xy) in legs.items()})
            except BaseException as exc:  # handed to the sampling loop
                outcome["error"] = exc
            finally:
                done.set()

        self._status_all(f"sampling at {speed:.2f} m/s")
        driver = self.clock.thread(drive, name="leg")
        driver.start()
        n = 0
        self._waiting = []
        try:
            while not done.is_set():
                for name in legs:
                    self._track(name)
                n += self._record(rx.read_rssi(), step, attempt, wait_for_pose=True)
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
        n += self._record(rx.read_rssi(), step, attempt, wait_for_pose=True, final=True)
        return n
