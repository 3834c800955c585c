"""One self-contained HTML channel report: header, tables with CIs, warnings, embedded figures."""

from __future__ import annotations

import base64
import html
import json
import math
import re
from collections.abc import Callable, Iterable, Sequence
from dataclasses import asdict
from pathlib import Path
from typing import Any

from matplotlib.figure import Figure

from daq.analysis.fit_quality import MSE_CDF_DEFINITION, NMSE_DEFINITION
from daq.analysis.pipeline import AnalysisResult, GroupResult, truth_rows
from daq.report.figures import FIGURES, to_png, to_svg

STYLE = """
body{font-family:system-ui,sans-serif;max-width:1100px;margin:2em auto;padding:0 1em;color:#222}
h1{border-bottom:2px solid #336}h2{color:#336;margin-top:2em}h3{color:#446}
table{border-collapse:collapse;margin:.5em 0 1em;font-size:.85em}
td,th{border:1px solid #ccc;padding:.25em .5em;text-align:right}th{background:#eef}
td.l,th.l{text-align:left}.warn{color:#a60}.err{color:#b00}
figure{margin:1em 0}figcaption{font-size:.85em;color:#555}img{max-width:100%}
.note{font-size:.85em;color:#555}
"""


def _esc(value: object) -> str:
    return html.escape(str(value))


def _num(value: object, digits: int = 3) -> str:
    if value is None:
        return "–"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if not math.isfinite(value):
            return "–"
        if abs(value) < 1e-3 or abs(value) >= 1e5:
            return f"{value:.{digits}g}"
        return f"{value:.{digits}f}"
    return _esc(value)


def _ci(ci: Sequence[float] | None, digits: int = 2) -> str:
    if not ci:
        return "–"
    return f"[{ci[0]:.{digits}f}, {ci[1]:.{digits}f}]"


def _table(headers: Sequence[str], rows: Iterable[Sequence[object]]) -> str:
    head = "".join(
        f"<th{' class=l' if i == 0 else ''}>{_esc(h)}</th>" for i, h in enumerate(headers)
    )
    body = []
    for row in rows:
        cells = []
        for i, v in enumerate(row):
            text = v if isinstance(v, str) and v.startswith("<") else (
                _esc(v) if isinstance(v, str) else _num(v))
            cells.append(f"<td{' class=l' if i == 0 else ''}>{text}</td>")
        body.append("<tr>" + "".join(cells) + "</tr>")
    return f"<table><tr>{head}</tr>{''.join(body)}</table>"


def _path_loss_rows(groups: Sequence[tuple[str, GroupResult]]) -> list[list[object]]:
    rows: list[list[object]] = []
    for name, g in groups:
        pl = g.path_loss
        if pl is None:
            reason = _esc(g.errors.get("path_loss"))
            rows.append([name, *["–"] * 10, f"<span class=err>{reason}</span>"])
            continue
        dual = g.dual_slope
        dual_text = (f"η1={dual.eta1:.2f}, η2={dual.eta2:.2f}, d_b={dual.break_m:.1f} m"
                     + (f" {_ci(dual.break_ci_m, 1)}" if dual.break_ci_m else "")
                     + (" (selected)" if dual.selected else " (not selected)")
                     + f"; {dual.criterion}"
                     + (f"; {dual.note}" if dual.note else "")) if dual else "–"
        rows.append([
            name, pl.method, pl.beta_db, _ci(pl.ci.get("beta_db")), pl.eta, _ci(pl.ci.get("eta")),
            pl.sigma_db, _ci(pl.ci.get("sigma_db")), pl.n,
            f"{pl.d_range_m[0]:.2f}–{pl.d_range_m[1]:.2f}",
            f"{pl.n_excluded} (< {pl.d_min_m:g} m); censored {pl.n_censored}",
            dual_text,
        ])
    return rows


