"""The report's figures (matplotlib, no pyplot state), each returned as a matplotlib `Figure`
(to show or restyle in a notebook; `to_png` / `to_svg` give the bytes the report embeds and
writes beside itself). Text is at least 9 pt at 100 % size.

1 power vs distance with local means and the path-loss line; 2 fading pdf/cdf with Nakagami and
lognormal fits; 3 shadowing pdf/cdf per window against the Gaussian in dB; 4 autocovariance vs
Euclidean separation with pair counts and both Xc fits; 5 antenna comparison; 6 power map.
"""

from __future__ import annotations

import functools
import io
import math
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, TypeVar, cast

import matplotlib
import numpy as np
from matplotlib.figure import Figure
from scipy import stats

from daq.analysis.fading import nakagami_cdf, nakagami_pdf
from daq.analysis.pipeline import GroupResult

if TYPE_CHECKING:
    from matplotlib.typing import RcKeyType

DPI = 110  # an 8-inch figure is 880 px wide
MIN_FONT_PT = 9.0
STYLE: dict[RcKeyType, Any] = {"font.size": 10.0, "axes.titlesize": 11.0, "axes.labelsize": 10.0,
         "xtick.labelsize": 9.0, "ytick.labelsize": 9.0, "legend.fontsize": 9.0,
         "figure.titlesize": 11.0, "svg.fonttype": "none"}  # SVG text stays editable text


