"""Adaptive extension of a random-pair run (Gonzalez-Ruiz 2012, Algorithm 3,
driven by the campaign runner; docs/references.md#gr).

From a finished or interrupted random-plan run: candidate TX/RX positions every `spacing_m` along
the allowed stretches of the plan's perimeter (forbidden segments and corner margins excluded,
pairs never on the same side), the map estimated from every measurement of the run chain so far
(path loss removed, TV or BCS), the next pair chosen by `daq.mapping.adaptive.select` (rules
`adhoc`: rays through the least-covered cells, `variance`: rays through the most uncertain cells),
driven to and measured by the real runner as a new run in the chain (`resumes: [previous uid]`,
steps `adaptive/NNN`), then re-estimated. Batches of `batch` pairs per run; 1 is fully online.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import scipy.sparse as sp

from daq.campaign.launch import RobotFactory, _execute, _last_poses
from daq.campaign.plans import (
    RobotTarget,
    Step,
    _allowed_intervals,
    bearing_deg,
    perimeter_sides,
    wrap_deg,
)
from daq.campaign.progress import RichProgress, RunProgress
from daq.campaign.runner import RunResult
from daq.campaign.spec import CampaignSpec, RandomPlan, RobotSpec, parse_campaign
from daq.errors import ConfigError
from daq.mapping.adaptive import Candidates, admissible, candidate_pairs, select
from daq.mapping.bcs import bcs_reconstruct
from daq.mapping.grid import Grid
from daq.mapping.pathloss_removal import PathLoss, fit_pathloss, links_from_table
from daq.mapping.reconstruct import Problem, prepare
from daq.mapping.tv import tv_reconstruct
from daq.store.export import journal_table, run_chain
from daq.store.journal import Journal

STEP_PREFIX = "adaptive/"
EXTEND_RULES = ("adhoc", "variance")
ESTIMATORS = ("tv", "bcs")
FREE_SPACE_ETA = 2.0
MATCH_TOLERANCE_M = 0.15  # a measured link this close to a candidate's ends is that candidate


class ExtendError(ConfigError, ValueError):
    """The run cannot be extended; the message says why and what to do."""


@dataclass
class Choice:
    """One chosen pair: its step id, candidate index, positions (m) and rule score."""

    step_id: str
    candidate: int
    tx_xy_m: tuple[float, float]
    rx_xy_m: tuple[float, float]
    score: float
    best_other_score: float | None


@dataclass
class Estimate:
    """The map from the measurements so far: α (dB/m, grid vector), σ² (BCS) and coverage (m)."""

    alpha: np.ndarray
    variance: np.ndarray | None
    coverage_m: np.ndarray
    problem: Problem


@dataclass
class ExtensionResult:
    """The runs made, the pairs chosen, and the last estimate."""

    runs: list[RunResult] = field(default_factory=list)
    choices: list[Choice] = field(default_factory=list)
    estimate: Estimate | None = None
    grid: Grid | None = None

    @property
    def exit_status(self) -> str:
        if not self.runs:
            return "success"
        return self.runs[-1].exit_status or "fail"

    @property
    def run_dir(self) -> Path | None:
        return self.runs[-1].run_dir if self.runs else None


# ---- geometry -----------------------------------------------------------------------------------
def perimeter_positions(spec: CampaignSpec, plan: RandomPlan, spacing_m: float
                        ) -> tuple[np.ndarray, np.ndarray]:
    """(P, 2) candidate positions (m) about `spacing_m` apart inside the allowed stretches, and sides."""
    if spacing_m <= 0:
        raise ExtendError(f"candidate spacing must be > 0 m, got {spacing_m}")
    allowed = _allowed_intervals(plan, spec)
    points: list[tuple[float, float]] = []
    names: list[str] = []
    for name, (a, b) in perimeter_sides(plan.perimeter_m).items():
        u = (b - a) / np.linalg.norm(b - a)
        for s0, s1 in allowed[name]:
            # cell centres of n equal pieces: never on an interval's end (a forbidden segment's)
            n = max(1, math.floor((s1 - s0) / spacing_m + 1e-9))
            for s in s0 + (np.arange(n) + 0.5) * (s1 - s0) / n:
                xy = a + s * u
                points.append((round(float(xy[0]), 4), round(float(xy[1]), 4)))
                names.append(name)
    if len(set(names)) < 2:
        raise ExtendError("fewer than two perimeter sides have allowed positions; no pair is "
                          "admissible (check plan.forbidden_m and plan.margin_m)")
    return np.array(points, dtype=float), np.array(names)


def default_grid(plan: RandomPlan, cell_m: float = 0.1) -> Grid:
    """The plan's perimeter box in square cells of `cell_m` metres."""
    x0, y0, x1, y1 = plan.perimeter_m
    return Grid(max(1, math.ceil((x1 - x0) / cell_m - 1e-9)),
                max(1, math.ceil((y1 - y0) / cell_m - 1e-9)), cell_m, (x0, y0))


