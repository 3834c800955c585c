"""Option values shared by several commands, parsed one way everywhere."""

from __future__ import annotations

import click


def parse_hostport(value: str, param_hint: str = "--tcp") -> tuple[str, int]:
    """`HOST:PORT` (port 0: any free port) -> (host, port); a clear usage error otherwise."""
    host, sep, port = value.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 <= int(port) <= 65535:
        raise click.BadParameter(f"expected HOST:PORT such as 127.0.0.1:8101, got {value!r}",
                                 param_hint=param_hint)
    return host, int(port)
