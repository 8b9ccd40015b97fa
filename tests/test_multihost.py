"""A federated run over three "hosts": network namespaces joined by veth pairs and a bridge.

host 1 runs the simulator of agent0's robot, host 2 the aggregator and agent0, host 3 agent1
and a second simulator for agent1's robot (two simulator hosts split the robots); they share
one multicast URL with ttl=1, as machines of one LAN do. The bridge lives in the test's own
private network namespace (the lcm_bus fixture), so nothing reaches a real interface.
"""

from __future__ import annotations

import csv
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from cryptography.hazmat.primitives import serialization

LAN_URL = "udpm://239.255.76.67:7667?ttl=1"
ROUNDS = 2


def ip(*args: str, netns: str | None = None) -> None:
    argv = ["ip", *(["-n", netns] if netns else []), *args]
    done = subprocess.run(argv, capture_output=True, text=True)
    assert done.returncode == 0, f"{' '.join(argv)}: {done.stderr}"


def _lan(count: int):
    """count hosts as network namespaces on one bridge (10.77.0.1, .2, ...), torn down after."""
    tag = f"{os.getpid() % 100000}"
    hosts = [f"fgrl{tag}h{i}" for i in range(1, count + 1)]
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


@pytest.fixture
def three_hosts(lcm_bus):
    yield from _lan(3)


@pytest.fixture
def four_hosts(lcm_bus):
    yield from _lan(4)


@pytest.fixture
def run_key(tmp_path):
    """The run's key, made as docs/multi-host.md makes it (32 random bytes, taken as they are)."""
    path = tmp_path / "run.key"
    path.write_bytes(os.urandom(32))
    path.chmod(0o600)
    return path


def launch_on(host: str, run_dir, *args: str) -> subprocess.Popen:
    argv = ["ip", "netns", "exec", host, sys.executable, "-m", "fgrl.run.launch", "--run-dir", str(run_dir), *args]
    return subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def test_simulator_aggregator_and_agents_on_three_hosts_finish_a_federated_run(three_hosts, tmp_path, run_key):
    h1, h2, h3 = three_hosts
    common = ["--lcm-url", LAN_URL, "--auth-key", str(run_key), "--algo", "fgrl", "--agents", "2", "--envs",
              "env1,env2", "--rounds", str(ROUNDS), "--episodes-per-round", "2", "--max-steps", "60",
              "--round-timeout", "120"]  # fmt: skip

    def on(host, run_dir, *args):
        return launch_on(host, run_dir, *common, *args)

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
    # each role's summary.json describes that role
    agg = json.loads((tmp_path / "host2-aggregator" / "summary.json").read_text())
    assert agg["role"] == "aggregator" and agg["per_agent"] == {} and agg["agents_here"] == []
    assert agg["aggregator"]["rounds_closed"] == ROUNDS
    assert agg["aggregator"]["rounds_arrived"] == {"agent0": ROUNDS, "agent1": ROUNDS}
    agents = json.loads((tmp_path / "host3-agents" / "summary.json").read_text())
    assert agents["role"] == "agent" and list(agents["per_agent"]) == ["agent1"] == agents["agents_here"]
    sim = json.loads((tmp_path / "host1" / "summary.json").read_text())
    assert sim["role"] == "sim" and sim["simulator"]["robot_steps"] > 0 and sim["simulator"]["refused_bad_mac"] == 0


FORGE_MODELS = """
import os, sys, time
import lcm
from fgrl.transport import msgs
from fgrl.transport.auth import AuthLCM
url = sys.argv[1]
plain, wrong = lcm.LCM(url), AuthLCM(lcm.LCM(url), os.urandom(32))
c = msgs.model_chunk_t()
c.sender, c.round, c.kind, c.zeta, c.phi, c.transfer_id = "agent0", 1, c.LOCAL_MODEL, 1.0, 10.0, 7
c.total_bytes, c.digest, c.num_chunks, c.num_bytes, c.data = 4, "0" * 64, 1, 4, b"\\0\\0\\0\\0"
for _ in range(int(sys.argv[2])):
    c.utime = int(time.time() * 1e6)
    plain.publish("fgrl/FL/LOCAL", c.encode())
    wrong.publish("fgrl/FL/LOCAL", c.encode())
    time.sleep(0.2)
"""


