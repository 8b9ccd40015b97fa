"""fgrl-launch --engine flower: the run's rounds over Flower's deployment engine.

It starts what a federation across sites runs (with --role all all of it here, on loopback):
one SuperLink (the server, --role aggregator), and per site (one per agent, --role agent) the
site's own fgrl-sim on that host's bus, under a prefix of its own, and one SuperNode whose
ClientApp runs the site's agent (fgrl.agent.flower_site); then
`flwr run` submits the project's Flower App (fgrl/federated/flower_app, whose ServerApp is
fgrl.federated.flower_server) and streams its log until the run ends. Every process is
supervised as in an LCM run; the run directory is the same (config.json, agentK/episodes.csv,
aggregator/rounds.csv, summaries, pictures, TensorBoard's events).

Flower 1.42's SuperLink serves its Fleet, Control and Runtime APIs over HTTP on one port, and a
SuperNode its own Runtime API on another (both chosen free here). `flwr run` finds the SuperLink
through a connection of the Flower Configuration in $FLWR_HOME (RUN_DIR/flower/home).

With --flower-keys (fgrl.federated.flower_keys's layout) the SuperLink serves every API over TLS with
the server's certificate and admits only the SuperNodes whose public keys it registered as it started
(Flower's SuperNode authentication); each site checks the server against the CA and signs with its
own key. Without keys everything is plain HTTP (`--insecure`): on loopback, or over hosts with
--no-auth on a network the user trusts (docs/multi-host.md).
"""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path

from fgrl.federated.flower_keys import node_public_keys, server_dir, site_dir
from fgrl.paths import REPO_ROOT
from fgrl.process import Child
from fgrl.run.processes import Supervised
from fgrl.run.spec import sim_flags
from fgrl.runconfig import agent_name
from fgrl.sim.process import start_sim

APP_DIR = REPO_ROOT / "py" / "fgrl" / "federated" / "flower_app"
CONNECTION = "fgrl"
"""The SuperLink connection's name in the run's Flower Configuration."""


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _tool(name: str) -> str:
    """A Flower program of this Python's installation (flower-superlink, flower-supernode, flwr)."""
    beside = Path(sys.executable).parent / name
    found = str(beside) if beside.exists() else shutil.which(name)
    if not found:
        raise FileNotFoundError(f"{name} is not installed (flwr, from make sim)")
    return found


