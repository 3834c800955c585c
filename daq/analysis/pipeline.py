"""Run every channel fit on a measurement table, per group and pooled, collecting per-fit errors
so that one failed fit never hides the others. Units as in the fit modules (m, dB, dBm)."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, replace
from functools import partial
from typing import Any, TypeVar

import numpy as np
import pandas as pd

from daq.analysis.antennas import AntennaFit, compare_antennas
from daq.analysis.errors import AnalysisError
from daq.analysis.fading import (
    FadingFit,
    fading_block_sums,
    fit_fading,
    leakage_corrected_m,
    stationary_sections,
)
from daq.analysis.geometry import (
    heights_known,
    link_distance_m,
    table_carrier_mhz,
    wavelength_m,
)
from daq.analysis.gudmundson import GudmundsonFit, fit_gudmundson, total_route_length_m
from daq.analysis.local_mean import LocalMean, db_to_linear, iter_local_means, local_mean
from daq.analysis.pathloss import (
    DualSlopeFit,
    PathLossFit,
    bootstrap_break_ci,
    bootstrap_path_loss,
    fit_dual_slope,
    fit_path_loss,
    fit_path_loss_tobit,
    route_blocks,
    select_dual_slope,
)
from daq.analysis.sentinels import not_heard
from daq.analysis.shadowing import ShadowingFit, fit_shadowing
from daq.store import schema

REQUIRED = schema.required_columns()
POSITION_COLUMNS = schema.position_columns()
LINK_COLUMNS = ("tx_id", "rx_id")
T = TypeVar("T")


@dataclass(frozen=True)
class AnalysisConfig:
    """Every knob of the analysis; all of it is printed in the report header and the JSON."""

    windows_lambda: tuple[float, ...] = (0.4, 1.0, 10.0)
    carrier_mhz: float | None = None  # None: median `channel_mhz`, else 2400 MHz
    d0_m: float = 1.0
    d_min_m: float = 1.0
    min_decades: float = 0.7
    weights: str | None = None
    censoring: str = "none"  # "none" | "tobit"
    sensitivity_dbm: float | None = None  # None with tobit: inferred as the lowest RSSI seen
    loss_model: str = "missing"  # "missing" | "censored" (lost packets = below sensitivity)
    dual_slope: bool = True
    n_boot: int = 1000
    block_m: float | None = None  # None: max(5·Xc, 2 m)
    seed: int = 0
    xc_window_lambda: float = 10.0
    bin_m: float = 0.1
    h_max_m: float | None = None
    min_pairs: int = 100
    rho_min: float = 0.3
    xc_boot: int = 200
    fading_window_lambda: float = 10.0
    max_heading_change_deg: float | None = 15.0
    min_section_samples: int = 50
    gof_boot: int = 200
    gof_boot_max_n: int = 20_000
    min_samples: int = 10
    tx_z_m: float | None = None
    rx_z_m: float | None = None
    by: tuple[str, ...] = ()
    not_heard_dbm: tuple[float, ...] = ()  # RSSI values that mean "not heard" (sentinels)
    rssi_floor_dbm: float = -150.0  # values below are sentinels, not power
    detect_sentinels: bool = True  # an implausible spike at the table minimum is a sentinel
    pool_chains: bool = False  # True: also fit all receive chains pooled (one β per link)
    min_positions: int = 2  # median distinct positions per window below which σ_W is not given
    min_fading_positions: int = 10  # same for the fading window (independent positions, λ/2)

    def __post_init__(self) -> None:
        checks = [
            (self.n_boot >= 0, f"n_boot must be >= 0, got {self.n_boot}"),
            (self.xc_boot >= 0, f"xc_boot must be >= 0, got {self.xc_boot}"),
            (self.gof_boot >= 0, f"gof_boot must be >= 0, got {self.gof_boot}"),
            (math.isfinite(self.d_min_m) and self.d_min_m >= 0,
             f"d_min_m must be a distance >= 0 m, got {self.d_min_m}"),
            (math.isfinite(self.d0_m) and self.d0_m > 0, f"d0_m must be > 0 m, got {self.d0_m}"),
            (self.carrier_mhz is None or (math.isfinite(self.carrier_mhz)
                                          and self.carrier_mhz > 0),
             f"carrier_mhz must be > 0 MHz, got {self.carrier_mhz}"),
            (math.isfinite(self.fading_window_lambda) and self.fading_window_lambda > 0,
             f"fading_window_lambda must be > 0, got {self.fading_window_lambda}"),
            (math.isfinite(self.xc_window_lambda) and self.xc_window_lambda > 0,
             f"xc_window_lambda must be > 0, got {self.xc_window_lambda}"),
            (math.isfinite(self.bin_m) and self.bin_m > 0, f"bin_m must be > 0 m, got {self.bin_m}"),
            (self.block_m is None or (math.isfinite(self.block_m) and self.block_m > 0),
             f"block_m must be > 0 m, got {self.block_m}"),
            (self.min_samples >= 1, f"min_samples must be >= 1, got {self.min_samples}"),
            (self.sensitivity_dbm is None or math.isfinite(self.sensitivity_dbm),
             f"sensitivity_dbm must be finite, got {self.sensitivity_dbm}"),
            (all(math.isfinite(v) for v in self.not_heard_dbm),
             f"not_heard_dbm must be finite, got {self.not_heard_dbm}"),
        ]
        for ok, message in checks:
            if not ok:
                raise ValueError(message)
        if self.censoring not in ("none", "tobit"):
            raise ValueError(f"censoring must be 'none' or 'tobit', got {self.censoring!r}")
        if self.loss_model not in ("missing", "censored"):
            raise ValueError(f"loss_model must be 'missing' or 'censored', got {self.loss_model!r}")
        if not self.windows_lambda or any(not w > 0 for w in self.windows_lambda):
            raise ValueError(f"windows_lambda must be positive, got {self.windows_lambda!r}")


@dataclass(frozen=True)
class GroupResult:
    """All fits of one group of rows (a link, a route, or everything pooled)."""

    label: dict[str, str]
    n_rows: int
    path_loss: PathLossFit | None
    dual_slope: DualSlopeFit | None
    shadowing: tuple[ShadowingFit, ...]
    gudmundson: GudmundsonFit | None
    fading: tuple[FadingFit, ...]
    fading_all: FadingFit | None
    antennas: tuple[AntennaFit, ...]
    errors: dict[str, str]
    warnings: tuple[str, ...]
    wavelength_m: float
    frame: pd.DataFrame = field(repr=False, compare=False)
    names: dict[str, tuple[str, ...]] = field(default_factory=dict, repr=False, compare=False)

    def route_names(self) -> np.ndarray:
        """Route label per row of `frame`."""
        labels = np.asarray(self.names.get("_route", ("all",)), dtype=object)
        return labels[self.frame["_route"].to_numpy()]

    def to_dict(self) -> dict[str, Any]:
        return {
            "group": dict(self.label),
            "n_rows": self.n_rows,
            "wavelength_m": self.wavelength_m,
            "path_loss": self.path_loss.to_dict() if self.path_loss else None,
            "dual_slope": asdict(self.dual_slope) if self.dual_slope else None,
            "shadowing": [s.to_dict() for s in self.shadowing],
            "gudmundson": self.gudmundson.to_dict() if self.gudmundson else None,
            "fading": [f.to_dict() for f in self.fading],
            "fading_all": self.fading_all.to_dict() if self.fading_all else None,
            "antennas": [a.to_dict() for a in self.antennas],
            "errors": dict(self.errors),
            "warnings": list(self.warnings),
        }


@dataclass(frozen=True)
class AnalysisResult:
    """The pooled result (top level), one result per group, the configuration and provenance."""

    pooled: GroupResult
    groups: tuple[GroupResult, ...]
    config: AnalysisConfig
    data: dict[str, Any]
    provenance: dict[str, Any]
    truth: dict[str, Any] | None = None  # a simulated run's channel parameters

    def to_dict(self) -> dict[str, Any]:
        out = self.pooled.to_dict()
        out.pop("group")
        out["groups"] = [g.to_dict() for g in self.groups]
        out["config"] = asdict(self.config)
        out["data"] = dict(self.data)
        out["provenance"] = dict(self.provenance)
        out["truth"] = dict(self.truth) if self.truth else None
        if self.truth:
            out["truth_comparison"] = truth_rows(self.pooled, self.truth, self.config)
            for doc, g in zip(out["groups"], self.groups, strict=True):
                doc["truth_comparison"] = truth_rows(g, self.truth, self.config)
        out["deprecations"] = {
            "beta_db": "path_loss.beta_db (and ci.beta_db) hold dBm and are renamed beta_dbm; "
                       "the old key is kept for one release"}
        return json_safe(out)


def truth_rows(g: GroupResult, truth: dict[str, Any], config: AnalysisConfig
               ) -> list[dict[str, Any]]:
    """Each estimate beside the simulator's truth: parameter, truth, estimate, its 95 % CI and
    whether the CI covers the truth (None without a CI)."""
    rows: list[dict[str, Any]] = []

    def add(name: str, estimate: float | None, ci: Sequence[float] | None,
            what: str) -> None:
        true = truth.get(name)
        if true is None or estimate is None:
            return
        covered = None if not ci else bool(ci[0] <= true <= ci[1])
        rows.append({"parameter": name, "truth": true, "estimate": estimate,
                     "ci": list(ci) if ci else None, "covered": covered, "estimate_of": what})

    pl = g.path_loss
    if pl is not None:
        add("beta_dbm", pl.beta_db, pl.ci.get("beta_db"), f"path loss ({pl.method})")
        add("eta", pl.eta, pl.ci.get("eta"), f"path loss ({pl.method})")
    sh = [x for x in g.shadowing if x.window_lambda == config.xc_window_lambda]
    if sh:
        add("sigma_db", sh[0].sigma_db, None, f"σ_W at {sh[0].window_lambda:g}λ")
    if g.gudmundson is not None:
        add("xc_m", g.gudmundson.xc_m, g.gudmundson.ci, "log-fit")
    f = g.fading_all
    if f is not None:
        if f.m_leakage_corrected is not None:
            add("nakagami_m", f.m_leakage_corrected, f.m_leakage_ci, "leakage-corrected m̂")
        else:
            add("nakagami_m", f.m, f.m_ci, "m̂ (MLE)")
    if g.dual_slope is not None and "dual_slope" in truth:
        rows.append({"parameter": "dual_slope", "truth": bool(truth["dual_slope"]),
                     "estimate": bool(g.dual_slope.selected), "ci": None,
                     "covered": bool(g.dual_slope.selected) == bool(truth["dual_slope"]),
                     "estimate_of": "selected"})
    return rows


def json_safe(value: Any) -> Any:
    """Plain JSON types: NaN/inf become None, numpy scalars and arrays become Python values."""
    if isinstance(value, dict):
        return {str(k): json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_safe(v) for v in value]
    if isinstance(value, np.ndarray):
        return [json_safe(v) for v in value.tolist()]
    if isinstance(value, np.bool_ | bool):
        return bool(value)
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, float | np.floating):
        v = float(value)
        return v if math.isfinite(v) else None
    return value


def _attempt(errors: dict[str, str], name: str, fn: Callable[[], T]) -> T | None:
    try:
        return fn()
    except AnalysisError as exc:
        errors[name] = str(exc)
    except Exception as exc:  # one failed fit must not hide the others: record it by name
        errors[name] = f"{name} failed: {type(exc).__name__}: {exc}"
    return None


def _float_column(column: pd.Series) -> np.ndarray:
    if column.dtype == np.float64:
        return column.to_numpy()
    return pd.to_numeric(column, errors="coerce").to_numpy(dtype=float)


def label_strings(column: pd.Series) -> pd.Series:
    """A label column as text, the way groups are named: NaN becomes 'nan'."""
    return column.astype(str).fillna("nan").astype(object)


def _factorized_labels(column: pd.Series) -> tuple[np.ndarray, list[str]]:
    """Codes of the distinct values and the label of each (values are labelled once)."""
    codes, uniques = pd.factorize(column, sort=False, use_na_sentinel=False)
    labels = label_strings(pd.Series(uniques, dtype=column.dtype if len(uniques) else object))
    return np.asarray(codes, dtype=np.int64), [str(u) for u in labels]


def _codes(column: pd.Series) -> tuple[np.ndarray, tuple[str, ...]]:
    """Integer codes (sorted by label) and labels of a label column; NaN becomes 'nan'."""
    codes, labels = _factorized_labels(column)
    names = tuple(sorted(set(labels)))
    rank = pd.Index(names).get_indexer(labels).astype(np.int64)
    return rank[codes] if codes.size else codes, names


def _factorize_sorted(values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """`pd.factorize(values, sort=True)`: int64 codes by rank of the distinct values, and those
    values; integers of a moderate range and constant columns without hashing."""
    v = np.asarray(values)
    if v.size and v.dtype.kind in "iu":
        low = int(v.min())
        span = int(v.max()) - low
        if span < 4 * v.size + 1024:
            present = np.bincount(v - low, minlength=span + 1) > 0
            rank = np.cumsum(present) - 1
            return rank[v - low], np.flatnonzero(present) + low
    if v.size and v.dtype.kind == "f" and v[0] == v[0] and bool(np.all(v == v[0])):
        return np.zeros(v.size, np.int64), v[:1].copy()
    codes, uniques = pd.factorize(v, sort=True)
    return codes.astype(np.int64), np.asarray(uniques)


def _distinct(codes: np.ndarray) -> int:
    """How many distinct values non-negative integer codes take."""
    return int(np.count_nonzero(np.bincount(codes))) if codes.size else 0


# Label columns that are codes in the prepared frame: code key -> column.
LABEL_COLUMNS = (("_route", "route"), ("_link_tx", "tx_id"), ("_link_rx", "rx_id"),
                 ("_antenna", "antenna"), ("_run", "run"))
# Columns naming a receive chain besides the link: fits never mix them unless asked.
CHAIN_COLUMNS = ("antenna", "channel_mhz")
# Columns constant along a track (the rows of one route, link and run, ordered by time).
TRACK_COLUMNS = ("route", "tx_id", "rx_id", "run")


@dataclass(frozen=True)
class TableContext:
    """What preparing any subset of a table's rows needs to know about the whole table: the
    labels behind every code, the links and tracks present (code tuples, sorted), which optional
    columns exist, and (when known beforehand) the carrier. Rows prepared in pieces with one
    context carry the same codes, order and derived columns as the whole table prepared at once.
    """

    names: dict[str, tuple[str, ...]]
    links: tuple[tuple[int, int], ...]
    tracks: tuple[tuple[int, int, int], ...]  # (route, link, run) codes
    columns: tuple[str, ...]
    carrier_mhz: float | None = None

    def codes(self, df: pd.DataFrame, by: Sequence[str]) -> dict[str, np.ndarray]:
        """Integer codes of every label column of `df` (rows of the table), by this context."""
        out: dict[str, np.ndarray] = {}
        for key, column in LABEL_COLUMNS + tuple((f"_by_{c}", c) for c in by):
            if column not in df.columns:
                out[key] = np.zeros(len(df), np.int64)
                continue
            codes, labels = _factorized_labels(df[column])
            index = pd.Index(self.names[key]).get_indexer(labels).astype(np.int64)
            if (index < 0).any():
                raise AnalysisError(f"{column} {labels[int(np.flatnonzero(index < 0)[0])]!r} is "
                                    "not among the table's labels")
            out[key] = index[codes] if codes.size else codes
        n_rx = len(self.names["_link_rx"])
        out["_link"] = _lookup(out["_link_tx"] * n_rx + out["_link_rx"],
                               [a * n_rx + b for a, b in self.links], "link")
        n_link, n_run = max(len(self.links), 1), len(self.names["_run"])
        out["_track"] = _lookup((out["_route"] * n_link + out["_link"]) * n_run + out["_run"],
                                [(a * n_link + b) * n_run + c for a, b, c in self.tracks], "track")
        return out


def _lookup(keys: np.ndarray, known: list[int], what: str) -> np.ndarray:
    """Index of each key in the sorted list `known` (every key must be there)."""
    table = np.asarray(known, dtype=np.int64)
    index = np.searchsorted(table, keys)
    ok = (index < table.size) & (table[np.minimum(index, max(table.size - 1, 0))] == keys) \
        if table.size else np.zeros(keys.size, bool)
    if not ok.all():
        raise AnalysisError(f"rows of a {what} that is not in the table's context")
    return index.astype(np.int64)


def table_context(df: pd.DataFrame, config: AnalysisConfig, *,
                  carrier_mhz: float | None = None) -> TableContext:
    """The context of a whole table (or of a frame holding each label combination of the table
    at least once: only distinct labels matter)."""
    return _context_and_codes(df, config, carrier_mhz)[0]


def _context_and_codes(df: pd.DataFrame, config: AnalysisConfig, carrier_mhz: float | None
                       ) -> tuple[TableContext, dict[str, np.ndarray]]:
    for column in config.by:
        if column not in df.columns:
            raise AnalysisError(f"--by {column!r}: no such column (have {list(df.columns)})")
    names: dict[str, tuple[str, ...]] = {}
    codes: dict[str, np.ndarray] = {}
    n_in = len(df)
    for key, column in LABEL_COLUMNS + tuple((f"_by_{c}", c) for c in config.by):
        if column in df.columns:
            codes[key], names[key] = _codes(df[column])
        else:
            codes[key], names[key] = np.zeros(n_in, np.int64), ("all",)
    n_rx = len(names["_link_rx"])
    link_code, link_values = _factorize_sorted(codes["_link_tx"] * n_rx + codes["_link_rx"])
    links = tuple((int(v) // n_rx, int(v) % n_rx) for v in link_values)
    names["_link"] = tuple(
        ", ".join(part for part, present in ((f"tx_id={names['_link_tx'][a]}", "tx_id" in df),
                                             (f"rx_id={names['_link_rx'][b]}", "rx_id" in df))
                  if present) or "all"
        for a, b in links
    )
    codes["_link"] = link_code
    n_link, n_run = max(len(links), 1), len(names["_run"])
    track_code, track_values = _factorize_sorted(
        (codes["_route"] * n_link + codes["_link"]) * n_run + codes["_run"])
    codes["_track"] = track_code
    tracks = tuple((int(v) // n_run // n_link, int(v) // n_run % n_link, int(v) % n_run)
                   for v in track_values)
    names["_track"] = tuple(
        f"route={names['_route'][a]}, {names['_link'][b]}"
        + (f", run={names['_run'][c]}" if "run" in df.columns else "") for a, b, c in tracks)
    context = TableContext(names=names, links=links, tracks=tracks,
                           columns=tuple(str(c) for c in df.columns), carrier_mhz=carrier_mhz)
    return context, codes


def prepare_table(
    df: pd.DataFrame, config: AnalysisConfig, context: TableContext | None = None,
) -> tuple[pd.DataFrame, dict[str, Any], list[str], dict[str, tuple[str, ...]]]:
    """Clean and annotate a measurement table for the fits.

    Drops duplicate rows and rows with NaN time/positions (counted), orders rows by `t_s`
    within each track (a route of one link in one run), and returns a lean frame with the
    numeric columns, `distance_m` (3-D), `route_s_m`, `power_db` (NaN where lost or censored),
    `censored`, and integer codes `_route`, `_link`, `_antenna`, `_run`, `_track` and
    `_by_<column>`, whose labels are in the returned names.

    `context` (of the whole table) prepares a subset of its rows holding whole tracks exactly
    as the whole table prepared at once would have them.
    """
    missing = [c for c in REQUIRED if c not in df.columns]
    if missing:
        raise AnalysisError(
            f"measurement table is missing column(s) {missing}; needs {list(REQUIRED)}"
        )
    if context is None:
        context, codes = _context_and_codes(df, config, None)
    else:
        for column in config.by:
            if column not in df.columns:
                raise AnalysisError(f"--by {column!r}: no such column (have {list(df.columns)})")
        codes = context.codes(df, config.by)
    warnings: list[str] = []
    data: dict[str, Any] = {"n_rows_in": int(len(df))}
    numeric = {c: _float_column(df[c]) for c in REQUIRED}
    for c in ("tx_z_m", "rx_z_m", "rx_heading_deg", "channel_mhz"):
        if c in context.columns:
            numeric[c] = _float_column(df[c]) if c in df.columns else np.full(len(df), np.nan)
    names = dict(context.names)
    n_in = len(df)
    good = np.ones(n_in, dtype=bool)
    for c in ("t_s",) + POSITION_COLUMNS:
        good &= np.isfinite(numeric[c])
    n_bad = int(np.count_nonzero(~good))
    if n_bad:
        warnings.append(f"{n_bad} rows with NaN/inf time or position dropped")
    stream = codes["_track"]
    t = numeric["t_s"]
    everything = not n_bad
    idx = np.arange(n_in) if everything else np.flatnonzero(good)
    st, tt = (stream, t) if everything else (stream[idx], t[idx])
    in_order = bool(np.all((st[1:] > st[:-1]) | ((st[1:] == st[:-1]) & (tt[1:] >= tt[:-1]))))
    if in_order:  # the usual case: rows already grouped by track, in time order
        unsorted = 0
        order = idx
    else:
        # Steps back in time between consecutive rows of the same track, input order.
        order_in = np.argsort(st, kind="stable")
        same = st[order_in][1:] == st[order_in][:-1]
        unsorted = int(np.count_nonzero(same & (np.diff(tt[order_in]) < 0)))
        order = idx[np.lexsort((tt, st))]
    # Duplicate rows share track and time: only such runs need a full-row comparison.
    n_dup = 0
    if order.size > 1:
        so, to = (stream, t) if everything and in_order else (stream[order], t[order])
        tie = (so[1:] == so[:-1]) & (to[1:] == to[:-1])
        if tie.any():
            cand = np.zeros(order.size, bool)
            cand[1:] |= tie
            cand[:-1] |= tie
            sub = df.iloc[order[cand]]
            dup = sub.duplicated().to_numpy()
            drop = np.zeros(order.size, bool)
            drop[np.flatnonzero(cand)[dup]] = True
            n_dup = int(drop.sum())
            order = order[~drop]
    if n_dup:
        warnings.append(f"{n_dup} duplicate rows dropped")
    if unsorted:
        warnings.append(
            f"rows were not in time order ({unsorted} steps back in t_s): sorted by t_s"
        )
    data["n_duplicates_dropped"] = n_dup
    data["n_bad_position_dropped"] = n_bad
    data["n_time_reversals"] = unsorted
    identity = (everything and in_order and not n_dup) or (
        order.size == n_in and bool(np.all(order == np.arange(n_in))))
    take = (lambda a: a) if identity else (lambda a: a[order])  # noqa: E731
    columns: dict[str, np.ndarray] = {c: take(v) for c, v in numeric.items()}
    columns.update({k: take(v) for k, v in codes.items() if not k.startswith("_link_")})
    frame = pd.DataFrame(columns, copy=False)
    if context.carrier_mhz is not None:
        carrier = context.carrier_mhz
    else:
        carrier = config.carrier_mhz if config.carrier_mhz else table_carrier_mhz(frame)
    lam = wavelength_m(carrier)
    data["carrier_mhz"] = carrier
    data["wavelength_m"] = lam
    known = pd.DataFrame(columns=list(context.columns))
    if not heights_known(known, config.tx_z_m, config.rx_z_m):
        warnings.append("antenna heights unknown (no tx_z_m/rx_z_m): planar distance used")
    frame["distance_m"] = link_distance_m(frame, tx_z_m=config.tx_z_m, rx_z_m=config.rx_z_m)
    frame["route_s_m"] = _route_s(frame)
    rssi = frame["rssi_dbm"].to_numpy(dtype=float)
    sentinel = not_heard(rssi, named_dbm=config.not_heard_dbm, floor_dbm=config.rssi_floor_dbm,
                         detect_spike=config.detect_sentinels)
    if sentinel.n:
        rssi = np.where(sentinel.mask, np.nan, rssi)
        warnings.append(sentinel.warning() or "")
    censored, sensitivity, note = censoring_of(rssi, sentinel.mask, config)
    if note:
        warnings.append(note)
    frame["censored"] = censored
    frame["power_db"] = np.where(censored, np.nan, rssi)
    data["sensitivity_dbm"] = sensitivity
    data["sensitivity_inferred"] = bool(note)
    data["not_heard"] = sentinel.to_dict()
    data["n_censored"] = int(censored.sum())
    data["n_lost"] = int(np.count_nonzero(~np.isfinite(rssi)))
    data["loss_model"] = config.loss_model
    data["n_rows"] = int(len(frame))
    data["n_routes"] = _distinct(frame["_route"].to_numpy())
    data["n_links"] = _distinct(frame["_link"].to_numpy())
    return frame, data, warnings, names


def censoring_of(rssi_dbm: np.ndarray, not_heard_mask: np.ndarray, config: AnalysisConfig
                 ) -> tuple[np.ndarray, float | None, str | None]:
    """Censored rows, the sensitivity (dBm) and, when it was inferred, a note saying so.

    `rssi_dbm` holds NaN for lost and not-heard rows. With tobit, not-heard rows are censored
    (below sensitivity by definition), lost rows only with `loss_model="censored"`. A given
    sensitivity censors real samples at or below it; an inferred one is the lowest real sample
    and censors none of them (a sample is not below itself).
    """
    n = rssi_dbm.size
    real = np.isfinite(rssi_dbm)
    if config.censoring != "tobit":
        return np.zeros(n, bool), None, None
    if not real.any():
        raise AnalysisError("censoring tobit: no real RSSI sample (all lost or 'not heard')")
    note = None
    sensitivity = config.sensitivity_dbm
    if sensitivity is None:
        sensitivity = float(np.min(rssi_dbm[real]))
        note = (f"receiver sensitivity inferred from the data: {sensitivity:.1f} dBm, the lowest "
                "real sample (sentinels excluded)")
        censored = np.zeros(n, bool)
    else:
        highest = float(np.max(rssi_dbm[real]))
        if sensitivity >= highest:
            raise AnalysisError(
                f"sensitivity {sensitivity:g} dBm is at or above every real sample (highest "
                f"{highest:g} dBm): nothing would be left to fit")
        censored = real & (rssi_dbm <= sensitivity)
    censored = censored | np.asarray(not_heard_mask, bool)
    if config.loss_model == "censored":
        censored |= ~real
    return censored, float(sensitivity), note


def _route_s(frame: pd.DataFrame) -> np.ndarray:
    """Route distance per row for a frame sorted by (track, t_s): the receiver's path length
    from the track's first row, summed within each track only (so a track's values do not
    depend on the other rows of the frame)."""
    x = frame["rx_x_m"].to_numpy()
    y = frame["rx_y_m"].to_numpy()
    if x.size == 0:
        return np.zeros(0)
    stream = frame["_track"].to_numpy()
    step = np.empty(x.size)  # 0, then the step from the previous row within a track
    step[0] = 0.0
    np.subtract(x[1:], x[:-1], out=step[1:])
    dy = np.diff(y)
    np.hypot(step[1:], dy, out=step[1:])
    del dy
    np.copyto(step[1:], 0.0, where=stream[1:] != stream[:-1])
    return pd.Series(step).groupby(stream, sort=False).cumsum().to_numpy()


HEADING_SPREAD_WARN_DB = 3.0


def _tx_motion_m(frame: pd.DataFrame) -> float:
    """Largest extent (m) of the TX positions within any one link."""
    if len(frame) == 0:
        return 0.0
    grouped = frame.groupby("_link")[["tx_x_m", "tx_y_m"]]
    span = grouped.max() - grouped.min()
    return float(np.hypot(span["tx_x_m"], span["tx_y_m"]).max())


def heading_gain_spread_db(
    heading_deg: np.ndarray, residual_db: np.ndarray, *, bin_deg: float = 45.0,
    min_samples: int = 100,
) -> float | None:
    """Range (dB) of the mean path-loss residual over heading bins holding ≥ `min_samples`."""
    n, sums = heading_bin_sums(heading_deg, residual_db, bin_deg=bin_deg)
    return heading_spread_from_bins(n, sums, min_samples=min_samples)


HEADING_BINS = 9  # 45° bins of [0, 360], and one for a heading that rounds to 360


def heading_bin_sums(heading_deg: np.ndarray, residual_db: np.ndarray, *,
                     bin_deg: float = 45.0) -> tuple[np.ndarray, np.ndarray]:
    """Count and sum of the residuals per heading bin (additive over pieces of the data)."""
    h = np.asarray(heading_deg, dtype=float)
    r = np.asarray(residual_db, dtype=float)
    ok = np.isfinite(h) & np.isfinite(r)
    size = max(HEADING_BINS, int(math.ceil(360.0 / bin_deg)) + 1)
    bins = (np.mod(h[ok], 360.0) // bin_deg).astype(np.int64)
    return np.bincount(bins, minlength=size), np.bincount(bins, r[ok], size)


def heading_spread_from_bins(n: np.ndarray, sums: np.ndarray, *,
                             min_samples: int = 100) -> float | None:
    if not n.any():
        return None
    means = sums / np.maximum(n, 1)
    full = n >= min_samples
    if np.count_nonzero(full) < 2:
        return None
    return float(means[full].max() - means[full].min())


def _separate_links(frame: pd.DataFrame, h_gap_m: float) -> np.ndarray:
    """x offsets that put every link far from the others, so pairs only form within a link."""
    span = float(np.ptp(frame["rx_x_m"].to_numpy())) if len(frame) else 0.0
    return frame["_link"].to_numpy() * (span + 2.0 * h_gap_m + 10.0)


def analyze_group(
    frame: pd.DataFrame,
    config: AnalysisConfig,
    lam: float,
    label: dict[str, str],
    *,
    names: dict[str, tuple[str, ...]] | None = None,
    sensitivity_dbm: float | None = None,
    keep_rows: bool = True,
) -> GroupResult:
    """All fits on one group of prepared rows (see `prepare_table`). `keep_rows` keeps the
    per-row arrays only figures read (each window's local mean in `frame`, the shadowing
    residuals); without it they are freed as soon as the fits are done with them."""
    names = names or {}
    errors: dict[str, str] = {}
    warnings: list[str] = []
    d = frame["distance_m"].to_numpy()
    p = frame["power_db"].to_numpy()
    s = frame["route_s_m"].to_numpy()
    cens = frame["censored"].to_numpy()
    n_links = int(frame["_link"].nunique()) if len(frame) else 0
    devices = frame["_link"].to_numpy() if n_links > 1 else None
    device_names = names.get("_link")
    if n_links > 1:
        warnings.append(f"pooled over {n_links} links: one β per link, common η")
    stream = frame["_track"].to_numpy()

    def path_loss() -> PathLossFit:
        if config.censoring == "tobit" and cens.any():
            if sensitivity_dbm is None:
                raise AnalysisError("path loss (tobit): no receiver sensitivity known")
            limit = float(sensitivity_dbm)
            return fit_path_loss_tobit(
                d, p, cens, limit, d0_m=config.d0_m, d_min_m=config.d_min_m,
                min_decades=config.min_decades,
            )
        return fit_path_loss(
            d, p, d0_m=config.d0_m, d_min_m=config.d_min_m, min_decades=config.min_decades,
            weights=config.weights, devices=None if config.weights else devices,
            device_names=device_names,
        )

    pl = _attempt(errors, "path_loss", path_loss)
    dual = None
    if config.dual_slope and devices is not None:
        errors["dual_slope"] = (f"dual slope is fitted per link, not pooled over {n_links} links "
                                "with different β (see groups)")
    elif config.dual_slope:
        def dual_slope() -> DualSlopeFit:
            return fit_dual_slope(d, p, d_min_m=config.d_min_m)

        dual = _attempt(errors, "dual_slope", dual_slope)

    locals_: dict[float, LocalMean] = {}  # the windows kept past their shadowing fit
    windows = sorted(set(config.windows_lambda) | {config.xc_window_lambda,
                                                    config.fading_window_lambda})
    # receive-chain codes, 8 bytes a row: built where they are needed and freed after
    chains = partial(_chain_stream, frame, stream)
    sparse_fading = None
    skipped: dict[str, str] = {}  # windows too sparse: a warning, not a failed fit
    shadow_by_w: dict[float, ShadowingFit] = {}

    def one_window(w: float) -> LocalMean:
        return local_mean(s, p, window_lambda=w, wavelength_m=lam, groups=chains(),
                          censored=cens, min_samples=config.min_samples)

    def shadowing_fit(lm: LocalMean) -> ShadowingFit:
        return fit_shadowing(d, lm, d0_m=config.d0_m, d_min_m=config.d_min_m, devices=devices,
                             device_names=device_names)

    def window_done(w: float, lm: LocalMean) -> None:
        """Sparse-window check and shadowing fit of one window; its per-row arrays are kept
        only where a later fit (or, with `keep_rows`, a figure) needs them."""
        nonlocal sparse_fading
        reason = sparse_window(lm, config, fading=False)
        if w == config.fading_window_lambda:
            sparse_fading = reason or sparse_window(lm, config, fading=True)
            if sparse_fading and sparse_fading != reason:
                warnings.append(sparse_fading)
        if reason:
            warnings.append(reason)
            skipped[f"shadowing[{w:g}λ]"] = reason
            return
        if keep_rows or w == config.fading_window_lambda:
            locals_[w] = lm
        sh = _attempt(errors, f"shadowing[{w:g}λ]", lambda: shadowing_fit(lm))
        if sh is not None:
            if not keep_rows and w != config.xc_window_lambda:
                sh = replace(sh, residual_db=np.empty(0))  # only Gudmundson reads residuals
            shadow_by_w[w] = sh

    done: set[float] = set()
    # Window by window on a shared sort and sums (the linear power lives only inside them);
    # one by one only to name a failure.
    try:
        with np.errstate(invalid="ignore"):
            for w, lm in iter_local_means(
                    s, p, windows_lambda=windows, wavelength_m=lam, groups=chains(),
                    censored=cens, min_samples=config.min_samples):
                done.add(w)
                window_done(w, lm)
                del lm
    except (AnalysisError, ValueError):
        for w in windows:
            if w not in done:
                with np.errstate(invalid="ignore"):
                    lm_w = _attempt(errors, f"local_mean[{w:g}λ]", partial(one_window, w))
                if lm_w is not None:
                    window_done(w, lm_w)
                del lm_w

    def gudmundson() -> GudmundsonFit:
        sh = shadow_by_w.get(config.xc_window_lambda)
        if sh is None:
            key = f"shadowing[{config.xc_window_lambda:g}λ]"
            reason = errors.get(key) or skipped.get(key, "no shadowing fit")
            raise AnalysisError(
                f"gudmundson needs the {config.xc_window_lambda:g}λ shadowing: {reason}"
            )
        gap = config.h_max_m or 3.0
        x_m = frame["rx_x_m"].to_numpy()
        return fit_gudmundson(
            x_m + _separate_links(frame, gap) if n_links > 1 else x_m,
            frame["rx_y_m"].to_numpy(),
            sh.residual_db,
            route_s_m=s,
            route_codes=stream,
            bin_m=config.bin_m,
            h_max_m=config.h_max_m,
            min_pairs=config.min_pairs,
            rho_min=config.rho_min,
            window_m=config.xc_window_lambda * lam,
            n_boot=config.xc_boot,
            seed=config.seed,
        )

    gud = _attempt(errors, "gudmundson", gudmundson)
    xc_shadow = shadow_by_w.get(config.xc_window_lambda)
    if not keep_rows and xc_shadow is not None:
        shadow_by_w[config.xc_window_lambda] = replace(xc_shadow, residual_db=np.empty(0))
    del xc_shadow
    shadowing = [shadow_by_w[w] for w in windows
                 if w in shadow_by_w and w in config.windows_lambda]
    if gud is not None:
        moved = _tx_motion_m(frame)
        if moved > 0.1:
            gud = replace(gud, warnings=gud.warnings + (
                f"the transmitter moves by up to {moved:.2g} m within a link: Xc assumes a "
                "fixed TX, so pairs mix different shadowing fields",))
    if pl is not None and "rx_heading_deg" in frame:
        spread = heading_gain_spread_db(frame["rx_heading_deg"].to_numpy(), p - pl.predict_db(
            np.where(d > 0, d, 1.0), devices))
        if spread is not None and spread > HEADING_SPREAD_WARN_DB:
            warnings.append(
                f"received power depends on heading: mean residuals of 45° heading bins spread "
                f"{spread:.1f} dB; fit per heading bin or with the antenna pattern"
            )
    if gud is not None:
        shadowing = [
            replace(sh, warnings=sh.warnings + (f"Xc/W = {gud.xc_m / sh.window_m:.2f}",))
            for sh in shadowing
        ]
    if dual is not None:
        dual = reselect_dual(dual, gud, pl.sigma_db if pl is not None else None,
                             errors.get("gudmundson"))
    block_m = config.block_m or (max(5.0 * gud.xc_m, 2.0) if gud is not None else 2.0)
    blocks = route_blocks(stream, s, block_m)
    if dual is not None and dual.selected and config.n_boot > 0:
        selected = dual  # narrowed: the closure sees a fit, not an Optional

        def break_ci() -> DualSlopeFit:
            return bootstrap_break_ci(selected, d, p, blocks, d_min_m=config.d_min_m,
                                      n_boot=min(config.n_boot, 200), seed=config.seed)

        dual = _attempt(errors, "dual_slope.ci", break_ci) or dual
    if pl is not None and config.n_boot > 0:
        fitted = pl

        def path_loss_ci() -> PathLossFit:
            return _path_loss_ci(fitted, frame, blocks, block_m, config, devices)

        pl = _attempt(errors, "path_loss.ci", path_loss_ci) or pl

    fading: list[FadingFit] = []
    fading_all: FadingFit | None = None
    lm_f = locals_.get(config.fading_window_lambda)
    inputs = None
    if lm_f is None:
        errors.setdefault("fading", f"no local mean at {config.fading_window_lambda:g}λ")
    elif not sparse_fading:
        inputs = fading_inputs(frame, lm_f, stream, config)
        if not keep_rows:
            locals_.clear()  # the normalised power holds what the fading fits need
        w_f = lm_f.window_lambda
        del lm_f
        fading, fading_all = _fading(frame, w_f, lam, stream, config, errors, warnings, inputs)

    fading_blocks = None
    if fading_all is not None and inputs is not None and config.n_boot > 0:
        pn_all, ok_all, _ = inputs
        if ok_all.all():  # the route blocks of every row are those of the path-loss CI
            fading_blocks = fading_block_sums(pn_all, blocks)
        else:
            # `route_blocks` of the usable rows: the blocks they fall in, renumbered in order
            fading_blocks = fading_block_sums(pn_all[ok_all],
                                              _factorize_sorted(blocks[ok_all])[0])
    fading_all = correct_fading(fading_all, shadow_by_w.get(config.fading_window_lambda), gud,
                                config, fading_blocks, block_m)
    antennas: tuple[AntennaFit, ...] = ()
    antenna_names = names.get("_antenna", ("all",))
    if antenna_names == ("all",):
        antenna_names = ("unspecified",)

    def antenna_fits() -> tuple[AntennaFit, ...]:
        fits, errs = compare_antennas(
            d, p, frame["_antenna"].to_numpy(), antenna_names, blocks=blocks, block_m=block_m,
            d0_m=config.d0_m, d_min_m=config.d_min_m, n_boot=config.n_boot, seed=config.seed,
            devices=devices, device_names=device_names,
        )
        errors.update(errs)
        return tuple(fits)

    antennas = _attempt(errors, "antennas", antenna_fits) or ()
    return GroupResult(
        label=label,
        n_rows=int(len(frame)),
        path_loss=pl,
        dual_slope=dual,
        shadowing=tuple(shadowing),
        gudmundson=gud,
        fading=tuple(fading),
        fading_all=fading_all,
        antennas=antennas,
        errors=errors,
        warnings=tuple(warnings),
        wavelength_m=lam,
        frame=_figure_frame(frame, locals_ if keep_rows else {}),
        names=names,
    )


def correct_fading(fit: FadingFit | None, shadow: ShadowingFit | None,
                   gud: GudmundsonFit | None, config: AnalysisConfig,
                   block_sums: np.ndarray | None = None, block_m: float = 0.0
                   ) -> FadingFit | None:
    """The all-samples fading fit with its leakage-corrected m̂ (see `leakage_corrected_m`),
    when the shadowing at the fading window and Xc are known; N is the window's independent
    samples, min(median N_W, 2·w + 1) for w wavelengths. `block_sums` (route blocks of
    `block_m`, `fading_block_sums`) give its CI by bootstrap."""
    if fit is None or shadow is None or gud is None:
        return fit
    n_window = min(shadow.median_n_window, 2.0 * config.fading_window_lambda + 1.0)
    return leakage_corrected_m(fit, sigma_w_db=shadow.sigma_db, xc_m=gud.xc_m,
                               window_m=shadow.window_m, n_window=n_window,
                               block_sums=block_sums, block_m=block_m,
                               n_boot=min(config.n_boot, 1000), seed=config.seed,
                               route_length_m=gud.route_length_m, xc_ci=gud.ci)


def _chain_stream(frame: pd.DataFrame, stream: np.ndarray) -> np.ndarray:
    """Track codes split further by antenna and channel, so a local mean never averages two
    receive chains (interleaved antennas or channels on one route); codes keep track order."""
    parts = [frame["_antenna"].to_numpy()] if "_antenna" in frame else []
    if "channel_mhz" in frame:
        parts.append(_factorize_sorted(frame["channel_mhz"].to_numpy())[0])
    parts = [q for q in parts if q.size and q.min() != q.max()]
    if not parts:
        return stream
    key = np.asarray(stream, np.int64)
    for q in parts:
        q = np.asarray(q, np.int64) - int(q.min())
        key = key * (int(q.max()) + 1) + q
    return _factorize_sorted(key)[0]


UNCORRELATED = "the autocorrelation does not decay"  # in the error of an Xc fit on white data


def reselect_dual(dual: DualSlopeFit, gud: GudmundsonFit | None,
                  sigma_raw_db: float | None = None, xc_error: str | None = None
                  ) -> DualSlopeFit:
    """Dual-slope selection on the effective sample size of the residuals. Residual variance is
    shadowing (share f of σ_raw², exponentially correlated: L/(2·Xc) + 1 independent values over
    a record of length L) plus fading (independent). A smooth regressor sees the variance
    inflated by τ = f·n/n_s + (1 − f), so n_eff = n/τ (f counts the local-mean residual
    variance less the part the dual slope explains). Without Xc the dual slope is not selected
    (unless the Xc fit found the residuals uncorrelated: then n)."""
    if (gud is None or not gud.xc_m > 0) and dual.n is not None and UNCORRELATED in (
            xc_error or ""):
        return select_dual_slope(dual, float(dual.n), how=" (residuals uncorrelated: n)")
    if gud is None or not gud.xc_m > 0 or dual.n is None:
        return select_dual_slope(dual, None)
    n_s = gud.route_length_m / (2.0 * gud.xc_m) + 1.0
    share = 1.0
    if sigma_raw_db and sigma_raw_db > 0:
        # The single slope's misfit of a real break is smooth: it sits in the local-mean
        # residuals as if it were shadowing. Its variance is what the dual slope removes.
        misfit = max((dual.rss_single_db2 or 0.0) - (dual.rss_db2 or 0.0), 0.0) / dual.n
        share = min(max((gud.variance_db2 - misfit) / sigma_raw_db**2, 0.0), 1.0)
    tau = share * dual.n / n_s + (1.0 - share)
    return select_dual_slope(dual, dual.n / tau, how=(
        f" (n/τ, τ = f·n/n_s + 1 − f, f = {share:.2f} shadowing share, n_s = L/(2·Xc) + 1 = "
        f"{n_s:.0f}, Xc = {gud.xc_m:.3g} m)"))


def sparse_window(lm: LocalMean, config: AnalysisConfig, *, fading: bool) -> str | None:
    """Why a window holds too few distinct positions for σ_W (`fading`: too few independent
    positions, λ/2 apart, for m), or None when it holds enough."""
    return sparse_window_of(lm.median_positions, lm.window_lambda, lm.window_m, config,
                            fading=fading)


def sparse_window_of(median_positions: float, window_lambda: float, window_m: float,
                     config: AnalysisConfig, *, fading: bool) -> str | None:
    """`sparse_window` from the median of distinct positions per window."""
    positions = median_positions
    if not math.isfinite(positions):
        return None
    if not fading and positions < config.min_positions:
        return (f"window {window_lambda:g}λ ({window_m:.3g} m) holds a median of "
                f"{positions:g} distinct position(s) (< {config.min_positions}): the sampling is "
                "too sparse for a local mean; no σ/m for this window")
    independent = min(positions, 2.0 * window_lambda + 1.0)
    if fading and independent < config.min_fading_positions:
        return (f"fading window {window_lambda:g}λ ({window_m:.3g} m) holds a median of "
                f"{independent:g} independent position(s) (< {config.min_fading_positions}): the "
                "local mean absorbs the fading; no m for this window")
    return None


def independent_positions(s: np.ndarray, codes: np.ndarray, spacing_m: float) -> int:
    """Occupied cells of `spacing_m` (λ/2) along each route: the independent fading samples a
    set of positions holds (standing still or dense sampling adds none)."""
    if s.size == 0:
        return 0
    cell = np.floor(np.asarray(s, float) / spacing_m).astype(np.int64)
    c = np.asarray(codes, np.int64)
    step_c, step_cell = np.diff(c), np.diff(cell)
    if bool(np.all((step_c > 0) | ((step_c == 0) & (step_cell >= 0)))):
        # rows in route order (the pipeline's): a new cell is a change of (route, cell)
        return int(np.count_nonzero((step_c != 0) | (step_cell != 0))) + 1
    key = c * (int(cell.max()) + 1) + cell
    return int(np.unique(key).size)


def _figure_frame(frame: pd.DataFrame, locals_: dict[float, LocalMean]) -> pd.DataFrame:
    """The prepared rows plus one local-mean column per window (dB), for the figures."""
    columns = {c: frame[c].to_numpy() for c in frame.columns}
    for w, lm in locals_.items():
        columns[f"local_mean_{w:g}_db"] = lm.mean_db
    return pd.DataFrame(columns, copy=False)


def _path_loss_ci(
    pl: PathLossFit, frame: pd.DataFrame, blocks: np.ndarray, block_m: float,
    config: AnalysisConfig, devices: np.ndarray | None,
) -> PathLossFit:
    d = frame["distance_m"].to_numpy()
    p = frame["power_db"].to_numpy()
    if pl.method == "ols":
        return bootstrap_path_loss(pl, d, p, blocks, block_m=block_m, n_boot=config.n_boot,
                                   seed=config.seed, devices=devices)
    # Tobit: refit on resampled blocks (fewer resamples: each is an optimisation).
    cens = frame["censored"].to_numpy()
    rng = np.random.default_rng(config.seed)
    ids = np.unique(blocks)
    if ids.size < 5:
        return replace(pl, warnings=pl.warnings + ("too few route blocks for a tobit CI",))
    members = [np.flatnonzero(blocks == b) for b in ids]
    n_boot = min(config.n_boot, 200)
    est = []
    for _ in range(n_boot):
        idx = np.concatenate([members[k] for k in rng.integers(0, ids.size, ids.size)])
        try:
            f = fit_path_loss_tobit(d[idx], p[idx], cens[idx], pl.sensitivity_dbm or -math.inf,
                                    d0_m=pl.d0_m, d_min_m=pl.d_min_m, min_decades=0.0)
        except AnalysisError:
            continue
        est.append((f.beta_db, f.eta, f.sigma_db))
    if len(est) < n_boot // 2:
        return replace(pl, warnings=pl.warnings + ("tobit bootstrap failed on most resamples",))
    arr = np.array(est)
    ci: dict[str, tuple[float, float]] = {}
    for i, k in enumerate(("beta_db", "eta", "sigma_db")):
        low, high = np.percentile(arr[:, i], [2.5, 97.5])
        ci[k] = (float(low), float(high))
    return replace(pl, ci=ci, ci_method=f"route-block bootstrap (tobit refits), {n_boot} resamples",
                   block_m=block_m, n_blocks=int(ids.size))


def fading_inputs(
    frame: pd.DataFrame, lm: LocalMean, stream: np.ndarray, config: AnalysisConfig,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Normalised power p = 10^((P − P̄_W)/10) per row, the rows usable for fading, and the
    stationary-section label of every row (frame in track order)."""
    pn = np.subtract(frame["power_db"].to_numpy(), lm.mean_db)
    db_to_linear(pn, out=pn)
    ok = np.isfinite(pn)
    ok &= pn > 0
    change = stream.astype(np.int64)  # in place from here: one array of codes, not several
    antenna = frame["_antenna"].to_numpy()
    change *= int(antenna.max(initial=0)) + 1
    change += antenna
    if "channel_mhz" in frame:
        channel = _factorize_sorted(frame["channel_mhz"].to_numpy())[0]
        change *= int(channel.max(initial=0)) + 1
        change += channel
        del channel
    heading = frame["rx_heading_deg"].to_numpy(dtype=float) if "rx_heading_deg" in frame else None
    sections = stationary_sections(heading, change,
                                   max_heading_change_deg=config.max_heading_change_deg)
    return pn, ok, sections


