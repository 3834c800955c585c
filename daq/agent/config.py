"""The agent's configuration file: which robot it serves, where it listens, which key it uses.

```yaml
system_id: 2                       # MAVLink system id of this robot (1-254)
listen: udp:127.0.0.1:14561        # or tcp:HOST:PORT; `daq agent serve --bind` replaces HOST
key_file: rx1.key                  # relative to this file; must be private (chmod 600)
robot:                             # the keys of a campaign file's robots.<name> entry
  name: rx1
  role: rx
  base: {url: /dev/ttyUSB0?baud=9600}
  servo: {url: /dev/ttyACM0?baud=57600, min_deg: -60, max_deg: 60}
  rssi: {source: serial, url: /dev/ttyUSB1?baud=115200}
  start_pose: {x_m: 0.0, y_m: 0.0, heading_deg: 0.0}
```
Errors name the file, the line and the field, like campaign files.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from daq.agent.link import LinkAddress, LinkError
from daq.campaign.spec import RobotSpec, SpecError, _Ctx, _marks, _robots
from daq.yamlsafe import YamlError, compose_yaml, read_yaml_text


@dataclass(frozen=True)
class AgentConfig:
    """A validated agent configuration."""

    source: str
    system_id: int
    listen: LinkAddress
    key_file: Path
    robot: RobotSpec


def load_agent_config(path: str | Path, *, bind: str | None = None) -> AgentConfig:
    """Read and validate an agent configuration file; `bind` replaces the listen host."""
    path = Path(path)
    try:
        text = read_yaml_text(path, what="the agent configuration")
    except YamlError as exc:
        raise SpecError(str(exc)) from None
    return parse_agent_config(text, source=str(path), base_dir=path.parent, bind=bind)


def parse_agent_config(text: str, *, source: str = "<agent config>", base_dir: str | Path | None = None,
                       bind: str | None = None) -> AgentConfig:
    try:
        data, node = compose_yaml(text, source=source)
    except YamlError as exc:
        raise SpecError(str(exc)) from None
    if node is None:
        raise SpecError(f"{source}:1: the agent configuration is empty")
    base = Path(base_dir) if base_dir is not None else Path.cwd()
    ctx = _Ctx(source, _marks(node))
    top = ctx.mapping(data, (), {"system_id": True, "listen": True, "key_file": True, "robot": True})
    system_id = ctx.integer(top["system_id"], ("system_id",), min_value=1)
    if system_id > 254:
        raise ctx.error(("system_id",), f"expected a MAVLink system id 1-254, got {system_id}")
    listen_text = ctx.string(top["listen"], ("listen",))
    try:
        listen = LinkAddress.parse(listen_text)
    except LinkError as exc:
        raise ctx.error(("listen",), str(exc)) from None
    if bind is not None:
        listen = LinkAddress(listen.scheme, bind, listen.port)
    key_file = base / ctx.string(top["key_file"], ("key_file",))
    robot_map = ctx.mapping(top["robot"], ("robot",), {
        "name": True, "role": True, "base": True, "servo": False, "rssi": False, "antenna": False,
        "start_pose": False, "calibration": False})
    name = ctx.string(robot_map["name"], ("robot", "name"))
    # reuse the campaign file's robot validation; report paths as robot.<field>
    rest = {k: v for k, v in robot_map.items() if k != "name"}
    shifted = _Ctx(source, {("robots", name) + p[1:]: line for p, line in ctx.marks.items()
                            if p[:1] == ("robot",)})
    robots = _robots(shifted, {name: rest}, ("robots",), base)
    return AgentConfig(source=source, system_id=system_id, listen=listen, key_file=key_file,
                       robot=robots[name])