def _group_section(name: str, g: GroupResult, figures: dict[str, str], lam: float) -> str:
    out = [f"<h2>{_esc(name)}</h2>"]
    out.append("<h3>Path loss</h3>")
    out.append(_table(
        ["group", "method", "β (dBm)", "β 95% CI", "η", "η 95% CI", "σ (dB)", "σ 95% CI", "n",
         "d (m)", "excluded", "dual slope"],
        _path_loss_rows([(name, g)]),
    ))
    if g.path_loss is not None:
        pl = g.path_loss
        out.append(f"<p class=note>CI method: {_esc(pl.ci_method)}"
                   + (f", B = {pl.block_m:.2f} m, {pl.n_blocks} blocks" if pl.block_m else "")
                   + f". OLS SE (independent residuals assumed, too small): β ±"
                   f"{pl.se_ols['beta_db']:.3f}, η ±{pl.se_ols['eta']:.3f}.</p>")
        if pl.beta_by_device_db:
            out.append("<p class=note>One β per device, common η (β above is their "
                       "sample-weighted mean): " + ", ".join(
                           f"{_esc(k)}: {v:.2f} dBm" for k, v in pl.beta_by_device_db.items())
                       + ".</p>")
    out.append("<h3>Shadowing per window</h3>")
    xc = g.gudmundson.xc_m if g.gudmundson else None
    out.append(_table(
        ["window (λ)", "W (m)", "σ_W (dB)", "η refit", "median N_W", "min N_W",
         "N_W below min", "Xc/W", "KS", "NMSE_pdf", "MSE_cdf"],
        [[sh.window_lambda, sh.window_m, sh.sigma_db, sh.eta, sh.median_n_window,
          sh.min_n_window, f"{sh.fraction_below_min_samples:.0%}",
          (xc / sh.window_m) if xc else None, sh.ks_normal, sh.nmse_pdf_normal,
          sh.mse_cdf_normal] for sh in g.shadowing],
    ))
    gd = g.gudmundson
    out.append("<h3>Decorrelation distance</h3>")
    if gd is not None:
        out.append(_table(
            ["estimate", "Xc (m)", "95% CI", "binning", "pairs", "L (m)", "L/Xc", "Xc/W"],
            [
                ["log-fit (default)", gd.xc_m, _ci(gd.ci), f"{gd.bin_m:g} m to {gd.h_max_m:.2f} m,"
                 f" ≥ {gd.min_pairs} pairs, ρ > {gd.rho_min}", gd.n_pairs, gd.route_length_m,
                 gd.route_length_m / gd.xc_m, gd.xc_m / gd.window_m if gd.window_m else None],
                ["exponential LS", gd.xc_exp_ls_m, "–", "pair-count weighted", gd.n_pairs, "", "",
                 ""],
                ["e⁻¹ crossing (diagnostic)", gd.xc_e1_crossing_m, "–", "biased low by nugget",
                 "", "", "", ""],
            ],
        ))
        out.append(f"<p class=note>CI: {_esc(gd.ci_method)}. Separation is planar Euclidean; "
                   "lag 0 excluded.</p>")
    else:
        out.append(f"<p class=err>{_esc(g.errors.get('gudmundson', 'not fitted'))}</p>")
    out.append("<h3>Small-scale fading</h3>")
    fits = ([g.fading_all] if g.fading_all else []) + list(g.fading)
    out.append(_table(
        ["section", "W (λ)", "n", "n_eff", "m̂", "m̂ 95% CI", "m̂ leakage-corr.", "its 95% CI",
         "m̂_bc", "m̂_INV", "K̂", "K clipped",
         "LL Nakagami", "LL lognormal", "KS Nak.", "KS logn.", "p_boot Nak.", "p_boot logn.",
         "NMSE_pdf Nak.", "MSE_cdf Nak."],
        [[f.section, f.window_lambda, f.n, f.n_eff, f.m, _ci(f.m_ci), f.m_leakage_corrected,
          _ci(f.m_leakage_ci), f.m_corrected, f.m_inv,
          f.k_rice,
          f.k_clipped, f.loglik_nakagami, f.loglik_lognormal, f.ks_nakagami, f.ks_lognormal,
          f.p_boot_nakagami, f.p_boot_lognormal, f.nmse_pdf_nakagami, f.mse_cdf_nakagami]
         for f in fits[:40]],
    ))
    if len(fits) > 40:
        out.append(f"<p class=note>{len(fits) - 40} more sections in the JSON file.</p>")
    out.append(f"<p class=note>{_esc(NMSE_DEFINITION)}; {_esc(MSE_CDF_DEFINITION)}; "
               "KS D = sup|F̂−F|; p_boot: parametric bootstrap of D with refitted parameters. "
               "m̂ CI: profile likelihood of the gamma shape with n_eff samples (n_eff from "
               "occupied λ/2 cells of the route). Leakage-corrected m̂ (all samples): Δ = ln m − "
               "ψ(m) less half the shadowing variance left inside the window (from σ_W and Xc) "
               "plus 1/(2mN) for the normalisation by N independent samples; its CI is the "
               "profile likelihood of the corrected Δ. "
               "m̂_bc = (n−3)/n·m̂ + 2/(3n) with n = n_eff = min(n, section length/(λ/2)). "
               "RSSI quantisation to 1 dB hardly matters and is not corrected.</p>")
    out.append("<h3>Antennas</h3>")
    out.append(_table(
        ["antenna", "n", "σ (dB)", "σ 95% CI", "β (dBm)", "η"],
        [[a.antenna, a.n, a.sigma_db, _ci(a.sigma_ci_db), a.beta_db, a.eta] for a in g.antennas],
    ))
    warnings = list(g.warnings)
    for obj in ([g.path_loss] if g.path_loss else []) + list(g.shadowing) + (
            [g.gudmundson] if g.gudmundson else []) + fits[:1] + list(g.antennas):
        warnings.extend(obj.warnings)
    if warnings:
        out.append("<h3>Warnings</h3><ul>" + "".join(
            f"<li class=warn>{_esc(w)}</li>" for w in dict.fromkeys(warnings)) + "</ul>")
    if g.errors:
        out.append("<h3>Fits that could not be made</h3><ul>" + "".join(
            f"<li class=err><b>{_esc(k)}</b>: {_esc(v)}</li>" for k, v in g.errors.items()
        ) + "</ul>")
    for key, (title, _) in FIGURES.items():
        if key in figures:
            out.append(f"<figure><img alt='{_esc(title)}' src='data:image/png;base64,"
                       f"{figures[key]}'><figcaption>{_esc(title)}</figcaption></figure>")
        elif f"!{key}" in figures:
            reason = _esc(figures["!" + key])
            out.append(f"<p class=err>figure “{_esc(title)}” not drawn: {reason}</p>")
    return "\n".join(out)