def build_candidates(spec: CampaignSpec, grid: Grid, spacing_m: float) -> Candidates:
    """Unordered admissible pairs of perimeter positions (never on the same side), rows of Ψ."""
    plan = spec.plan
    assert isinstance(plan, RandomPlan)
    positions, sides = perimeter_positions(spec, plan, spacing_m)
    return candidate_pairs(positions, sides, grid, exclude_same_side=True)


def measured_used(cands: Candidates, tx_xy_m: np.ndarray, rx_xy_m: np.ndarray,
                  tolerance_m: float = MATCH_TOLERANCE_M) -> np.ndarray:
    """Candidates already measured: a link whose two ends lie within `tolerance_m` of the pair's."""
    used = np.zeros(len(cands), dtype=bool)
    p1 = cands.positions_m[cands.first]
    p2 = cands.positions_m[cands.second]
    for t, r in zip(np.asarray(tx_xy_m, float), np.asarray(rx_xy_m, float), strict=False):
        straight = np.maximum(np.linalg.norm(p1 - t, axis=1), np.linalg.norm(p2 - r, axis=1))
        swapped = np.maximum(np.linalg.norm(p1 - r, axis=1), np.linalg.norm(p2 - t, axis=1))
        used |= np.minimum(straight, swapped) <= tolerance_m
    return used


def measured_ends(table: pd.DataFrame) -> tuple[np.ndarray, np.ndarray]:
    """(M, 2) TX and RX positions (m) of every measured link, lost packets included.

    One link per step (per rounded pose pair without `step_id`): a pair whose every packet was
    lost is measured too (below the receiver's sensitivity) and must not be chosen again.
    """
    cols = ["tx_x_m", "tx_y_m", "rx_x_m", "rx_y_m"]
    df = table[cols].apply(pd.to_numeric, errors="coerce")
    if "step_id" in table.columns and table["step_id"].notna().all():
        keys = table["step_id"].astype(str)
    else:
        keys = (df.round(2).astype(str)).agg("/".join, axis=1)
    ends = df.groupby(keys.to_numpy(), sort=False).mean().dropna()
    xy = ends.to_numpy(dtype=float).reshape(-1, 4)
    return xy[:, :2], xy[:, 2:]


# ---- estimation ---------------------------------------------------------------------------------
def _problem(table: pd.DataFrame, grid: Grid, source: str, eta: float | None) -> Problem:
    """Ψ and ỹ. With too few links missing the grid to fit the path loss, it is fitted on every
    link; if those span too small a range of distances, β alone with η = `eta` (2: free space)."""
    try:
        return prepare(table, grid, eta=eta, source=source)
    except ValueError as exc:
        if "line-of-sight" not in str(exc):
            raise
    links = links_from_table(table, source=source)
    fit = {"weights": links.count, "std_db": links.std_db}
    try:
        pathloss: PathLoss = fit_pathloss(links.distance_m, links.rssi_dbm, eta=eta, **fit)
    except ValueError:
        pathloss = fit_pathloss(links.distance_m, links.rssi_dbm, eta=FREE_SPACE_ETA, **fit)
    return prepare(table, grid, pathloss=pathloss, sigma0_db=pathloss.sigma_db, source=source)


