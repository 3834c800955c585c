"""The `daq` command line. Thin: each command group lives in its own module, loaded lazily."""

from __future__ import annotations

import importlib
import logging
import sys
from typing import Any, TextIO

import click

from daq import __version__

# name -> ("module:attribute", summary); a module is imported only when its command runs, so
# `daq --help` lists the summaries without importing any group (tests check they match).
COMMANDS: dict[str, tuple[str, str]] = {
    "sim": ("daq.cli.sim:sim",
            "Serve simulated devices (Pioneer base, antenna servo, radio channel)."),
    "pioneer": ("daq.cli.pioneer:pioneer",
                "Pioneer 3-AT base over P2OS/ARCOS: info, drive, rotate, monitor."),
    "servo": ("daq.cli.servo:servo", "Antenna servo node: MAVLink 2 over serial at 57 600 baud."),
    "rssi": ("daq.cli.rssi:rssi",
             "Read received signal strength from Linux sources, sensors or the simulator."),
    "beacon": ("daq.cli.beacon:beacon", "Send measurement beacons."),
    "campaign": ("daq.cli.campaign:campaign",
                 "Plan, run and resume measurement campaigns (YAML files, see README "
                 "'Campaign files')."),
    "runs": ("daq.cli.runs:runs", "List and inspect recorded runs (journals under a runs folder)."),
    "export": ("daq.cli.runs:export",
               "Write the measurement table of RUN (one row per RSSI sample) to OUT, or add it "
               "to a dataset."),
    "analyze": ("daq.cli.analyze:analyze",
                "Fit path loss, shadowing, Xc, fading and antennas; write a JSON file and an "
                "HTML report."),
    "calibrate": ("daq.cli.calibrate:calibrate",
                  "Calibrate odometry and gyro of a Pioneer, or check it (error per metre of "
                  "straight)."),
    "map": ("daq.cli.mapping:map_group",
            "Reconstruct obstacle maps (dB/m per cell) from RSSI between robot pairs; run "
            "studies."),
    "agent": ("daq.cli.agent:agent", "Robot-side agent: one robot's devices over signed MAVLink 2."),
    "demo": ("daq.cli.demo:demo",
             "Odometry check, then the demo campaign on simulators, its table, analysis and "
             "report."),
}


def _shorten(text: str, limit: int) -> str:
    """`text` cut at a word boundary to at most `limit` characters, with "..." when cut."""
    if len(text) <= limit:
        return text
    cut = text[: max(0, limit - 3)].rsplit(" ", 1)[0].rstrip(" ,;:")
    return cut + "..."


class LazyGroup(click.Group):
    """A click group whose subcommands are imported on first use."""

    def __init__(self, *args: Any, lazy: dict[str, tuple[str, str]] | None = None,
                 prefix: str = "", **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.lazy = dict(lazy or {})
        self.prefix = prefix  # command path of this group below `daq` ("" for `daq` itself)

    def list_commands(self, ctx: click.Context) -> list[str]:
        return sorted(set(super().list_commands(ctx)) | set(self.lazy))

    def get_command(self, ctx: click.Context, cmd_name: str) -> click.Command | None:
        if cmd_name in self.lazy:
            target = self.lazy[cmd_name][0]
            module_name, attr = target.split(":")
            module = importlib.import_module(module_name)
            command = getattr(module, attr)
            if not isinstance(command, click.Command):
                raise TypeError(f"{target} is not a click command")
            from daq.cli.examples import attach_examples

            return attach_examples(command, f"{self.prefix} {cmd_name}".strip())
        return super().get_command(ctx, cmd_name)

    def invoke(self, ctx: click.Context) -> object:
        """Run the command; a package error that no command turned into a message becomes one,
        with the exit code of its family (`daq.errors.exit_code_of`), instead of a traceback."""
        from daq.errors import DaqError, exit_code_of

        try:
            return super().invoke(ctx)
        except DaqError as exc:
            click.echo(f"Error: {exc}", err=True)
            ctx.exit(exit_code_of(exc))

    def format_commands(self, ctx: click.Context, formatter: click.HelpFormatter) -> None:
        limit = formatter.width - 20
        rows = []
        for name in self.list_commands(ctx):
            if name in self.lazy:
                summary = self.lazy[name][1]
                rows.append((name, _shorten(summary, limit)))
                continue
            command = self.get_command(ctx, name)
            if command is not None and not command.hidden:
                rows.append((name, command.get_short_help_str(limit=limit)))
        if rows:
            with formatter.section("Commands"):
                formatter.write_dl(rows)


class _StderrHandler(logging.StreamHandler[TextIO]):
    """Writes to whatever `sys.stderr` is at the time of the record (click's test runner
    swaps it per invocation)."""

    @property
    def stream(self) -> TextIO:
        return sys.stderr

    @stream.setter
    def stream(self, value: TextIO) -> None:
        pass


def configure_logging(verbose: int = 0, quiet: bool = False) -> None:
    """Log records of `daq` to stderr: warnings by default, -v info, -vv debug, -q errors only."""
    level = logging.ERROR if quiet else max(logging.DEBUG, logging.WARNING - 10 * verbose)
    root = logging.getLogger()
    handler = next((h for h in root.handlers if isinstance(h, _StderrHandler)), None)
    if handler is None:
        handler = _StderrHandler()
        handler.setFormatter(logging.Formatter("%(levelname)s %(name)s: %(message)s"))
        root.addHandler(handler)
    # on the handler too: libraries that set their own loggers' levels (distributed logs at
    # info) must not reach stderr below the asked level
    handler.setLevel(level)
    root.setLevel(level)


@click.group(cls=LazyGroup, lazy=COMMANDS, epilog=(
    "Exit codes: 0 done; 1 a device, link or data error; 2 a usage or configuration error; "
    "3 a campaign paused or aborted that `daq campaign resume` can finish. Run "
    "`daq COMMAND --help` for a command's options and examples."))
@click.version_option(__version__, prog_name="daq")
@click.option("-v", "--verbose", count=True, help="More log output on stderr (-v info, -vv debug).")
@click.option("-q", "--quiet", is_flag=True, help="Only errors on stderr.")
def main(verbose: int, quiet: bool) -> None:
    """Drivers, simulators and campaigns for wireless channel measurements with mobile robots."""
    configure_logging(verbose, quiet)