def to_png(fig: Figure, dpi: float = DPI) -> bytes:
    """The figure as PNG bytes at `dpi` dots per inch."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, bbox_inches="tight")
    return buf.getvalue()


def to_svg(fig: Figure) -> bytes:
    """The figure as SVG (text kept as text, so it can be restyled)."""
    buf = io.BytesIO()
    with matplotlib.rc_context({"svg.fonttype": "none"}):
        fig.savefig(buf, format="svg", bbox_inches="tight")
    return buf.getvalue()


F = TypeVar("F", bound=Callable[..., Figure])


def styled(fn: F) -> F:
    """Draw `fn`'s figure with the report's font sizes."""

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Figure:
        with matplotlib.rc_context(STYLE):
            return fn(*args, **kwargs)

    return cast(F, wrapper)


@styled
def power_vs_distance(group: GroupResult, max_points: int = 20_000) -> Figure:
    """Received power (dBm) vs log distance per route: samples, local means, path-loss line."""
    frame = group.frame
    fig = Figure(figsize=(8, 6.5))
    top, bottom = fig.subplots(2, 1, sharex=True, gridspec_kw={"height_ratios": [3, 1]})
    rng = np.random.default_rng(0)
    route_of_row = group.route_names()
    routes = list(dict.fromkeys(route_of_row.tolist()))
    colours = [f"C{i % 10}" for i in range(len(routes))]
    pl = group.path_loss
    for route, colour in zip(routes, colours, strict=True):
        sub = frame[route_of_row == route]
        if len(sub) > max_points // max(len(routes), 1):
            sub = sub.iloc[np.sort(rng.choice(len(sub), max_points // len(routes), replace=False))]
        top.scatter(sub["distance_m"], sub["power_db"], s=2, alpha=0.25, color=colour,
                    label=f"{route} samples" if len(routes) <= 6 else None, rasterized=True)
    local_cols = sorted((c for c in frame.columns if c.startswith("local_mean_")),
                        key=lambda c: float(c.split("_")[2]))
    for k, col in enumerate(local_cols[-2:]):
        order = np.argsort(frame["distance_m"].to_numpy())
        top.plot(frame["distance_m"].to_numpy()[order], frame[col].to_numpy()[order], ".",
                 ms=1.5, color=f"C{(k + 6) % 10}", alpha=0.6,
                 label=f"local mean {col.split('_')[2]}λ")
    d = frame["distance_m"].to_numpy()
    d = d[np.isfinite(d) & (d > 0)]
    if d.size and pl is not None:
        grid = np.geomspace(max(d.min(), 1e-3), d.max(), 200)
        top.plot(grid, pl.predict_db(grid), "k-", lw=2,
                 label=f"path loss β={pl.beta_db:.1f} dBm, η={pl.eta:.2f}")
        ds = group.dual_slope
        if ds is not None and ds.selected:
            lg = np.log10(grid)
            mu = ds.beta_db - 10 * ds.eta1 * lg - 10 * (ds.eta2 - ds.eta1) * np.maximum(
                0.0, lg - math.log10(ds.break_m))
            top.plot(grid, mu, "k--", lw=1.5, label=f"dual slope, d_b={ds.break_m:.1f} m")
        if pl.sensitivity_dbm is not None:
            top.axhline(pl.sensitivity_dbm, color="r", ls=":", label="sensitivity")
        ok = np.isfinite(frame["power_db"]) & (frame["distance_m"] > 0)
        resid = frame["power_db"][ok] - pl.predict_db(frame["distance_m"][ok])
        bottom.scatter(frame["distance_m"][ok], resid, s=2, alpha=0.2, color="C0", rasterized=True)
        bottom.axhline(0.0, color="k", lw=1)
    top.set_xscale("log")
    top.set_ylabel("received power (dBm)")
    top.legend(fontsize=9, markerscale=4, loc="upper right")
    top.set_title("Received power vs distance")
    bottom.set_xlabel("3-D distance (m)")
    bottom.set_ylabel("residual (dB)")
    return fig


@styled
def fading(group: GroupResult, max_sections: int = 2) -> Figure:
    """pdf and cdf of the normalised envelope r with the Nakagami and lognormal fits."""
    fits = [f for f in [group.fading_all] if f is not None] + list(group.fading[:max_sections])
    if not fits:
        raise ValueError("no fading fit to draw")
    frame = group.frame
    col = f"local_mean_{fits[0].window_lambda:g}_db"
    pn = 10 ** ((frame["power_db"].to_numpy() - frame[col].to_numpy()) / 10)
    s = frame["route_s_m"].to_numpy()
    fig = Figure(figsize=(9, 2.8 * len(fits)))
    axes = np.atleast_2d(fig.subplots(len(fits), 2))
    for row, fit in zip(axes, fits, strict=True):
        sel = np.isfinite(pn) & (pn > 0)
        if fit.start_s_m is not None and fit.end_s_m is not None:
            sel &= (s >= fit.start_s_m) & (s <= fit.end_s_m)
        r = np.sqrt(pn[sel])
        grid = np.linspace(max(r.min(), 1e-3), r.max(), 300)
        scale = math.exp(fit.lognormal_mu)
        s_ln = fit.lognormal_sigma_db * math.log(10) / 20
        row[0].hist(r, bins=40, density=True, color="0.8", label="data")
        row[0].plot(grid, nakagami_pdf(grid, fit.m, fit.omega), "C0",
                    label=f"Nakagami m={fit.m:.2f}")
        row[0].plot(grid, stats.lognorm.pdf(grid, s_ln, 0, scale), "C3--",
                    label=f"lognormal σ={fit.lognormal_sigma_db:.1f} dB")
        row[0].set_ylabel("pdf")
        row[0].set_title(f"{fit.section}: n={fit.n}, n_eff={fit.n_eff:.0f}")
        row[0].legend(fontsize=9)
        rs = np.sort(r)
        row[1].plot(rs, (np.arange(rs.size) + 0.5) / rs.size, "k", lw=1, label="empirical")
        row[1].plot(grid, nakagami_cdf(grid, fit.m, fit.omega), "C0", label="Nakagami")
        row[1].plot(grid, stats.lognorm.cdf(grid, s_ln, 0, scale), "C3--", label="lognormal")
        row[1].set_ylabel("cdf")
        row[1].set_title(f"KS {fit.ks_nakagami:.3f} vs {fit.ks_lognormal:.3f}; "
                         f"ΔLL {fit.loglik_nakagami - fit.loglik_lognormal:.0f}")
    for ax in axes[-1]:
        ax.set_xlabel("normalised envelope r")
    return fig


@styled
def shadowing(group: GroupResult) -> Figure:
    """Shadowing residual pdf and cdf per window against the fitted Gaussian in dB."""
    if not group.shadowing:
        raise ValueError("no shadowing fit to draw")
    fig = Figure(figsize=(9, 3.2))
    pdf_ax, cdf_ax = fig.subplots(1, 2)
    for k, sh in enumerate(group.shadowing):
        r = sh.residual_db[np.isfinite(sh.residual_db)]
        grid = np.linspace(r.min(), r.max(), 300)
        label = f"{sh.window_lambda:g}λ ({sh.window_m:.3g} m): σ={sh.sigma_db:.2f} dB"
        pdf_ax.hist(r, bins=40, density=True, histtype="step", color=f"C{k}", label=label)
        pdf_ax.plot(grid, stats.norm.pdf(grid, sh.mean_db, r.std()), color=f"C{k}", ls="--")
        rs = np.sort(r)
        cdf_ax.plot(rs, (np.arange(rs.size) + 0.5) / rs.size, color=f"C{k}", lw=1)
        cdf_ax.plot(grid, stats.norm.cdf(grid, sh.mean_db, r.std()), color=f"C{k}", ls="--")
    pdf_ax.set_xlabel("shadowing residual (dB)")
    pdf_ax.set_ylabel("pdf")
    pdf_ax.legend(fontsize=9)
    cdf_ax.set_xlabel("shadowing residual (dB)")
    cdf_ax.set_ylabel("cdf (dashed: Gaussian)")
    return fig


@styled
def autocovariance(group: GroupResult) -> Figure:
    """ρ(h) vs Euclidean separation with pair counts, exponential LS and log-fit curves."""
    g = group.gudmundson
    if g is None:
        raise ValueError("no Gudmundson fit to draw")
    fig = Figure(figsize=(8, 3.8))
    ax = fig.subplots()
    ok = g.pairs >= g.min_pairs
    twin = ax.twinx()
    twin.bar(g.h_m[ok], g.pairs[ok], width=g.bin_m * 0.8, color="0.85", zorder=0)
    twin.set_ylabel("pairs per bin")
    ax.set_zorder(twin.get_zorder() + 1)
    ax.patch.set_visible(False)
    ax.plot(g.h_m[ok], g.rho[ok], "ko", ms=3, label="ρ(h) (lag 0 excluded)")
    h = np.linspace(0, g.h_max_m, 200)
    ax.plot(h, g.intercept_rho * np.exp(-h / g.xc_m), "C0",
            label=f"log-fit Xc={g.xc_m:.2f} m")
    if g.xc_exp_ls_m is not None and g.amplitude_exp_ls is not None:
        ax.plot(h, g.amplitude_exp_ls * np.exp(-h / g.xc_exp_ls_m), "C3--",
                label=f"exponential LS Xc={g.xc_exp_ls_m:.2f} m")
    ax.axhline(g.rho_min, color="0.5", ls=":", lw=1)
    ax.set_xlabel("Euclidean separation h (m)")
    ax.set_ylabel("normalised autocovariance ρ")
    ax.set_title(f"bins {g.bin_m:g} m to {g.h_max_m:.3g} m, ≥ {g.min_pairs} pairs")
    ax.legend(fontsize=9)
    return fig


@styled
def antennas(group: GroupResult) -> Figure:
    """Std around path loss per antenna configuration with CIs, and overlaid residual pdfs."""
    if not group.antennas:
        raise ValueError("no antenna fit to draw")
    fig = Figure(figsize=(9, 3.2))
    bar_ax, pdf_ax = fig.subplots(1, 2)
    names = [a.antenna for a in group.antennas]
    sig = [a.sigma_db for a in group.antennas]
    err = np.array([
        [a.sigma_db - a.sigma_ci_db[0], a.sigma_ci_db[1] - a.sigma_db] if a.sigma_ci_db else [0, 0]
        for a in group.antennas
    ]).T
    bar_ax.bar(names, sig, yerr=err, capsize=4, color=[f"C{k}" for k in range(len(names))])
    bar_ax.set_ylabel("σ about path loss (dB)")
    for k, a in enumerate(group.antennas):
        pdf_ax.hist(a.residual_db, bins=40, density=True, histtype="step", color=f"C{k}",
                    label=f"{a.antenna}: σ={a.sigma_db:.2f} dB")
    pdf_ax.set_xlabel("residual about path loss (dB)")
    pdf_ax.legend(fontsize=9)
    return fig


@styled
def power_map(group: GroupResult, floor_plan: Any | None = None, max_points: int = 50_000) -> Figure:
    """Colour map of received power over the plan, with TX positions and robot tracks."""
    frame = group.frame
    fig = Figure(figsize=(8, 6.8))
    ax = fig.subplots()
    if floor_plan is not None:
        for wall in getattr(floor_plan, "walls", []):
            pts = np.asarray(wall.points)
            ax.plot(pts[:, 0], pts[:, 1], color="0.3", lw=max(1.0, 10 * wall.thickness_m))
        for obstacle in getattr(floor_plan, "obstacles", []):
            poly = np.vstack([obstacle.polygon, obstacle.polygon[:1]])
            ax.fill(poly[:, 0], poly[:, 1], color="0.6", alpha=0.6)
    for _, sub in frame.groupby(["_route", "_link"], sort=False):
        ax.plot(sub["rx_x_m"], sub["rx_y_m"], color="0.7", lw=0.5)
    ok = frame[np.isfinite(frame["power_db"])]
    if len(ok) > max_points:
        ok = ok.iloc[np.sort(np.random.default_rng(0).choice(len(ok), max_points, replace=False))]
    sc = ax.scatter(ok["rx_x_m"], ok["rx_y_m"], c=ok["power_db"], s=4, cmap="viridis",
                    rasterized=True)
    fig.colorbar(sc, ax=ax, label="received power (dBm)")
    tx = frame[["tx_x_m", "tx_y_m"]].drop_duplicates()
    ax.scatter(tx["tx_x_m"], tx["tx_y_m"], marker="^", s=120, c="red", edgecolors="k",
               label="transmitter", zorder=5)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.legend(fontsize=9, loc="upper right")
    return fig


@styled
def power_along_routes(group: GroupResult, max_routes: int = 6, max_points: int = 5_000) -> Figure:
    """Received power (dBm) along each route (distance travelled, m): samples, the local means
    and the path-loss line at the same positions; the first `max_routes` routes."""
    frame = group.frame
    if "route_s_m" not in frame.columns or not len(frame):
        raise ValueError("no positions along a route in the table")
    route_of_row = group.route_names()
    routes = list(dict.fromkeys(route_of_row.tolist()))[:max_routes]
    fig = Figure(figsize=(8, 2.2 * len(routes) + 0.6))
    axes = fig.subplots(len(routes), 1, squeeze=False)[:, 0]
    local_cols = sorted((c for c in frame.columns if c.startswith("local_mean_")),
                        key=lambda c: float(c.split("_")[2]))
    pl = group.path_loss
    rng = np.random.default_rng(0)
    for ax, route in zip(axes, routes, strict=True):
        sub = frame[route_of_row == route].sort_values("route_s_m")
        s_m = sub["route_s_m"].to_numpy()
        shown = sub if len(sub) <= max_points else sub.iloc[np.sort(rng.choice(len(sub), max_points, replace=False))]
        ax.plot(shown["route_s_m"], shown["power_db"], ".", ms=2, alpha=0.35, color="C0",
                label="samples", rasterized=True)
        for k, col in enumerate(local_cols):
            ax.plot(s_m, sub[col], "-", lw=1.0 + 0.5 * k, color=f"C{k + 1}",
                    label=f"local mean {col.split('_')[2]}λ")
        if pl is not None:
            ax.plot(s_m, pl.predict_db(sub["distance_m"].to_numpy()), "k--", lw=1.5, label="path loss")
        ax.set_ylabel("dBm")
        ax.set_title(f"route {route}", fontsize=9, loc="left")
    axes[-1].set_xlabel("distance along the route (m)")
    axes[0].legend(fontsize=9, ncol=3, loc="upper right")
    fig.tight_layout()
    return fig


FIGURES: dict[str, tuple[str, Callable[..., Figure]]] = {
    "power_along_routes": ("Received power along each route", power_along_routes),
    "power_vs_distance": ("Received power vs distance", power_vs_distance),
    "fading": ("Small-scale fading: pdf and cdf", fading),
    "shadowing": ("Shadowing per window", shadowing),
    "autocovariance": ("Shadowing autocovariance (Gudmundson)", autocovariance),
    "antennas": ("Antenna comparison", antennas),
    "power_map": ("Received power over the floor plan", power_map),
}
