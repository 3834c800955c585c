"""The table of bench/README.md from the latest results in bench/results/*.json: every goal, the
measured figure, the ratio (>= 1: met), whether the result's checks passed, and the machine's
load when it ran. Run the benchmarks first (`make bench`), then:

    python bench/summary.py            # prints the Markdown table
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

RESULTS = Path(__file__).resolve().parent / "results"


def _num(x: float) -> str:
    return f"{x:,.0f}" if abs(x) >= 1_000 else f"{x:.3g}"


def rows() -> list[list[str]]:
    out = []
    for path in sorted(RESULTS.glob("*.json")):
        doc = json.loads(path.read_text())
        load = doc.get("load_average_before") or [float("nan")]
        if "goals" in doc:  # benchlib
            checks = doc.get("checks", [])
            ok = all(c["ok"] for c in checks)
            for g in doc["goals"]:
                sign = ">=" if g["higher_is_better"] else "<="
                goal = g.get("peer") or f"{sign} {_num(g['goal'])} {g['unit']}"
                out.append([path.stem, g["name"], goal, f"{_num(g['measured'])} {g['unit']}",
                            f"{g['ratio']:.2f}", f"{sum(c['ok'] for c in checks)}/{len(checks)}"
                            + ("" if ok else " FAILED"), f"{load[0]:.1f}"])
    return out


def main() -> int:
    table = rows()
    print("| benchmark | goal of | goal | measured | ratio | checks | load |")
    print("|---|---|---|---|---|---|---|")
    for r in table:
        print("| " + " | ".join(r) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