def _truth_section(result: AnalysisResult) -> str:
    """Each estimate beside the simulator's truth (pooled and per group)."""
    truth = result.truth or {}
    rows = []
    for name, g in [("pooled", result.pooled)] + [
            (", ".join(f"{k}={v}" for k, v in grp.label.items()), grp) for grp in result.groups]:
        for row in truth_rows(g, truth, result.config):
            covered = row["covered"]
            rows.append([name, row["parameter"], row["truth"], row["estimate"],
                         _ci(row["ci"], 3) if row["ci"] else "–",
                         "–" if covered is None else ("yes" if covered else "no"),
                         row["estimate_of"]])
    note = _esc(truth.get("source", "")) + ". " + _esc(truth.get("note", ""))
    return ("<h2>Simulator truth beside the estimates</h2>" + _table(
        ["group", "parameter", "truth", "estimate", "95% CI", "CI covers truth", "estimate of"],
        rows) + f"<p class=note>{note}</p>")


def render_figures(g: GroupResult, floor_plan: Any | None = None, *,
                   save_dir: Path | None = None, name: str = "pooled") -> dict[str, str]:
    """Base64 PNG per figure key; a figure that cannot be drawn is recorded under '!key'. With
    `save_dir`, each figure is also written there as NAME_KEY.png and NAME_KEY.svg."""
    out: dict[str, str] = {}
    for key, (_, fn) in FIGURES.items():
        try:
            call: Callable[..., Figure] = fn
            fig = call(g, floor_plan) if key == "power_map" else call(g)
        except (ValueError, KeyError, IndexError, TypeError) as exc:
            out[f"!{key}"] = str(exc) or type(exc).__name__
            continue
        png = to_png(fig)
        if save_dir is not None:
            stem = f"{_file_part(name)}_{key}"
            save_dir.mkdir(parents=True, exist_ok=True)
            (save_dir / f"{stem}.png").write_bytes(png)
            (save_dir / f"{stem}.svg").write_bytes(to_svg(fig))
        out[key] = base64.b64encode(png).decode("ascii")
    return out