def estimate_map(table: pd.DataFrame, grid: Grid, estimator: str, *,
                 warm: np.ndarray | None = None, source: str = "<run>",
                 eta: float | None = None) -> Estimate:
    """α (dB/m) on `grid` from a measurement table: TV (warm-started) or BCS (with σ²)."""
    if estimator not in ESTIMATORS:
        raise ExtendError(f"estimator must be one of {list(ESTIMATORS)}, got {estimator!r}")
    problem = _problem(table, grid, source, eta)
    coverage = np.asarray(problem.psi.sum(axis=0)).ravel()
    if estimator == "tv":
        eps = max(problem.eps, 1e-9 * float(np.linalg.norm(problem.y_db)))
        res = tv_reconstruct(problem.psi, problem.y_db, grid.shape, eps=eps, x0=warm)
        return Estimate(np.asarray(res.alpha).ravel(), None, coverage, problem)
    b = bcs_reconstruct(problem.psi, problem.y_db, grid, zeta_m=2.0 * grid.cell_m,
                        sigma0_init=max(problem.sigma0_db, 1e-3))
    return Estimate(np.asarray(b.alpha).ravel(), np.asarray(b.variance).ravel(), coverage,
                    problem)


def choose(rule: str, cands: Candidates, used: np.ndarray, est: Estimate, grid: Grid,
           count: int, rng: np.random.Generator) -> list[tuple[int, float, float | None]]:
    """`count` candidate indices by `rule`, with their score and the best other admissible one.

    Within a batch the coverage grows with each chosen ray; the variance stays that of `est`.
    """
    used = used.copy()
    coverage = est.coverage_m.copy()
    out: list[tuple[int, float, float | None]] = []
    for _ in range(count):
        ok = admissible(cands, used=used)
        k = select(rule, cands, ok, coverage_m=coverage, variance=est.variance,
                   cell_m=grid.cell_m, rng=rng)
        scores = rule_scores(rule, cands.rows, coverage, est.variance, grid.cell_m)
        others = scores[ok & (np.arange(len(cands)) != k)]
        out.append((k, float(scores[k]), float(others.max()) if others.size else None))
        used[k] = True
        coverage = coverage + np.asarray(cands.rows[k].toarray()).ravel()
    return out


def rule_scores(rule: str, rows: sp.csr_matrix, coverage_m: np.ndarray,
                variance: np.ndarray | None, cell_m: float) -> np.ndarray:
    """Every candidate's score under `rule` (larger is chosen first)."""
    from daq.mapping.adaptive import score_adhoc, score_variance

    if rule == "adhoc":
        return score_adhoc(rows, coverage_m, cell_m)
    if variance is None:
        raise ExtendError("the variance rule needs the BCS estimator (--estimator bcs)")
    return score_variance(rows, variance)


# ---- steps --------------------------------------------------------------------------------------
def _target(robot: RobotSpec, xy: tuple[float, float], bearing: float) -> RobotTarget:
    """As the random plan aims: servo centred, body turned so the antenna faces `bearing`."""
    if robot.servo is not None and robot.antenna.beamwidth_deg < 360:
        centre = (robot.servo.min_deg + robot.servo.max_deg) / 2
        heading = wrap_deg(bearing - centre - robot.servo.mount_yaw_deg)
        return RobotTarget(robot.name, xy, None, heading, bearing, centre)
    return RobotTarget(robot.name, xy, None, bearing, bearing, None)


def pair_step(spec: CampaignSpec, cands: Candidates, k: int, step_id: str, index: int,
              poses: dict[str, tuple[float, float, float]], meta: dict[str, Any]) -> Step:
    """The step measuring candidate `k`; TX takes the end that keeps both robots' walks short."""
    tx, rx = spec.tx_robot, spec.rx_robot
    assert tx is not None
    a = tuple(float(v) for v in cands.positions_m[cands.first[k]])
    b = tuple(float(v) for v in cands.positions_m[cands.second[k]])
    side_a, side_b = str(cands.sides[cands.first[k]]), str(cands.sides[cands.second[k]])
    here_tx = poses.get(tx.name, (*tx.start_xy_m, 0.0))[:2]
    here_rx = poses.get(rx.name, (*rx.start_xy_m, 0.0))[:2]
    if math.dist(here_tx, b) + math.dist(here_rx, a) < math.dist(here_tx, a) + math.dist(here_rx, b):
        a, b, side_a, side_b = b, a, side_b, side_a
    t_xy, r_xy = (a[0], a[1]), (b[0], b[1])
    b_tx = bearing_deg(t_xy, r_xy)
    targets = (_target(tx, t_xy, b_tx), _target(rx, r_xy, wrap_deg(b_tx + 180.0)))
    return Step(step_id, index, "stationary", targets,
                {**meta, "tx_side": side_a, "rx_side": side_b, "candidate": int(k)})