def _episodes(run_dir) -> list[tuple[str, str, str]]:
    with (run_dir / "agent0" / "episodes.csv").open() as f:
        return [(r["outcome"], r["steps"], r["return"]) for r in csv.DictReader(f)]


def test_hosts_without_the_runs_key_are_refused_and_every_side_says_so(four_hosts, tmp_path, run_key, lcm_bus):
    """A wrong-key and a keyless agent host beside a keyed run: the simulator and the aggregator
    refuse them and say so, the intruders end with the reason, and the keyed run's episodes are
    those of the same run alone on one host."""
    h1, h2, h3, h4 = four_hosts
    run = ["--algo", "fgrl", "--agents", "1", "--envs", "env1", "--rounds", "1", "--episodes-per-round", "3",
           "--max-steps", "60", "--round-timeout", "60", "--eval-episodes", "0"]  # fmt: skip
    alone = subprocess.run([sys.executable, "-m", "fgrl.run.launch", "--run-dir", str(tmp_path / "alone"),
                            "--lcm-url", lcm_bus, *run], capture_output=True, text=True, timeout=300)  # fmt: skip
    assert alone.returncode == 0, alone.stderr[-3000:]

    keyed = ["--lcm-url", LAN_URL, "--auth-key", str(run_key), *run]
    wrong_key = tmp_path / "wrong.key"
    wrong_key.write_bytes(os.urandom(32))
    sim = launch_on(h1, tmp_path / "sim", *keyed, "--role", "sim")
    aggregator = launch_on(h2, tmp_path / "aggregator", *keyed, "--role", "aggregator")
    agent = launch_on(h2, tmp_path / "agent", *keyed, "--role", "agent")
    intruders = {
        "wrong key": launch_on(h3, tmp_path / "wrong", "--lcm-url", LAN_URL, "--auth-key", str(wrong_key), *run,
                               "--role", "agent", "--max-restarts", "0"),
        "no key": launch_on(h4, tmp_path / "keyless", "--lcm-url", LAN_URL, "--no-auth", *run, "--role", "agent",
                            "--max-restarts", "0"),
    }  # fmt: skip
    forger = subprocess.Popen(
        ["ip", "netns", "exec", h3, sys.executable, "-c", FORGE_MODELS, LAN_URL, "1500"]
    )  # until the run ends
    try:
        for name, proc in [("agent", agent), ("aggregator", aggregator)]:
            _, err = proc.communicate(timeout=300)
            assert proc.returncode == 0, f"{name}: {err[-3000:]}"
        said = {}
        for name, proc in intruders.items():
            out, err = proc.communicate(timeout=120)
            assert proc.returncode != 0, f"{name}: {out[-2000:]}"
            said[name] = err
    finally:
        for proc in (agent, aggregator, forger, *intruders.values()):
            if proc.poll() is None:
                proc.kill()
        sim.terminate()
        _, sim_err = sim.communicate(timeout=30)
    assert sim.returncode == 0, sim_err[-2000:]
    assert _episodes(tmp_path / "agent") == _episodes(tmp_path / "alone")  # nothing of theirs reached the run

    # The intruders end with the reason, in their launcher's words and their agent's log.
    wrong_log = (tmp_path / "wrong" / "agent0" / "agent.log").read_text()
    keyless_log = (tmp_path / "keyless" / "agent0" / "agent.log").read_text()
    assert "status 6" in said["wrong key"] and "signature does not verify" in said["wrong key"], said["wrong key"]
    assert "warning: refused" in wrong_log and "fgrl/SIM/STATUS" in wrong_log, wrong_log[-2000:]
    assert "status 6" in said["no key"] and "this host has none" in said["no key"], said["no key"]
    assert "fgrl/SIM/STATUS" in keyless_log, keyless_log[-2000:]
    # The simulator refused both, said why, and counted them in its status (the sim host's summary).
    sim_log = (tmp_path / "sim" / "sim.log").read_text()
    assert "refused a message on fgrl/SIM/RESET: not signed" in sim_log, sim_log[-3000:]
    assert "refused a message on fgrl/SIM/RESET: its signature does not verify" in sim_log, sim_log[-3000:]
    counters = json.loads((tmp_path / "sim" / "summary.json").read_text())["simulator"]
    assert counters["refused_unauthenticated"] > 0 and counters["refused_bad_mac"] > 0, counters
    # The aggregator refused the forged models, said so, and counted them.
    agg_log = (tmp_path / "aggregator" / "aggregator" / "aggregator.log").read_text()
    assert "refused" in agg_log and "fgrl/FL/LOCAL" in agg_log, agg_log[-2000:]
    refused = json.loads((tmp_path / "aggregator" / "summary.json").read_text())["aggregator"]["refused"]
    assert refused["fgrl/FL/LOCAL"]["unauthenticated"] > 0 and refused["fgrl/FL/LOCAL"]["bad mac"] > 0, refused