def _file_part(label: str) -> str:
    """A group label ("tx_id=a, rx_id=b") as a file-name part ("tx_id-a_rx_id-b")."""
    return re.sub(r"[^A-Za-z0-9._-]+", "_", label.replace("=", "-")).strip("_") or "group"


def render_html(result: AnalysisResult, *, floor_plan: Any | None = None,
                figure_groups: int = 6, figure_dir: Path | None = None) -> str:
    """The whole report as one HTML string (figures embedded as base64 PNG; also written to
    `figure_dir` as PNG and SVG when given)."""
    prov = result.provenance
    parts = [f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>Channel report"
             f"</title><style>{STYLE}</style></head><body>",
             "<h1>Channel characterisation report</h1>"]
    header_rows = [[k, json.dumps(v) if not isinstance(v, str) else v] for k, v in prov.items()]
    header_rows += [[k, json.dumps(v) if not isinstance(v, str) else v]
                    for k, v in result.data.items()]
    parts.append("<h2>Data and provenance</h2>" + _table(["item", "value"], header_rows))
    if result.truth:
        parts.append(_truth_section(result))
    cfg = asdict(result.config)
    parts.append("<h2>Analysis configuration</h2>" + _table(
        ["setting", "value"], [[k, json.dumps(v)] for k, v in cfg.items()]))
    parts.append("<p class=note>Local means are formed in linear power over a window along "
                 "each route; path loss uses 3-D distance with d0 = 1 m; CIs are 95 % "
                 "route-block bootstrap percentiles (method and block length in each table).</p>")
    if result.groups:
        parts.append("<h2>Per-group path loss</h2>")
        parts.append(_table(
            ["group", "method", "β (dBm)", "β 95% CI", "η", "η 95% CI", "σ (dB)", "σ 95% CI",
             "n", "d (m)", "excluded", "dual slope"],
            _path_loss_rows([(", ".join(f"{k}={v}" for k, v in g.label.items()), g)
                             for g in result.groups]),
        ))
    lam = float(result.data.get("wavelength_m", 0.125))
    parts.append(_group_section("Pooled over all data", result.pooled,
                                render_figures(result.pooled, floor_plan, save_dir=figure_dir,
                                               name="pooled"), lam))
    for k, g in enumerate(result.groups):
        name = ", ".join(f"{a}={b}" for a, b in g.label.items())
        figs = (render_figures(g, floor_plan, save_dir=figure_dir, name=name)
                if k < figure_groups else {})
        parts.append(_group_section(name, g, figs, lam))
        if k >= figure_groups:
            parts.append("<p class=note>Figures are drawn for the first "
                         f"{figure_groups} groups only.</p>")
    parts.append("</body></html>")
    return "\n".join(parts)


def write_report(result: AnalysisResult, html_path: str | Path | None = None,
                 json_path: str | Path | None = None, *, floor_plan: Any | None = None,
                 figure_groups: int = 6) -> None:
    """Write the HTML report and/or the JSON file with every number (atomic rename).

    Figures are drawn for the pooled data and the first `figure_groups` groups; beside the
    HTML file they are also written as PNG and SVG in `<report>_figures/`.
    """
    if json_path is not None:
        _atomic_write(Path(json_path), json.dumps(result.to_dict(), indent=1, allow_nan=False))
    if html_path is not None:
        html = Path(html_path)
        _atomic_write(html, render_html(result, floor_plan=floor_plan, figure_groups=figure_groups,
                                        figure_dir=figure_dir(html)))


def figure_dir(html_path: str | Path) -> Path:
    """Where `write_report` puts the figures of the report at `html_path` as PNG and SVG."""
    p = Path(html_path)
    return p.with_name(f"{p.stem}_figures")


def _atomic_write(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text, encoding="utf-8")
    tmp.replace(path)