def section_fits(
    pn: np.ndarray, ok: np.ndarray, sections: np.ndarray, s: np.ndarray, lam: float,
    window_lambda: float, config: AnalysisConfig, label: Callable[[int], str] = str,
) -> tuple[list[tuple[int, FadingFit | None]], dict[str, str], int]:
    """Fading fit of every stationary section (in row order, numbered from 0) holding at least
    `min_section_samples` usable rows: [(number, fit or None)], errors by name, and the count
    of sections too short to fit. `label(k)` names section k."""
    half = lam / 2.0
    out: list[tuple[int, FadingFit | None]] = []
    errors: dict[str, str] = {}
    small = 0
    if not ok.any():
        return out, errors, small
    every = bool(ok.all())  # the usual case: views, not copies
    codes = sections if every else sections[ok]
    values = pn if every else pn[ok]
    s_ok = s if every else s[ok]
    boundaries = np.flatnonzero(np.diff(codes)) + 1
    for k, (a, b) in enumerate(zip(np.r_[0, boundaries], np.r_[boundaries, codes.size],
                                   strict=True)):
        if b - a < config.min_section_samples:
            small += 1
            continue
        length = float(s_ok[b - 1] - s_ok[a])
        cells = independent_positions(s_ok[a:b], np.zeros(b - a, np.int64), half)
        n_eff = max(min(length / half, float(cells)), 1.0)
        fit = _attempt(
            errors, f"fading[section {label(k)}]",
            partial(fit_fading, values[a:b], section=f"section {label(k)}", n_eff=n_eff,
                    window_lambda=window_lambda, start_s_m=float(s_ok[a]),
                    end_s_m=float(s_ok[b - 1])),
        )
        out.append((k, fit))
    return out, errors, small