class _PlannedProgress(RichProgress):
    """The live display of an online run: its bar counts the pairs to add, not the steps known
    when the run started (one)."""

    def __init__(self, planned_steps: int) -> None:
        super().__init__()
        self.planned_steps = planned_steps

    def start(self, campaign: str, total_steps: int, total_distance_m: float,
              already_done: int = 0) -> None:
        super().start(campaign, max(total_steps, self.planned_steps), total_distance_m,
                      already_done)


# ---- the chain ----------------------------------------------------------------------------------
def _latest(run_dir: Path) -> tuple[list[Journal], Journal]:
    chain = run_chain(run_dir)
    latest = chain[-1]
    root = run_dir.resolve().parent
    for other in root.iterdir():
        journal = other / "journal.jsonl"
        if other.resolve() == run_dir.resolve() or not journal.is_file():
            continue
        with journal.open(encoding="utf-8") as f:
            first = f.readline()
        if f'"{latest.uid}"' in first and '"resumes"' in first:
            try:
                start = json.loads(first)
            except ValueError:
                continue
            if latest.uid in start.get("resumes", []):
                raise ExtendError(f"{run_dir} was already continued by {other.name}; "
                                  f"extend that run instead")
    return chain, latest


def _spec_of(latest: Journal) -> tuple[CampaignSpec, str]:
    start = latest.start
    campaign_file = start.get("campaign_file") or str(latest.path.parent / "campaign.yaml")
    spec = parse_campaign(start["campaign_yaml"], source=campaign_file,
                          base_dir=Path(campaign_file).parent)
    if not isinstance(spec.plan, RandomPlan):
        raise ExtendError(f"{latest.path.parent}: campaign {spec.name!r} has a "
                          f"{spec.plan.kind} plan; only random-plan runs can be extended")
    if spec.tx_robot is None:
        raise ExtendError(f"{latest.path.parent}: the campaign has no tx robot to move")
    return spec, campaign_file


def _done_adaptive(chain: list[Journal]) -> set[str]:
    return {s for j in chain for s in j.done_step_ids() if s.startswith(STEP_PREFIX)}


