"""The state the run engine's parts (recorder, pose history, suspenders, step executor) work
on, and the methods they call on each other: declared once here, set by
`daq.campaign.runner.RunEngine` and defined by the part that owns each method."""


from __future__ import annotations

import threading
from collections import deque
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from daq.campaign.plans import Step
from daq.campaign.progress import RunProgress
from daq.campaign.robot import Robot, RobotPose, RssiSample
from daq.campaign.run_state import PauseHandler
from daq.campaign.spec import CampaignSpec
from daq.clock import Clock
from daq.store.journal import JournalWriter


class EngineState:
    """Attributes of a run in progress (no values here: `RunEngine.__init__` sets them)."""

    spec: CampaignSpec
    robots: dict[str, Robot]
    runs_root: Path
    clock: Clock
    steps: list[Step]
    resumes: list[str]
    skip: set[str]
    progress: RunProgress
    pause_handler: PauseHandler
    handle_signals: bool
    start_extra: dict[str, Any]
    campaign_file: str | None
    uid: str
    run_dir: Path
    fsync_interval_s: float
    next_step: Callable[[Path], Step | None] | None
    n_rssi: int
    n_rssi_heard: int
    warnings: list[str]
    _pause_requested: threading.Event
    _abort_requested: threading.Event
    _abort_reason: str
    _cancel: threading.Event
    _journal: JournalWriter | None
    _write_lock: threading.Lock
    _descriptors: dict[str, dict[str, Any]]
    _seq: dict[str, int]
    _servo_deg: dict[str, float | None]
    _last_pose: dict[str, RobotPose]
    _history: dict[str, deque[RobotPose]]
    _distance_m: dict[str, float]
    _waiting: list[RssiSample]
    _robots_closed: bool
    _paused: bool

    if TYPE_CHECKING:
        # runner
        def request_abort(self, reason: str = ...) -> None: ...
        def _stop_all(self) -> None: ...

        # recorder
        def _write(self, doc: dict[str, Any]) -> None: ...
        def _event(self, stream: str, data: dict[str, Any], *, step_id: str | None,
                   attempt: int = 0, time_s: float | None = None,
                   clock_s: float | None = None) -> None: ...
        def _pose_event(self, name: str, step: Step, attempt: int,
                        target: tuple[float, float]) -> None: ...
        def _record(self, samples: list[RssiSample], step: Step, attempt: int, *,
                    wait_for_pose: bool = False, final: bool = False,
                    not_before_s: float = ...) -> int: ...

        # pose history
        def _track(self, name: str) -> RobotPose: ...
        def _pose_at(self, name: str, t_s: float) -> RobotPose: ...

        # suspenders
        def _suspend(self, reason: str, step_id: str | None) -> None: ...
        def _suspend_reason(self) -> str | None: ...
        def _interrupt(self) -> bool: ...
        def _status_all(self, text: str) -> None: ...
