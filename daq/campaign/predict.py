"""Campaign planning by simulation: what a plan will tell about the channel before it is driven.

`simulate_once(...)` runs one seeded simulated campaign (virtual time, the real drivers and
runner, in a temporary folder), analyses its table and returns the channel estimates (η,
β, shadowing σ at the Xc window, Xc, Nakagami m). `predict(...)` runs `repeats` of them as
Dask tasks (`daq.scale`) and summarises each estimate over the repeats: mean, spread (standard
deviation) and the central 95 % interval a single campaign's estimate falls in, against the
channel model's truth. With `routes`, the same is done for plans cut to the first k routes, to
show where more routes stop narrowing the interval.

Every repeat's randomness comes from its own seed, so the result does not depend on how many
workers ran it or in which order.
"""

from __future__ import annotations

import math
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from daq.errors import ConfigError

ESTIMATES = ("eta", "beta_db", "sigma_db", "xc_m", "nakagami_m")
"""The estimates predicted, with their units in the names."""

INTERVAL = (2.5, 97.5)  # percentiles of the central 95 % interval over repeats


class PredictError(ConfigError, ValueError):
    """A plan that cannot be simulated as asked (no --sim channel, a route count out of range)."""


@dataclass(frozen=True)
class RepeatTask:
    """One simulated campaign: the campaign text, where its relative paths resolve, a seed, and
    how many of its routes to keep (None: all)."""

    campaign_yaml: str
    source: str
    base_dir: str
    seed: int
    routes: int | None = None


def _cut_routes(spec: Any, routes: int | None) -> Any:
    if routes is None:
        return spec
    from dataclasses import replace

    from daq.campaign.spec import SurveyPlan

    if not isinstance(spec.plan, SurveyPlan):
        raise PredictError(f"{spec.source}: --routes needs a survey plan, not {spec.plan.kind}")
    if not 1 <= routes <= len(spec.plan.routes):
        raise PredictError(f"{spec.source}: --routes {routes} is outside 1..{len(spec.plan.routes)}")
    return replace(spec, plan=replace(spec.plan, routes=spec.plan.routes[:routes]))


def simulate_once(task: RepeatTask) -> dict[str, Any]:
    """Run one seeded simulated campaign and return its estimates (NaN where a fit failed)."""
    from daq.analysis.errors import AnalysisError
    from daq.analysis.pipeline import AnalysisConfig, analyze_table
    from daq.campaign.launch import _execute
    from daq.campaign.progress import RunProgress
    from daq.campaign.spec import parse_campaign
    from daq.store.export import journal_table

    spec = _cut_routes(parse_campaign(task.campaign_yaml, source=task.source,
                                      base_dir=task.base_dir), task.routes)
    out: dict[str, Any] = {"seed": task.seed, "routes": task.routes, **{k: math.nan for k in ESTIMATES}}
    with tempfile.TemporaryDirectory(prefix="daq-predict-") as tmp:
        result = _execute(spec, tmp, sim=True, time_scale=1.0, seed=task.seed,
                          progress=RunProgress(), notes="daq campaign simulate",
                          campaign_file=str(Path(task.base_dir) / Path(task.source).name),
                          handle_signals=False)
        out.update(exit_status=result.exit_status, reason=result.reason,
                   steps_done=result.steps_done, steps_planned=result.steps_planned)
        if result.exit_status != "success":
            return out
        table = journal_table(result.run_dir)
    out["n_samples"] = int(len(table))
    out["lost_fraction"] = float(table["rssi_dbm"].isna().mean()) if len(table) else math.nan
    config = AnalysisConfig(n_boot=0, xc_boot=0, gof_boot=0, dual_slope=False, seed=task.seed)
    try:
        analysis = analyze_table(table, config, provenance={"source": "daq campaign simulate"})
    except AnalysisError as exc:
        out["analysis_error"] = str(exc)
        return out
    pooled = analysis.pooled
    if pooled.path_loss is not None:
        out["eta"] = float(pooled.path_loss.eta)
        out["beta_db"] = float(pooled.path_loss.beta_db)
    xc_window = [s for s in pooled.shadowing if s.window_lambda == config.xc_window_lambda]
    if xc_window:
        out["sigma_db"] = float(xc_window[0].sigma_db)
    if pooled.gudmundson is not None:
        out["xc_m"] = float(pooled.gudmundson.xc_m)
    if pooled.fading_all is not None:
        out["nakagami_m"] = float(pooled.fading_all.m)
    return out


def summarize(rows: list[dict[str, Any]]) -> dict[str, dict[str, float]]:
    """Per estimate over repeats: n, mean, std, the central 95 % interval and its width."""
    out: dict[str, dict[str, float]] = {}
    for key in ESTIMATES:
        values = np.array([r[key] for r in rows if r.get("exit_status") == "success"], float)
        values = values[np.isfinite(values)]
        if len(values) == 0:
            out[key] = {"n": 0}
            continue
        lo, hi = np.percentile(values, INTERVAL)
        out[key] = {"n": int(len(values)), "mean": float(values.mean()),
                    "std": float(values.std(ddof=1)) if len(values) > 1 else math.nan,
                    "interval_lo": float(lo), "interval_hi": float(hi),
                    "interval_width": float(hi - lo)}
    return out


