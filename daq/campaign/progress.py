"""Progress display of a run: a bar with step count, distance and ETA, and a status line per robot."""

from __future__ import annotations

import threading
from typing import Any

from rich.console import Console, Group
from rich.live import Live
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TaskID,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)
from rich.table import Table


class RunProgress:
    """Silent progress sink; the base of `RichProgress`. Distances in metres."""

    def start(self, campaign: str, total_steps: int, total_distance_m: float,
              already_done: int = 0) -> None:
        pass

    def step_started(self, step_id: str) -> None:
        pass

    def step_finished(self, step_id: str, distance_m: float) -> None:
        pass

    def robot_status(self, robot: str, text: str) -> None:
        pass

    def message(self, text: str) -> None:
        pass

    def finish(self) -> None:
        pass


class RichProgress(RunProgress):
    """A live rich display: the run's bar (steps, metres driven, ETA) and one line per robot."""

    def __init__(self, console: Console | None = None) -> None:
        self.console = console or Console(stderr=True)
        self._progress = Progress(
            TextColumn("[bold]{task.description}"),
            BarColumn(),
            MofNCompleteColumn(),
            TextColumn("steps  {task.fields[distance]}"),
            TextColumn("elapsed"), TimeElapsedColumn(),
            TextColumn("ETA"), TimeRemainingColumn(),
            console=self.console,
        )
        self._task: TaskID | None = None
        self._status: dict[str, str] = {}
        self._lock = threading.Lock()
        self._distance_m = 0.0
        self._total_distance_m = 0.0
        self._live: Live | None = None
        self._current = ""

    def _render(self) -> Any:
        table = Table.grid(padding=(0, 2))
        with self._lock:
            for robot, text in sorted(self._status.items()):
                table.add_row(f"[cyan]{robot}", text)
        return Group(self._progress, table)

    def _distance_text(self) -> str:
        return f"{self._distance_m:7.1f} / {self._total_distance_m:.1f} m"

    def start(self, campaign: str, total_steps: int, total_distance_m: float,
              already_done: int = 0) -> None:
        self._total_distance_m = total_distance_m
        self._task = self._progress.add_task(campaign, total=total_steps, completed=already_done,
                                             distance=self._distance_text())
        self._live = Live(get_renderable=self._render, console=self.console,
                          refresh_per_second=4, transient=False)
        self._live.start()

    def step_started(self, step_id: str) -> None:
        self._current = step_id

    def step_finished(self, step_id: str, distance_m: float) -> None:
        self._distance_m += distance_m
        if self._task is not None:
            self._progress.update(self._task, advance=1, distance=self._distance_text())

    def robot_status(self, robot: str, text: str) -> None:
        with self._lock:
            self._status[robot] = f"{self._current:>16}  {text}"

    def message(self, text: str) -> None:
        self.console.print(text)

    def finish(self) -> None:
        if self._live is not None:
            self._live.stop()
            self._live = None
            if not self.console.is_terminal:
                self.console.print()  # the last frame ends without a newline off a terminal
