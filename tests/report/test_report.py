"""The HTML report embeds all seven figure types and every table; the JSON holds every number."""

from __future__ import annotations

import base64
import json
import re
from pathlib import Path

import pandas as pd

from daq.analysis.pipeline import AnalysisConfig, analyze_table
from daq.floorplan import FloorPlan
from daq.report import render_figures, render_html, write_report
from daq.report.figures import FIGURES

FAST = AnalysisConfig(n_boot=100, xc_boot=50, gof_boot=20, pool_chains=True)
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _images(html: str) -> list[tuple[str, bytes]]:
    found = re.findall(r"<img alt='([^']*)' src='data:image/png;base64,([^']*)'>", html)
    return [(alt, base64.b64decode(data)) for alt, data in found]


def test_report_embeds_every_figure_and_table(survey_table: pd.DataFrame) -> None:
    plan = FloorPlan.from_mapping({
        "name": "test", "bounds_m": [-30, -30, 30, 30],
        "walls": [{"points": [[-10, 5], [10, 5]], "thickness_m": 0.2,
                   "attenuation_db_per_m": 20.0}],
    }, source="test")
    result = analyze_table(survey_table, FAST)
    html = render_html(result, floor_plan=plan)
    images = _images(html)
    titles = [t for t, _ in FIGURES.values()]
    assert [alt for alt, _ in images] == titles
    assert all(png.startswith(PNG_MAGIC) and len(png) > 5000 for _, png in images)
    for text in ("Path loss", "95% CI", "Shadowing per window", "Decorrelation distance",
                 "Small-scale fading", "NMSE_pdf: 40 equal bins", "omni-dir", "omni-omni",
                 "route-block bootstrap", "package_version", "windows_lambda"):
        assert text in html, text
    assert "not drawn" not in html


def test_a_figure_that_cannot_be_drawn_is_named(survey_table: pd.DataFrame) -> None:
    tiny = survey_table.iloc[:30]
    result = analyze_table(tiny, FAST)
    figures = render_figures(result.pooled)
    assert figures["!autocovariance"] == "no Gudmundson fit to draw"
    assert "power_vs_distance" in figures
    html = render_html(result)
    assert "not drawn" in html and "Fits that could not be made" in html


def test_write_report_writes_json_and_html(tmp_path: Path, survey_table: pd.DataFrame) -> None:
    result = analyze_table(survey_table.iloc[::3], AnalysisConfig(n_boot=50, xc_boot=0, pool_chains=True,
                                                                  gof_boot=0, by=("route",)))
    write_report(result, tmp_path / "out" / "r.html", tmp_path / "out" / "r.json",
                 figure_groups=1)
    doc = json.loads((tmp_path / "out" / "r.json").read_text())
    assert [g["group"] for g in doc["groups"]] == [{"route": f"r{k}"} for k in range(4)]
    assert {a["antenna"] for a in doc["antennas"]} == {"omni-dir", "omni-omni"}
    html = (tmp_path / "out" / "r.html").read_text()
    assert html.startswith("<!DOCTYPE html>") and html.rstrip().endswith("</html>")
    assert len(_images(html)) == 2 * len(FIGURES)  # pooled and the first group
    assert "Figures are drawn for the first 1 groups only" in html
    assert not list((tmp_path / "out").glob(".*.tmp"))
    # each embedded figure also beside the report, as PNG and as SVG with its text as text
    saved = sorted(p.name for p in (tmp_path / "out" / "r_figures").iterdir())
    drawn = [k for k in FIGURES if f"pooled_{k}.png" in saved]
    assert len(drawn) >= 5 and len(saved) % 2 == 0
    for key in drawn:
        assert (tmp_path / "out" / "r_figures" / f"pooled_{key}.png").read_bytes().startswith(PNG_MAGIC)
        svg = (tmp_path / "out" / "r_figures" / f"pooled_{key}.svg").read_text()
        assert svg.lstrip().startswith("<?xml") and "<text" in svg
    assert f"route-r0_{drawn[0]}.svg" in saved


def test_figures_are_matplotlib_figures_legible_at_full_size(survey_table: pd.DataFrame) -> None:
    from matplotlib.figure import Figure
    from matplotlib.text import Text

    from daq.report.figures import MIN_FONT_PT, to_png

    result = analyze_table(survey_table, FAST)
    for key, (_, fn) in FIGURES.items():
        fig = fn(result.pooled)
        assert isinstance(fig, Figure), key
        sizes = [t.get_fontsize() for t in fig.findobj(Text) if t.get_text().strip()]
        assert sizes and min(sizes) >= MIN_FONT_PT, (key, min(sizes))
        width_px = fig.get_figwidth() * 110
        assert width_px >= 800 and to_png(fig).startswith(PNG_MAGIC), key


def test_kolakowski_report_renders_every_figure_type(kolakowski: pd.DataFrame) -> None:
    config = AnalysisConfig(d_min_m=0.0, n_boot=50, xc_boot=0, gof_boot=0, pool_chains=True)
    result = analyze_table(kolakowski[kolakowski["tx_id"] == "1"], config)
    images = _images(render_html(result))
    assert len(images) == len(FIGURES)