def truth_of(spec: Any) -> dict[str, float | None]:
    """The channel model's parameters, as the estimates name them (None: not set)."""
    channel = spec.sim.channel or {}
    shadowing = channel.get("shadowing") or {}
    fading = channel.get("fading") or {}
    return {"eta": channel.get("eta"), "beta_db": channel.get("beta_dbm"),
            "sigma_db": shadowing.get("sigma_db"), "xc_m": shadowing.get("xc_m"),
            "nakagami_m": fading.get("nakagami_m")}


def levelling_off(route_counts: list[int], widths: list[float], *, gain: float = 0.1) -> int | None:
    """The smallest route count after which adding routes narrows the interval by less than
    `gain` (relative) per step of the study; None when it still improves at the last one."""
    for i in range(len(route_counts) - 1):
        a, b = widths[i], widths[i + 1]
        if math.isfinite(a) and math.isfinite(b) and a > 0 and (a - b) / a < gain:
            return route_counts[i]
    return None


def predict(campaign: str | Path, *, repeats: int, seed: int | None = None,
            routes: list[int] | None = None, scheduler: str | None = None,
            workers: int | None = None, progress: bool | None = None) -> dict[str, Any]:
    """`repeats` seeded simulated runs of `campaign` (for each route count in `routes`, or the
    whole plan) as Dask tasks; the summary, every repeat's estimates and the truth."""
    from daq.campaign.spec import load_campaign
    from daq.scale import dask_client, map_tasks

    if repeats < 2:
        raise PredictError(f"--repeat must be >= 2 to show a spread, got {repeats}")
    path = Path(campaign)
    spec = load_campaign(path)
    if not spec.sim.channel:
        raise PredictError(f"{path}: the campaign has no sim.channel: nothing to predict from")
    counts: list[int | None] = list(routes) if routes else [None]
    for k in counts:
        _cut_routes(spec, k)  # fail here, not on the workers
    seed0 = spec.sim.seed if seed is None else seed
    tasks = [RepeatTask(spec.yaml_text, path.name, str(path.parent.resolve()), seed0 + i, k)
             for k in counts for i in range(repeats)]
    with dask_client(scheduler, workers) as client:
        rows = map_tasks(client, simulate_once, tasks, progress=progress,
                         description="simulated campaigns", key_prefix="simulate-campaign")
    by_count: list[dict[str, Any]] = []
    for k in counts:
        mine = [r for r in rows if r["routes"] == k]
        by_count.append({"routes": k if k is not None else _n_routes(spec), "cut": k,
                         "summary": summarize(mine),
                         "failed": sum(r.get("exit_status") != "success" for r in mine)})
    out: dict[str, Any] = {"campaign": spec.name, "file": str(path), "repeats": repeats,
                           "seeds": [seed0 + i for i in range(repeats)], "truth": truth_of(spec),
                           "interval_percentiles": list(INTERVAL), "plans": by_count, "rows": rows}
    if routes and len(routes) > 1:
        out["levelling_off"] = {
            key: levelling_off([p["routes"] for p in by_count],
                               [p["summary"][key].get("interval_width", math.nan) for p in by_count])
            for key in ESTIMATES}
    return out


def _n_routes(spec: Any) -> int | None:
    plan_routes = getattr(spec.plan, "routes", None)
    return len(plan_routes) if plan_routes is not None else None


def plot_prediction(prediction: dict[str, Any], path: str | Path) -> None:
    """The repeats' estimates per parameter (one column per plan) against the truth."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plans = prediction["plans"]
    truth = prediction["truth"]
    labels = {"eta": "η", "beta_db": "β (dBm)", "sigma_db": "σ (dB)", "xc_m": "Xc (m)",
              "nakagami_m": "Nakagami m"}
    fig, axes = plt.subplots(1, len(ESTIMATES), figsize=(3.2 * len(ESTIMATES), 3.6),
                             constrained_layout=True)
    xs = [p["routes"] for p in plans]
    for ax, key in zip(axes, ESTIMATES, strict=False):
        for x, plan in zip(xs, plans, strict=False):
            vals = [r[key] for r in prediction["rows"]
                    if r["routes"] == plan["cut"] and r.get("exit_status") == "success"]
            ax.plot([x] * len(vals), vals, "o", color="0.6", ms=3)
            s = plan["summary"][key]
            if s.get("n"):
                ax.errorbar([x], [s["mean"]], yerr=[[s["mean"] - s["interval_lo"]],
                                                    [s["interval_hi"] - s["mean"]]],
                            fmt="s", color="C0", capsize=4)
        if truth.get(key) is not None:
            ax.axhline(float(truth[key]), color="C3", lw=1, ls="--", label="truth")
        ax.set_title(labels[key], fontsize=11)
        ax.set_xticks([x for x in xs if x is not None])
        ax.set_xlabel("routes")
        ax.tick_params(labelsize=9)
    axes[0].legend(fontsize=9)
    fig.suptitle(f"{prediction['campaign']}: {prediction['repeats']} simulated campaigns per plan "
                 f"(95 % interval)", fontsize=11)
    fig.savefig(path, dpi=110)
    plt.close(fig)
