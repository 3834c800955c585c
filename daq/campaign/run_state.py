"""What the run engine's parts share: the journal's stream keys, the runner's constants, how
a run ends (`RunResult`, `RunAborted`) and the operator's pause hook."""


from __future__ import annotations

import logging
import sys
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from daq.errors import DaqError
from daq.store.documents import (
    DataKey,
)

log = logging.getLogger("daq.campaign.runner")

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


