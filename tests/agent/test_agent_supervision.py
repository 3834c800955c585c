"""Agents started for a `--sim --agents` run end with their supervisor, even after kill -9,
and leave no key behind."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from daq.clock import RealClock
from daq.sim.pioneer import PioneerModel, PioneerSimServer

SUPERVISOR = """
import json, sys, time
from pathlib import Path
from daq.agent.launch import AgentLauncher
from daq.campaign.spec import parse_campaign
spec = parse_campaign(sys.argv[1], source="c.yaml", base_dir=".")
launcher = AgentLauncher(sim_agents=True, workdir=sys.argv[3])
url, key = launcher._start_agent(spec, spec.robots["rx1"], {"base": sys.argv[2]}, None, 1.0, system_id=3)
print(json.dumps({"agent_pid": launcher.processes["rx1"].pid, "url": url}), flush=True)
time.sleep(600)
"""

CAMPAIGN = """\
campaign: supervision
floor_plan: {bounds_m: [0, 0, 8, 6]}
transmitter: {id: ap, position_m: [1, 1], antenna: {height_m: 1.5}}
robots:
  rx1: {role: rx, start_pose: {x_m: 1.0, y_m: 2.0}}
measurement: {mode: stop, packets_per_stop: 5, dwell_s: 0.2, sample_rate_hz: 20}
plan: {kind: survey, speed_m_s: 0.5, routes: [{name: a, points_m: [[1.0, 2.0], [2.0, 2.0]]}]}
"""


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:  # a zombie (exited, not yet reaped by init) is gone too
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def test_kill_9_of_the_supervisor_ends_its_agents_and_removes_keys(tmp_path: Path) -> None:
    sim = PioneerSimServer(PioneerModel(seed=3), clock=RealClock())
    _, port = sim.serve_tcp("127.0.0.1", 0)
    workdir = tmp_path / "agents"
    workdir.mkdir()
    supervisor = subprocess.Popen(
        [sys.executable, "-c", SUPERVISOR, CAMPAIGN, f"socket://127.0.0.1:{port}", str(workdir)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    agent_pid = None
    try:
        assert supervisor.stdout is not None
        line = supervisor.stdout.readline()
        assert line, supervisor.communicate(timeout=30)[1]
        agent_pid = json.loads(line)["agent_pid"]
        assert "system_id=3" in json.loads(line)["url"]
        assert _alive(agent_pid)
        assert list(workdir.glob("*.key")) == []  # read by both ends, gone from disk
        supervisor.send_signal(signal.SIGKILL)
        supervisor.communicate(timeout=30)
        deadline = time.monotonic() + 30
        while _alive(agent_pid) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not _alive(agent_pid), "the agent outlived its supervisor"
        assert "supervisor gone" in (workdir / "rx1-agent.log").read_text()
    finally:
        if supervisor.poll() is None:
            supervisor.kill()
            supervisor.communicate()
        if agent_pid is not None and _alive(agent_pid):
            os.kill(agent_pid, signal.SIGKILL)
        sim.stop()
