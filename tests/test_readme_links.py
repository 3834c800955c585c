"""The README's relative links (to docs/*.md, as GitHub shows them) point at files and headings
that exist; the docs site itself is checked by `mkdocs build --strict` in `make docs`."""

from __future__ import annotations

import re
import unicodedata
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
LINK = re.compile(r"\]\(([^)\s]+)\)")


def _slug(heading: str) -> str:
    """Heading anchor as Python-Markdown's toc extension makes it."""
    text = unicodedata.normalize("NFKD", heading).encode("ascii", "ignore").decode()
    text = re.sub(r"[^\w\s-]", "", text).strip().lower()
    return re.sub(r"[-\s]+", "-", text)


def _anchors(markdown: Path) -> set[str]:
    out = set()
    in_code = False
    for line in markdown.read_text(encoding="utf-8").splitlines():
        if line.startswith("```"):
            in_code = not in_code
        elif not in_code and line.startswith("#"):
            out.add(_slug(line.lstrip("#").replace("`", "")))
        out.update(re.findall(r"\{\s*#([\w-]+)\s*\}", line))
    return out


def test_slug_matches_toc_convention() -> None:
    assert _slug("Datasets: many runs, analysed out of core") == "datasets-many-runs-analysed-out-of-core"
    assert _slug("Calibrate µs ↔ degrees") == "calibrate-s-degrees"


def test_readme_links_resolve() -> None:
    readme = ROOT / "README.md"
    links = [t for t in LINK.findall(readme.read_text(encoding="utf-8"))
             if not re.match(r"[a-z]+:", t)]
    assert any(t.startswith("docs/") for t in links)
    broken = []
    for target in links:
        path, _, anchor = target.partition("#")
        file = (readme.parent / path) if path else readme
        if not file.exists():
            broken.append(target)
        elif anchor and file.suffix == ".md" and anchor not in _anchors(file):
            broken.append(target)
    assert not broken, f"README.md links to missing files or headings: {broken}"
