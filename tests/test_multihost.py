"""A federated run over three "hosts": network namespaces joined by veth pairs and a bridge.

host 1 runs the simulator of agent0's robot, host 2 the aggregator and agent0, host 3 agent1
and a second simulator for agent1's robot (two simulator hosts split the robots); they share
one multicast URL with ttl=1, as machines of one LAN do. The bridge lives in the test's own
private network namespace (the lcm_bus fixture), so nothing reaches a real interface.
"""

from __future__ import annotations

import csv
import os
import subprocess
import sys

import pytest

LAN_URL = "udpm://239.255.76.67:7667?ttl=1"
ROUNDS = 2


def ip(*args: str, netns: str | None = None) -> None:
    argv = ["ip", *(["-n", netns] if netns else []), *args]
    done = subprocess.run(argv, capture_output=True, text=True)
    assert done.returncode == 0, f"{' '.join(argv)}: {done.stderr}"


@pytest.fixture
def three_hosts(lcm_bus):
    tag = f"{os.getpid() % 100000}"
    hosts = [f"fgrl{tag}h{i}" for i in (1, 2, 3)]
    ip("link", "add", f"br{tag}", "type", "bridge")
    ip("link", "set", f"br{tag}", "type", "bridge", "mcast_snooping", "0")  # no IGMP querier here
    ip("link", "set", f"br{tag}", "up")
    try:
        for i, host in enumerate(hosts, start=1):
            ip("netns", "add", host)
            ip("link", "add", f"v{tag}h{i}", "type", "veth", "peer", "name", "eth0", "netns", host)
            ip("link", "set", f"v{tag}h{i}", "master", f"br{tag}", "up")
            ip("addr", "add", f"10.77.0.{i}/24", "dev", "eth0", netns=host)
            ip("link", "set", "eth0", "up", netns=host)
            ip("link", "set", "lo", "up", netns=host)
            ip("route", "add", "224.0.0.0/4", "dev", "eth0", netns=host)
        yield hosts
    finally:
        for host in hosts:
            subprocess.run(["ip", "netns", "del", host], capture_output=True)
        subprocess.run(["ip", "link", "del", f"br{tag}"], capture_output=True)


def test_simulator_aggregator_and_agents_on_three_hosts_finish_a_federated_run(three_hosts, tmp_path):
    h1, h2, h3 = three_hosts
    common = ["--lcm-url", LAN_URL, "--algo", "fgrl", "--agents", "2", "--envs", "env1,env2", "--rounds",
              str(ROUNDS), "--episodes-per-round", "2", "--max-steps", "60", "--round-timeout", "120"]  # fmt: skip

    def on(host, run_dir, *args):
        argv = ["ip", "netns", "exec", host, sys.executable, "-m", "fgrl.run.launch", "--run-dir", str(run_dir),
                *common, *args]  # fmt: skip
        return subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)

    sims = [on(h1, tmp_path / "host1", "--role", "sim", "--agent-ids", "0"),
            on(h3, tmp_path / "host3-sim", "--role", "sim", "--agent-ids", "1")]  # fmt: skip
    aggregator = on(h2, tmp_path / "host2-aggregator", "--role", "aggregator")
    agent0 = on(h2, tmp_path / "host2-agents", "--role", "agent", "--agent-ids", "0")
    agent1 = on(h3, tmp_path / "host3-agents", "--role", "agent", "--agent-ids", "1")
    try:
        for name, proc in [("agent0", agent0), ("agent1", agent1), ("aggregator", aggregator)]:
            out, err = proc.communicate(timeout=300)
            assert proc.returncode == 0, f"{name}: {err[-3000:]}"
    finally:
        for proc in (agent0, agent1, aggregator):
            if proc.poll() is None:
                proc.kill()
        for sim in sims:
            sim.terminate()
            _, sim_err = sim.communicate(timeout=30)
            assert sim.returncode == 0, sim_err[-2000:]
    rounds = list(csv.DictReader((tmp_path / "host2-aggregator" / "aggregator" / "rounds.csv").open()))
    assert sorted((int(r["round"]), r["agent"]) for r in rounds) == [
        (m, a) for m in range(1, ROUNDS + 1) for a in ("agent0", "agent1")
    ]
    assert all(r["arrived"] == "1" for r in rounds)
    for host, agent in [("host2-agents", "agent0"), ("host3-agents", "agent1")]:
        episodes = list(csv.DictReader((tmp_path / host / agent / "episodes.csv").open()))
        assert len(episodes) == 2 * ROUNDS
        assert not (tmp_path / host / "sim.log").exists()  # no simulator on the agents' hosts
    assert (tmp_path / "host2-aggregator" / "aggregator" / "global-policy.pt").exists()