def extend_run(run_dir: str | Path, n_pairs: int, *, rule: str = "adhoc",
               estimator: str | None = None, batch: int = 1, grid: Grid | None = None,
               spacing_m: float = 0.5, sim: bool | None = None, time_scale: float | None = None,
               seed: int = 0, eta: float | None = None, progress: bool | RunProgress = True, handle_signals: bool = True,
               robot_factory: RobotFactory | None = None) -> ExtensionResult:
    """Add `n_pairs` adaptively chosen pairs to the run chain ending at `run_dir`.

    With `batch` 1 one new run resumes `run_dir` and the runner asks for each next pair after
    the previous step_done (re-estimated from the whole chain, this run included); otherwise
    each batch of `batch` pairs is one new run resuming the previous one. Stops early if a run
    does not succeed.
    """
    if rule not in EXTEND_RULES:
        raise ExtendError(f"unknown rule {rule!r}: choose one of {list(EXTEND_RULES)}")
    estimator = estimator or ("bcs" if rule == "variance" else "tv")
    if estimator not in ESTIMATORS:
        raise ExtendError(f"estimator must be one of {list(ESTIMATORS)}, got {estimator!r}")
    if rule == "variance" and estimator != "bcs":
        raise ExtendError("the variance rule needs the BCS posterior variance: use --estimator bcs")
    if n_pairs < 1 or batch < 1:
        raise ExtendError(f"--pairs and --batch must be >= 1, got {n_pairs} and {batch}")
    run_dir = Path(run_dir)
    chain, latest = _latest(run_dir)
    spec, campaign_file = _spec_of(latest)
    assert isinstance(spec.plan, RandomPlan)
    grid = grid or default_grid(spec.plan)
    cands = build_candidates(spec, grid, spacing_m)
    start = latest.start
    use_sim = bool(start.get("sim", False)) if sim is None else sim
    scale = float(start.get("time_scale", 1.0)) if time_scale is None else time_scale
    rng = np.random.default_rng(seed)
    result = ExtensionResult(grid=grid)
    warm: list[np.ndarray] = []

    def plan_batch(current: Path, count: int, first_index: int) -> list[Step]:
        """Estimate from the chain ending at `current`, choose `count` pairs, make their steps."""
        chain_now = run_chain(current)
        table = journal_table(current)
        est = estimate_map(table, grid, estimator,
                           warm=warm[-1] if warm else None, source=str(current), eta=eta)
        warm[:] = [est.alpha]
        result.estimate = est
        tx_xy, rx_xy = measured_ends(table)
        used = measured_used(cands, tx_xy, rx_xy)
        done = _done_adaptive(chain_now)
        poses = _last_poses(chain_now)
        steps: list[Step] = []
        for i, (k, score, other) in enumerate(choose(rule, cands, used, est, grid, count, rng)):
            step_id = f"{STEP_PREFIX}{len(done) + i:03d}"
            step = pair_step(spec, cands, k, step_id, first_index + i, poses,
                             {"rule": rule, "estimator": estimator, "score": score})
            steps.append(step)
            tx_t, rx_t = step.targets
            poses = {tx_t.robot: (*tx_t.start_xy_m, tx_t.heading_deg),
                     rx_t.robot: (*rx_t.start_xy_m, rx_t.heading_deg)}
            result.choices.append(Choice(step_id, k, tx_t.start_xy_m, rx_t.start_xy_m,
                                         score, other))
        return steps

    def execute(steps: list[Step], next_step: Any = None) -> RunResult:
        return _execute(spec, current.parent, sim=use_sim, time_scale=scale,
                        seed=start.get("seed"), progress=progress,
                        notes=f"adaptive extension ({rule}, {estimator}) of {chain[-1].uid}",
                        campaign_file=campaign_file, resumes=[chain[-1].uid],
                        start_poses=_last_poses(chain), handle_signals=handle_signals,
                        robot_factory=robot_factory, steps=steps, next_step=next_step)

    current = latest.path.parent
    if batch == 1:
        # fully online: one run; after each step_done the runner asks for the next pair
        made = [0]

        def next_step(run_now: Path) -> Step | None:
            if made[0] >= n_pairs:
                return None
            made[0] += 1
            return plan_batch(run_now, 1, made[0] - 1)[0]

        made[0] = 1
        if progress is True:
            progress = _PlannedProgress(n_pairs)
        run = execute(plan_batch(current, 1, 0), next_step)
        result.runs.append(run)
        current = run.run_dir
    else:
        added = 0
        while added < n_pairs:
            steps = plan_batch(current, min(batch, n_pairs - added), 0)
            run = execute(steps)
            result.runs.append(run)
            if run.exit_status != "success":
                return result
            added += len(steps)
            current = run.run_dir
            chain = run_chain(current)
    if result.exit_status == "success":
        result.estimate = estimate_map(journal_table(current), grid, estimator,
                                       warm=warm[-1] if warm else None, source=str(current),
                                       eta=eta)
    return result


def extension_summary(result: ExtensionResult) -> dict[str, Any]:
    """JSON-ready: runs, chosen pairs, final estimate size."""
    est = result.estimate
    return {
        "exit_status": result.exit_status,
        "run_dir": str(result.run_dir) if result.run_dir else None,
        "runs": [{"uid": r.uid, "exit_status": r.exit_status, "reason": r.reason,
                  "steps_done": r.steps_done, "rssi_samples": r.n_rssi} for r in result.runs],
        "pairs": [{"step_id": c.step_id, "tx_xy_m": list(c.tx_xy_m), "rx_xy_m": list(c.rx_xy_m),
                   "score": c.score, "best_other_score": c.best_other_score}
                  for c in result.choices],
        "grid": result.grid.to_dict() if result.grid else None,
        "links": int(est.problem.psi.shape[0]) if est else 0,
        "alpha_max_db_m": float(np.max(est.alpha)) if est else None,
    }


__all__ = ["Choice", "Estimate", "ExtendError", "ExtensionResult", "build_candidates", "choose",
           "default_grid", "estimate_map", "extend_run", "extension_summary", "measured_ends",
           "measured_used",
           "pair_step", "perimeter_positions", "rule_scores"]