def _wait_for_port(port: int, timeout_s: float = 30.0) -> None:
    """Waits for this host's SuperLink to listen on port (its Control API: `flwr` talks to it)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            with socket.create_connection(("127.0.0.1", port), timeout=1.0):
                return
        except OSError:
            time.sleep(0.2)
    raise RuntimeError(f"Flower's SuperLink did not listen on 127.0.0.1:{port} within {timeout_s:g} s")


def _toml(value: str) -> str:
    return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'


def register_sites(keys: Path, env: dict, log: Path) -> None:
    """Registers every site the server admits (KEYS/server/nodes/*.pub) with this host's SuperLink, all
    at once: a site that connected before its key was registered was refused, and is restarted."""
    with open(log, "a") as out:
        register = [_tool("flwr"), "supernode", "register"]
        register = [_tool("flwr"), "supernode", "register"]
        calls = [(pub, subprocess.Popen([*register, str(pub.resolve()), CONNECTION], stdout=out, stderr=out, env=env))
                 for pub in node_public_keys(keys)]  # fmt: skip
        failed = [pub.name for pub, call in calls if call.wait(timeout=60) != 0]
    if failed:
        raise RuntimeError(f"Flower's SuperLink did not register {', '.join(failed)} (see {log})")


def _connection(superlink_port: int, keys: Path | None) -> str:
    """The run's SuperLink connection for `flwr`, in the Flower Configuration's TOML."""
    security = (f"root-certificates = {_toml(str((server_dir(keys) / 'ca.crt').resolve()))}" if keys
                else "insecure = true")  # fmt: skip
    return (
        f'[superlink]\ndefault = "{CONNECTION}"\n\n[superlink.{CONNECTION}]\n'
        f'address = "127.0.0.1:{superlink_port}"\n{security}\n'
    )


def flower_processes(args, run_dir: Path, record: dict) -> list[Supervised]:
    """The run's processes under the deployment engine (see the module), in the order they start."""
    flower_dir = run_dir / "flower"
    home = flower_dir / "home"
    home.mkdir(parents=True, exist_ok=True)
    # --role all: everything here, on a free loopback port; over hosts, the run's --superlink.
    superlink_host, superlink_port = "127.0.0.1", free_port()
    if args.role != "all":
        superlink_host, _, port = args.superlink.rpartition(":")
        superlink_port = int(port)
    serves_here = args.role in ("all", "aggregator")  # the SuperLink and the ServerApp
    sites_here = [
        k for k in range(int(record["agents"])) if args.role == "all" or args.role == "agent" and k in args.here
    ]
    keys = args.flower_keys
    (home / "config.toml").write_text(_connection(superlink_port, keys))
    env = os.environ | {"FLWR_HOME": str(home)}
    procs = []

    def logged(name: str, argv: list[str], *, serves: bool, restartable: bool = True, before=None,
               after=None) -> Supervised:  # fmt: skip
        log = flower_dir / f"{name}.log"

        def start() -> Child:
            if before is not None:
                before()
            child = Child(argv, stderr=open(log, "a"), stdout=open(log, "a"), env=env)
            if after is not None:
                after()
            return child

        return Supervised(name, start, log, serves=serves, restartable=restartable)

    for k in sites_here:
        sim_log = open(run_dir / f"sim-site{k}.log", "a")
        procs.append(Supervised(f"sim-site{k}", lambda k=k, f=sim_log: start_sim(
            lcm_url=args.lcm_url, prefix=f"{args.prefix}-site{k}", stderr=f,
            extra_args=sim_flags(record, robots=[agent_name(k)], no_auth=args.no_auth)), run_dir / f"sim-site{k}.log",
            serves=True))  # fmt: skip
    if serves_here:
        server = server_dir(keys) if keys else None
        security = ["--insecure"] if server is None else [
            "--ssl-ca-certfile", str(server / "ca.crt"), "--ssl-certfile", str(server / "server.crt"),
            "--ssl-keyfile", str(server / "server.key"), "--enable-supernode-auth"]  # fmt: skip
        superlink = [_tool("flower-superlink"), *security, "--disable-runtime-dependency-installation"]
        listen = ["--host", "0.0.0.0"] if args.role == "aggregator" else []  # the sites reach it over the network

        def admit_sites() -> None:
            _wait_for_port(superlink_port)
            if keys:
                register_sites(keys, env, flower_dir / "register.log")

        procs.append(logged("superlink", [*superlink, *listen, "--port", str(superlink_port)], serves=True,
                            after=admit_sites))  # fmt: skip
    for k in sites_here:
        (run_dir / agent_name(k)).mkdir(exist_ok=True)
        node = " ".join(f"{key}={_toml(value)}" for key, value in (
            ("run-dir", str(run_dir.resolve())), ("agents", str(k)), ("lcm-url", args.lcm_url or ""),
            ("prefix", f"{args.prefix}-site{k}")))  # fmt: skip
        site = site_dir(keys, k) if keys else None
        security = (
            ["--insecure"]
            if site is None
            else ["--root-certificates", str(site / "ca.crt"), "--auth-supernode-private-key", str(site / "node.key")]
        )
        procs.append(logged(f"supernode{k}", [_tool("flower-supernode"), *security, "--superlink",
                                              f"{superlink_host}:{superlink_port}", "--port", str(free_port()),
                                              "--node-config", node], serves=True))  # fmt: skip
    if not serves_here:
        return procs
    (run_dir / "aggregator").mkdir(exist_ok=True)
    run = [_tool("flwr"), "run", str(APP_DIR), CONNECTION, "--run-config", f"run-dir={_toml(str(run_dir.resolve()))}",
           "--stream"]  # fmt: skip
    procs.append(logged("flower-run", run, serves=False, restartable=False))
    return procs