def test_a_launch_onto_a_lan_without_a_key_is_refused(tmp_path):
    for argv in (
        [sys.executable, "-m", "fgrl.run.launch", "--run-dir", str(tmp_path / "run"), "--lcm-url", LAN_URL],
        [sys.executable, "-m", "fgrl.run.launch", "--run-dir", str(tmp_path / "run"), "--lcm-url", LAN_URL,
         "--role", "sim"],
    ):  # fmt: skip
        done = subprocess.run(argv, capture_output=True, text=True, timeout=120)
        assert done.returncode == 2, done.stderr
        assert "leaves this host" in done.stderr and "--no-auth" in done.stderr, done.stderr
        assert not (tmp_path / "run").exists()
    from fgrl.paths import sim_binary

    done = subprocess.run([str(sim_binary()), "--lcm-url", LAN_URL], capture_output=True, text=True, timeout=30)
    assert done.returncode == 2 and "leaves this host" in done.stderr and "--no-auth" in done.stderr, done.stderr


def test_a_second_simulator_on_a_live_prefix_refuses_to_start_and_the_run_finishes(lcm_bus, tmp_path):
    def launch(run_dir, *args):
        argv = [sys.executable, "-m", "fgrl.run.launch", "--run-dir", str(tmp_path / run_dir), "--lcm-url", lcm_bus,
                "--algo", "td3", "--agents", "1", "--envs", "env1", "--rounds", "3", "--episodes-per-round", "2",
                "--max-steps", "60", "--eval-episodes", "0", *args]  # fmt: skip
        return subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)

    live_sim, live_agents = launch("live-sim", "--role", "sim"), launch("live-agents", "--role", "agent")
    try:
        deadline = time.monotonic() + 120
        while "serving prefix" not in _text(tmp_path / "live-sim" / "sim.log") and time.monotonic() < deadline:
            time.sleep(0.2)
        newcomer = launch("newcomer", "--role", "sim")
        _, said = newcomer.communicate(timeout=120)
        assert newcomer.returncode != 0, said
        assert "already serves prefix 'fgrl'" in said and "instance" in said, said
        assert "restart" not in said, said  # status 3 is never restarted
        _, err = live_agents.communicate(timeout=300)
        assert live_agents.returncode == 0, err[-3000:]
        assert live_sim.poll() is None, "the live simulator stopped"
    finally:
        for proc in (live_agents, live_sim):
            if proc.poll() is None:
                proc.terminate()
        live_sim.communicate(timeout=30)
    assert live_sim.returncode == 0
    # (the live one may never hear the newcomer: it stops at the first heartbeat it hears, before its own)
    assert "restarted" not in _text(tmp_path / "live-sim" / "launch.log")
    summary = json.loads((tmp_path / "live-agents" / "summary.json").read_text())
    assert summary["per_agent"]["agent0"]["episodes"] == 6


