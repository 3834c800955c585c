"""What every benchmark here shares: checks of its result, goals with measured values and ratios,
CPU time beside wall time, the machine and its load, one JSON file, one exit code.

A benchmark creates `Bench(name)`, times its cases with `timed`, records `check(...)` for every
verification of the output (decoded fields, recovered parameters, a completed run, a matrix equal
to a reference) and `goal(...)` for every target, then returns `bench.finish()` from `main`:
exit 1 when a check failed (the result is wrong, whatever its speed), 2 with `--check` when a
goal was missed, else 0. `make bench-check` runs every benchmark with `--check`.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, TypeVar

RESULTS = Path(__file__).resolve().parent / "results"
T = TypeVar("T")


@dataclass
class Goal:
    """A target: `measured` against `goal` in `unit`; ratio >= 1 means met."""

    name: str
    measured: float
    goal: float
    unit: str
    higher_is_better: bool
    peer: str | None = None  # what the goal is, when it is another tool's figure

    @property
    def ratio(self) -> float:
        if self.higher_is_better:
            return self.measured / self.goal if self.goal else float("inf")
        return self.goal / self.measured if self.measured > 0 else float("inf")

    @property
    def met(self) -> bool:
        return self.ratio >= 1.0


@dataclass
class Check:
    name: str
    ok: bool
    detail: str = ""


@dataclass
class Timing:
    """Medians over repeats: wall and process CPU seconds."""

    wall_s: float
    cpu_s: float
    walls_s: list[float] = field(default_factory=list)
    cpus_s: list[float] = field(default_factory=list)


def timed(fn: Callable[[], T], repeats: int = 1) -> tuple[T, Timing]:
    """Run `fn` `repeats` times; its last result and the median wall and CPU time."""
    walls, cpus = [], []
    result: Any = None
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        result = fn()
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    return result, Timing(statistics.median(walls), statistics.median(cpus), walls, cpus)


def arguments(description: str | None, **extra: Any) -> argparse.ArgumentParser:
    """The common command line: --check (exit 2 on a missed goal) and --quick."""
    parser = argparse.ArgumentParser(description=description,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--check", action="store_true", help="exit 2 when a goal is missed")
    parser.add_argument("--quick", action="store_true", help="a smaller run (smoke test)")
    for flag, kwargs in extra.items():
        parser.add_argument(f"--{flag.replace('_', '-')}", **kwargs)
    return parser


class Bench:
    """One benchmark run: checks, goals, extra results, printed and written as JSON."""

    def __init__(self, name: str, args: argparse.Namespace | None = None) -> None:
        self.name = name
        self.args = args
        self.checks: list[Check] = []
        self.goals: list[Goal] = []
        self.results: dict[str, Any] = {}
        self.load_before = os.getloadavg()
        self._cpu0 = time.process_time()
        print(f"== {name}: load average {self._load(self.load_before)} (1/5/15 min) on "
              f"{os.cpu_count()} cores")

    @staticmethod
    def _load(load: tuple[float, float, float]) -> str:
        return " ".join(f"{x:.2f}" for x in load)

    def check(self, name: str, ok: bool, detail: str = "") -> bool:
        """Record a verification of the result; a failed one makes the benchmark fail."""
        self.checks.append(Check(name, bool(ok), detail))
        if not ok:
            print(f"  CHECK FAILED: {name}{': ' + detail if detail else ''}")
        return bool(ok)

    def goal(self, name: str, measured: float, goal: float, unit: str, *,
             higher_is_better: bool, peer: str | None = None) -> Goal:
        g = Goal(name, float(measured), float(goal), unit, higher_is_better, peer)
        self.goals.append(g)
        return g

    def finish(self, **results: Any) -> int:
        """Print the goals table and checks, write bench/results/NAME.json, return the exit code."""
        self.results.update(results)
        if self.goals:
            width = max(32, *(len(g.name) + 2 for g in self.goals))
            print(f"{'':<{width}}{'goal':>14}{'measured':>12}  {'unit':<12}{'ratio':>7}")
            for g in self.goals:
                sign = ">=" if g.higher_is_better else "<="
                goal = g.peer or f"{sign} {_num(g.goal)}"
                flag = "" if g.met else "  MISSED"
                print(f"{g.name:<{width}}{goal:>14}{_num(g.measured):>12}  {g.unit:<12}"
                      f"{g.ratio:>7.2f}{flag}")
        failed = [c for c in self.checks if not c.ok]
        print(f"  checks: {len(self.checks) - len(failed)} of {len(self.checks)} passed"
              + (f"; FAILED: {', '.join(c.name for c in failed)}" if failed else ""))
        load_after = os.getloadavg()
        print(f"  CPU time of this process {time.process_time() - self._cpu0:.2f} s; "
              f"load average after {self._load(load_after)}")
        RESULTS.mkdir(parents=True, exist_ok=True)
        out = RESULTS / f"{self.name}.json"
        out.write_text(json.dumps({
            "benchmark": self.name, "machine": platform.platform(), "cpus": os.cpu_count(),
            "python": platform.python_version(), "load_average_before": self.load_before,
            "load_average_after": load_after,
            "quick": bool(getattr(self.args, "quick", False)),
            "goals": [{**asdict(g), "ratio": g.ratio, "met": g.met} for g in self.goals],
            "checks": [asdict(c) for c in self.checks],
            "results": self.results,
        }, indent=2, default=_plain) + "\n")
        print(f"  wrote {out.relative_to(RESULTS.parent.parent)}")
        if failed:
            return 1
        if getattr(self.args, "check", False) and not all(g.met for g in self.goals):
            return 2
        return 0


def _num(x: float) -> str:
    """A figure for the table: thousands separators for large values, 4 significant digits."""
    if abs(x) >= 10_000:
        return f"{x:,.0f}"
    return f"{x:.4g}"


def _plain(value: Any) -> Any:
    if hasattr(value, "item"):
        return value.item()
    if hasattr(value, "tolist"):
        return value.tolist()
    return str(value)


def main_exit(code: int) -> None:
    sys.exit(code)
