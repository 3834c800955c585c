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
import signal
import threading
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from daq.campaign.plans import Step, expand, summarize
from daq.campaign.pose_history import PoseHistory
from daq.campaign.progress import RunProgress
from daq.campaign.recorder import RunRecorder
from daq.campaign.robot import Robot, RobotPose
from daq.campaign.run_state import (
    MAX_ATTEMPTS,
    POLL_S,
    POSE_HISTORY,
    POSE_KEYS,
    RSSI_KEYS,
    SERVO_KEYS,
    SUSPENDER_KEYS,
    PauseHandler,
    RunAborted,
    RunResult,
    tty_pause_handler,
)
from daq.campaign.spec import CampaignSpec
from daq.campaign.steps import StepExecutor
from daq.campaign.suspenders import Suspenders
from daq.clock import Clock
from daq.store.catalog import Catalog
from daq.store.documents import (
    new_uid,
)
from daq.store.journal import JournalDiskFull, JournalError, JournalWriter
from daq.store.sample import RssiSample

__all__ = ["MAX_ATTEMPTS", "POLL_S", "POSE_HISTORY", "POSE_KEYS", "RSSI_KEYS", "SERVO_KEYS",
           "SUSPENDER_KEYS", "PauseHandler", "RunAborted", "RunEngine", "RunResult",
           "tty_pause_handler"]


class RunEngine(RunRecorder, PoseHistory, Suspenders, StepExecutor):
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
        self.n_rssi_heard = 0
        self.warnings: list[str] = []  # for the run result (each also in its step_done)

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
                    added = self.next_step(self.run_dir)
                    if added is None:
                        break
                    if any(s.step_id == added.step_id for s in self.steps):
                        raise RunAborted("fail", f"the step source repeated step id "
                                         f"{added.step_id!r}")
                    self.steps.append(added)
                    self._run_step(added)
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