def _text(path) -> str:
    return path.read_text() if path.exists() else ""


def test_the_wall_time_of_a_killed_run_survives_its_resume(lcm_bus, tmp_path):
    """summary.json's wall_s counts every run of a directory, one ended by SIGKILL included: the
    time is written as it passes (RUN_DIR/wall.json), so the kill loses at most a few seconds."""
    run_dir = tmp_path / "run"
    argv = [sys.executable, "-m", "fgrl.run.launch", "--run-dir", str(run_dir), "--lcm-url", lcm_bus, "--algo", "td3",
            "--agents", "1", "--envs", "env1", "--episodes-per-round", "2", "--max-steps", "60",
            "--eval-episodes", "0"]  # fmt: skip
    first = subprocess.Popen([*argv, "--rounds", "500"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                             start_new_session=True)  # fmt: skip
    saved = 0.0
    try:
        deadline = time.monotonic() + 120
        while saved < 4.0 and time.monotonic() < deadline:
            time.sleep(0.2)
            try:
                saved = json.loads((run_dir / "wall.json").read_text())["wall_s"]
            except (OSError, ValueError):
                pass
        assert saved >= 4.0, "the first run never recorded 4 s"
    finally:
        os.killpg(first.pid, 9)  # a power cut: no handler runs
        first.wait(30)
    done = subprocess.run([*argv, "--rounds", "1", "--resume"], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["runs"] == 2
    assert summary["wall_s"] >= saved + summary["wall_s_last_run"] - 0.2  # the killed run's time is kept


def _host_keys(keys, tmp_path, part: str):
    """A host's copy of its own part of the keys (KEYS/server or KEYS/siteK), as it would be sent to it."""
    mine = tmp_path / f"keys-{part}"
    shutil.copytree(keys / part, mine / part)
    return mine


def _admitted(superlink_log) -> int:
    """How many SuperNodes the SuperLink let in (its access log's accepted activations)."""
    said = superlink_log.read_text(errors="replace") if superlink_log.exists() else ""
    return sum('"POST /v1/fleet/activate-node HTTP/1.1" 200' in line for line in said.splitlines())


def test_a_flower_server_and_two_sites_on_three_hosts_finish_a_federated_run(three_hosts, tmp_path):
    """--engine flower over hosts: the aggregator host runs Flower's SuperLink and ServerApp, each
    agent host a site (its simulator and SuperNode); the sites reach the server over the network,
    over TLS, each authenticated by its key. A SuperNode whose key the server did not register is
    refused, and one without TLS cannot connect; the run goes on with the two it admitted."""
    h1, h2, h3 = three_hosts
    keys = tmp_path / "keys"
    made = subprocess.run([sys.executable, "-m", "fgrl.federated.flower_keys", "new", str(keys), "--server-address",
                           "10.77.0.1", "--sites", "2"], capture_output=True, text=True)  # fmt: skip
    assert made.returncode == 0, made.stderr
    assert (keys / "site0" / "node.key").stat().st_mode & 0o777 == 0o600
    common = ["--engine", "flower", "--superlink", "10.77.0.1:9311", "--algo", "fgrl", "--agents", "2", "--envs",
              "env1,env2", "--rounds", str(ROUNDS), "--episodes-per-round", "2", "--max-steps", "60",
              "--round-timeout", "120", "--eval-episodes", "0"]  # fmt: skip
    refused = launch_on(h1, tmp_path / "refused", *common, "--role", "aggregator")
    _, said = refused.communicate(timeout=60)
    assert refused.returncode == 2 and "needs --flower-keys" in said  # plain HTTP only when asked for
    wrong = launch_on(h1, tmp_path / "wrong", *common, "--role", "aggregator", "--flower-keys", str(keys / "site0"))
    _, said = wrong.communicate(timeout=60)
    assert wrong.returncode == 2 and "server.key" in said  # a site's keys are not a server's
    server = launch_on(h1, tmp_path / "server", *common, "--role", "aggregator", "--flower-keys",
                       str(_host_keys(keys, tmp_path, "server")))  # fmt: skip
    sites = [launch_on(host, tmp_path / f"site{k}", *common, "--role", "agent", "--agent-ids", str(k),
                       "--flower-keys", str(_host_keys(keys, tmp_path, f"site{k}")))
             for k, host in ((0, h2), (1, h3))]  # fmt: skip
    stranger = tmp_path / "stranger"
    assert subprocess.run([sys.executable, "-m", "fgrl.federated.flower_keys", "site", str(stranger)]).returncode == 0
    superlink_log = tmp_path / "server" / "flower" / "superlink.log"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and _admitted(superlink_log) < 2:  # both sites in: the run is under way
        time.sleep(0.5)
    supernode = [str(Path(sys.executable).parent / "flower-supernode"), "--superlink", "10.77.0.1:9311",
                 "--max-retries", "3"]  # fmt: skip
    intruders = {
        "unregistered": [*supernode, "--root-certificates", str(keys / "site0" / "ca.crt"),
                         "--auth-supernode-private-key", str(stranger / "node.key"), "--port", "9501"],
        "no TLS": [*supernode, "--insecure", "--port", "9502"],
    }  # fmt: skip
    # Their output to files: a SuperNode's SuperExec child outlives it, holding a pipe open.
    intruding = {name: subprocess.Popen(["ip", "netns", "exec", h2, *argv], stdout=open(tmp_path / f"{name}.log", "w"),
                                        stderr=subprocess.STDOUT, start_new_session=True)
                 for name, argv in intruders.items()}  # fmt: skip
    try:
        for name, proc in [("server", server), ("site0", sites[0]), ("site1", sites[1])]:
            out, err = proc.communicate(timeout=400)
            assert proc.returncode == 0, f"{name}: {out[-1500:]}{err[-3000:]}"
        for name, proc in intruding.items():
            assert proc.wait(timeout=120) != 0, (tmp_path / f"{name}.log").read_text()[-2000:]
        assert _admitted(superlink_log) == 2  # neither was let in
        stranger_key = serialization.load_ssh_public_key((stranger / "node.pub").read_bytes())
        pem = stranger_key.public_bytes(serialization.Encoding.PEM, serialization.PublicFormat.SubjectPublicKeyInfo)
        refusals = [line for line in superlink_log.read_text().splitlines() if "No SuperNode found" in line]
        assert any(pem.decode().splitlines()[1] in line for line in refusals)  # the stranger was refused by its key
    finally:
        for proc in (server, *sites):
            if proc.poll() is None:
                proc.kill()
        for proc in intruding.values():  # each with what it started, by its session's group
            try:
                os.killpg(proc.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
    rounds = list(csv.DictReader((tmp_path / "server" / "aggregator" / "rounds.csv").open()))
    assert sorted((int(r["round"]), r["agent"]) for r in rounds) == [
        (m, a) for m in range(1, ROUNDS + 1) for a in ("agent0", "agent1")
    ]
    assert all(r["arrived"] == "1" for r in rounds)
    assert (tmp_path / "server" / "aggregator" / "global-policy.pt").exists()
    for k in (0, 1):
        episodes = list(csv.DictReader((tmp_path / f"site{k}" / f"agent{k}" / "episodes.csv").open()))
        assert len(episodes) == 2 * ROUNDS and (tmp_path / f"site{k}" / f"agent{k}" / "policy.pt").exists()
        assert not (tmp_path / f"site{k}" / "aggregator" / "rounds.csv").exists()  # the server's part is not here
