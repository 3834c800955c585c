"""Check that the built command-line reference has a section for every `daq` command.

Walks the click tree the way the shell does (`list_commands` / `get_command`, which loads the
lazily imported groups) and looks for each command's anchor in the built page.

    python scripts/check_cli_docs.py site/reference/cli/index.html
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

import click

from daq.cli import main


def command_paths(group: click.Command, prefix: tuple[str, ...] = ("daq",)) -> list[tuple[str, ...]]:
    """Every command path below `group`, the group itself included."""
    paths = [prefix]
    if isinstance(group, click.Group):
        ctx = click.Context(group, info_name=prefix[-1])
        for name in group.list_commands(ctx):
            sub = group.get_command(ctx, name)
            if sub is not None and not sub.hidden:
                paths.extend(command_paths(sub, prefix + (name,)))
    return paths


def main_check(page: Path) -> int:
    html = page.read_text(encoding="utf-8")
    ids = set(re.findall(r'id="([^"]+)"', html))
    missing = [" ".join(p) for p in command_paths(main) if "-".join(p) not in ids]
    if missing:
        print(f"{page}: no section for: {', '.join(missing)}", file=sys.stderr)
        return 1
    print(f"{page}: all {len(command_paths(main))} commands documented")
    return 0


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit("usage: check_cli_docs.py SITE/reference/cli/index.html")
    sys.exit(main_check(Path(sys.argv[1])))