def _fading(
    frame: pd.DataFrame, window_lambda: float, lam: float, stream: np.ndarray,
    config: AnalysisConfig,
    errors: dict[str, str], warnings: list[str],
    inputs: tuple[np.ndarray, np.ndarray, np.ndarray],
) -> tuple[list[FadingFit], FadingFit | None]:
    pn, ok, sections = inputs  # from `fading_inputs`
    s = frame["route_s_m"].to_numpy()
    half = lam / 2.0
    found, section_errors, small = section_fits(pn, ok, sections, s, lam, window_lambda,
                                                config)
    errors.update(section_errors)
    fits = [fit for _, fit in found if fit is not None]
    if small:
        warnings.append(f"{small} stationary sections shorter than {config.min_section_samples} "
                        "samples were not fitted")
    if not fits and ok.any():
        errors.setdefault("fading", f"no stationary section holds {config.min_section_samples} "
                          "samples")
    route_length = total_route_length_m(s, stream)
    every = bool(ok.all())
    cells = independent_positions(s if every else s[ok], stream if every else stream[ok], half)
    n_ok = int(ok.sum())
    n_boot = config.gof_boot if n_ok <= config.gof_boot_max_n else 0
    fading_all = _attempt(
        errors, "fading_all",
        partial(fit_fading, pn if every else pn[ok], section="all",
                n_eff=max(min(route_length / half, cells), 1.0), window_lambda=window_lambda,
                n_boot=n_boot, seed=config.seed),
    )
    if fading_all is not None and n_boot == 0 and config.gof_boot > 0:
        warnings.append(f"no bootstrap p-value: {n_ok} samples > {config.gof_boot_max_n}")
    return fits, fading_all


def analyze_table(
    df: pd.DataFrame,
    config: AnalysisConfig | None = None,
    *,
    provenance: dict[str, Any] | None = None,
    keep_rows: bool = True,
) -> AnalysisResult:
    """Every fit on a measurement table, per receive chain and per group.

    Groups are the distinct values of `config.by` columns and, by default, of the receive chain:
    link (`tx_id`, `rx_id`), `antenna` and `channel_mhz`, each when it takes more than one value.
    The top-level (pooled) result fits all rows together when they form one chain or when
    `config.pool_chains` asks for it (groups are then `by` and links only, as pooled data have
    one β per link); otherwise it holds no fits and says why. Fit failures land in `errors`.
    `keep_rows=False` (no figures to draw) frees the per-row arrays of the local means and
    shadowing residuals as soon as the fits are done with them: the same estimates, less memory.
    """
    config = config or AnalysisConfig()
    chain_by = () if config.pool_chains else tuple(
        c for c in CHAIN_COLUMNS if c in df.columns and c not in config.by
        and pd.Series(df[c]).nunique(dropna=False) > 1)
    prep_config = replace(config, by=config.by + chain_by) if chain_by else config
    frame, data, warnings, names = prepare_table(df, prep_config)
    lam = float(data["wavelength_m"])
    if len(frame) == 0:
        raise AnalysisError("measurement table is empty after cleaning: no fit can be made")
    sensitivity = data.get("sensitivity_dbm")
    keys = [f"_by_{c}" for c in config.by + chain_by]
    if len(names["_link"]) > 1 and not set(config.by) & set(LINK_COLUMNS):
        keys.append("_link")
    chains = [k for k in keys if k == "_link" or k[len("_by_"):] in CHAIN_COLUMNS]
    n_chains = int(frame.groupby(chains).ngroups) if chains else 1
    data["n_receive_chains"] = n_chains
    data["pooled_over_chains"] = bool(config.pool_chains and n_chains > 1)
    if n_chains > 1 and not config.pool_chains:
        columns = ", ".join(sorted({"tx_id/rx_id" if k == "_link" else k[len("_by_"):]
                                    for k in chains}))
        reason = (f"not pooled: {n_chains} receive chains ({columns}) differ in gain and fading; "
                  "see the per-chain groups, or pass --pool-antennas to pool them")
        pooled = unfitted_group(frame, lam, {"pooled": "not pooled"}, names, reason,
                                tuple(warnings))
    else:
        pooled = analyze_group(frame, config, lam, {"pooled": "all"}, names=names,
                               sensitivity_dbm=sensitivity, keep_rows=keep_rows)
        pooled = replace(pooled, warnings=tuple(warnings) + pooled.warnings)
    groups: list[GroupResult] = []
    if keys:
        for values, sub in frame.groupby(keys, sort=True):
            vals = values if isinstance(values, tuple) else (values,)
            label: dict[str, str] = {}
            for key, code in zip(keys, vals, strict=True):
                text = names[key][int(code)]
                if key == "_link":
                    for part in text.split(", "):
                        name, _, value = part.partition("=")
                        label[name] = value
                else:
                    label[key[len("_by_"):]] = text
            groups.append(analyze_group(sub.reset_index(drop=True), config, lam, label,
                                        names=names, sensitivity_dbm=sensitivity,
                                        keep_rows=keep_rows))
    etas = [g.path_loss.eta for g in groups if g.path_loss is not None]
    if len(etas) > 1:
        data["eta_by_group"] = {"min": float(np.min(etas)), "median": float(np.median(etas)),
                                "max": float(np.max(etas)), "n_groups": len(etas)}
    prov = dict(provenance or {})
    prov.setdefault("package_version", _version())
    for column, key in (("run_uid", "run_ids"), ("campaign", "campaigns")):
        if column in df.columns:
            prov.setdefault(key, sorted(str(v) for v in pd.unique(df[column].dropna())))
    return AnalysisResult(pooled=pooled, groups=tuple(groups), config=config, data=data,
                          provenance=prov)


def unfitted_group(frame: pd.DataFrame, lam: float, label: dict[str, str],
                   names: dict[str, tuple[str, ...]], reason: str,
                   warnings: tuple[str, ...] = ()) -> GroupResult:
    """A result with no fits: `reason` says why (e.g. chains not pooled)."""
    return GroupResult(label=label, n_rows=int(len(frame)), path_loss=None, dual_slope=None,
                       shadowing=(), gudmundson=None, fading=(), fading_all=None, antennas=(),
                       errors={"pooled": reason}, warnings=warnings + (reason,),
                       wavelength_m=lam, frame=_figure_frame(frame, {}), names=names)


def _version() -> str:
    from daq import __version__

    return __version__


def group_labels(result: AnalysisResult) -> Sequence[str]:
    """Human-readable labels of the groups, e.g. "tx_id=3"."""
    return [", ".join(f"{k}={v}" for k, v in g.label.items()) for g in result.groups]
