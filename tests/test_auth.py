"""HMAC authentication of commands, resets and models (fgrl.transport.auth)."""

from __future__ import annotations

import csv
import math
import subprocess
import sys
import time

import lcm
import pytest

from fgrl.transport import auth, msgs
from fgrl.transport.auth import AuthError, AuthLCM, Signer, Verifier, host_local, load_key

KEY = b"k" * 32
CMD = "fgrl/r0/CMD"


def test_signed_messages_pass_and_forged_altered_stale_or_replayed_ones_are_dropped(monkeypatch):
    signer, verifier = Signer(KEY), Verifier(KEY)
    first = signer.sign(CMD, b"hello")
    assert verifier.verify(CMD, first) == b"hello"
    assert verifier.verify(CMD, first) is None  # the same message again: a replay
    assert verifier.verify(CMD, signer.sign(CMD, b"again")) == b"again"
    assert verifier.verify(CMD, b"hello") is None  # no trailer
    assert verifier.verify(CMD, Signer(b"x" * 32).sign(CMD, b"hello")) is None  # another key
    altered = bytearray(signer.sign(CMD, b"hello"))
    altered[0] ^= 1
    assert verifier.verify(CMD, bytes(altered)) is None
    assert verifier.verify("fgrl/r1/CMD", signer.sign(CMD, b"hello")) is None  # bound to its channel
    old = signer.sign(CMD, b"old")
    now = time.time()
    monkeypatch.setattr(auth.time, "time", lambda: now + 10.0)  # outside the 5 s window
    assert verifier.verify(CMD, old) is None
    assert verifier.dropped == {"unauthenticated": 1, "bad mac": 3, "stale": 1, "replayed": 1}


def test_key_files_are_checked_and_urls_classified(tmp_path):
    with pytest.raises(AuthError, match="cannot read the key file"):
        load_key(tmp_path / "missing.key")
    (tmp_path / "short.key").write_bytes(b"abc")
    with pytest.raises(AuthError, match="at least 16"):
        load_key(tmp_path / "short.key")
    (tmp_path / "good.key").write_bytes(KEY + b"\n")
    assert load_key(tmp_path / "good.key") == KEY + b"\n"  # its bytes as they are: nothing stripped
    assert host_local(None) and host_local("udpm://239.255.76.67:7667?ttl=0") and host_local("udpm://239.1.1.1:7667")
    assert not host_local("udpm://239.255.76.67:7667?ttl=1") and not host_local("tcpq://10.0.0.2:7700")
    assert auth.protected("fgrl/agent0/CMD") and auth.protected("run/FL/LOCAL") and auth.protected("x/SIM/RESET")
    assert auth.protected("fgrl/SIM/STATUS")  # a forged status could stop a run
    assert not auth.protected("fgrl/agent0/SCAN") and not auth.protected("fgrl/agent0/ODOM")


class _Motors:
    """A transport with a fresh open scan and odometry on every poll that records the commands it is given."""

    def __init__(self) -> None:
        self.counters, self.commands = {}, []

    @property
    def last_odometry(self) -> float:
        return time.monotonic()

    def poll(self):
        from fgrl_deploy.transports import Sample

        return [Sample(time.time(), [3.0] * 360, 0.0, math.radians(1.0), 0.12, 0.0, 0.0, 0.0, 0.0, 0.0)]

    def command(self, v, w) -> None:
        self.commands.append((v, w))

    def stop_motors(self) -> bool:
        return True

    def shutdown(self) -> bool:
        return True


def test_the_bridge_with_a_key_moves_only_for_signed_commands(lcm_bus):
    from fgrl_deploy.bridge import Bridge
    from fgrl_deploy.conventions import BURGER

    motors = _Motors()
    bridge = Bridge(motors, robot="r0", lc=AuthLCM(lcm.LCM(lcm_bus), KEY), limits=BURGER)
    signed, plain = AuthLCM(lcm.LCM(lcm_bus), KEY), lcm.LCM(lcm_bus)
    c = msgs.velocity_command_t()
    c.robot, c.v, c.w = "r0", 0.5, 0.0

    def spin(n=20):
        for _ in range(n):
            bridge.spin_once(0.01)

    plain.publish(CMD, c.encode())  # anyone on the network
    spin()
    assert motors.commands == []
    signed.publish(CMD, c.encode())
    spin()
    assert len(motors.commands) == 1 and motors.commands[0][0] > 0
    recorded = signed.signer.sign(CMD, c.encode())
    plain.publish(CMD, recorded)
    spin()
    plain.publish(CMD, recorded)  # recorded and sent again
    spin()
    assert len(motors.commands) == 2
    assert bridge.lc.verifier.dropped["unauthenticated"] == 1 and bridge.lc.verifier.dropped["replayed"] == 1
    bridge.close()


def test_the_bridge_refuses_a_network_url_without_a_key(tmp_path):
    done = subprocess.run(
        [sys.executable, "-m", "fgrl_deploy.bridge", "--robot", "r0", "--transport", "serial",
         "--lcm-url", "udpm://239.255.76.67:7667?ttl=1"],
        capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert done.returncode == 2 and "leaves this host" in done.stderr and "--auth-key" in done.stderr
    (tmp_path / "short.key").write_bytes(b"abc")
    done = subprocess.run(
        [sys.executable, "-m", "fgrl_deploy.bridge", "--robot", "r0", "--transport", "serial",
         "--auth-key", str(tmp_path / "short.key")],
        capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert done.returncode == 2 and "at least 16" in done.stderr


def test_a_federated_run_with_a_key_signs_everything_and_the_simulator_reads_it(lcm_bus, tmp_path):
    key = tmp_path / "run.key"
    key.write_bytes(KEY)
    run_dir = tmp_path / "run"
    bus = lcm.LCM(lcm_bus)
    seen: dict[str, list[bytes]] = {}
    for channel in ("fgrl/agent0/CMD", "fgrl/SIM/RESET", "fgrl/FL/LOCAL", "fgrl/FL/GLOBAL"):
        bus.subscribe(channel, lambda ch, data: seen.setdefault(ch, []).append(data))
    proc = subprocess.Popen(
        [sys.executable, "-m", "fgrl.run.launch", "--run-dir", str(run_dir), "--lcm-url", lcm_bus,
         "--auth-key", str(key),
         "--agents", "2", "--envs", "env1,env2", "--rounds", "1", "--episodes-per-round", "2", "--max-steps", "40"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    deadline = time.monotonic() + 300
    while proc.poll() is None and time.monotonic() < deadline:
        bus.handle_timeout(50)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 0, err[-3000:]
    rows = list(csv.DictReader((run_dir / "aggregator" / "rounds.csv").open()))
    assert len(rows) == 2 and all(r["arrived"] == "1" for r in rows)
    checker = Verifier(KEY, window_s=3600)
    for channel in ("fgrl/agent0/CMD", "fgrl/SIM/RESET", "fgrl/FL/LOCAL", "fgrl/FL/GLOBAL"):
        assert seen.get(channel), f"nothing on {channel}"
        assert all(checker.verify(channel, data) is not None for data in seen[channel][:50]), channel


def _forged_heartbeat() -> bytes:
    """A plausible heartbeat from a simulator that claims to have started long ago and to
    serve every robot: under the conflict rule, the simulator that hears it should stop."""
    s = msgs.sim_status_t()
    s.utime = int(time.time() * 1e6)
    s.kind, s.instance, s.clock = msgs.sim_status_t.HEARTBEAT, 424242, "lockstep"
    s.started_utime = 1  # older than any simulator alive
    return s.encode()


def _forge(lcm_bus: str, prefix: str, seconds: float, *, key: bytes | None = None, alive=lambda: True) -> int:
    bus, sent = lcm.LCM(lcm_bus), 0
    signer = Signer(key) if key else None
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline and alive():
        data = _forged_heartbeat()
        bus.publish(f"{prefix}/SIM/STATUS", signer.sign(f"{prefix}/SIM/STATUS", data) if signer else data)
        sent += 1
        time.sleep(0.05)
    return sent


def test_forged_heartbeats_cannot_stop_a_signed_simulator_and_without_a_key_the_conflict_rule_holds(
    sim_factory, lcm_bus, tmp_path
):
    key = tmp_path / "run.key"
    key.write_bytes(KEY)
    signed_sim = sim_factory("--auth-key", str(key), prefix="keyed")
    unsigned = _forge(lcm_bus, "keyed", 2.0)
    wrongly_signed = _forge(lcm_bus, "keyed", 1.0, key=b"w" * 32)
    assert signed_sim.alive(), open(signed_sim.log.name).read()
    bus, statuses = lcm.LCM(lcm_bus), []
    checker = Verifier(KEY)
    bus.subscribe("keyed/SIM/STATUS", lambda ch, data: statuses.append(checker.verify(ch, data)))
    deadline = time.monotonic() + 10
    while not any(statuses) and time.monotonic() < deadline:
        bus.handle_timeout(100)
    status = msgs.sim_status_t.decode(next(s for s in statuses if s))  # its own heartbeats are signed
    assert status.refused_unauthenticated >= unsigned * 0.9 and status.refused_bad_mac >= wrongly_signed * 0.9
    log = open(signed_sim.log.name).read()
    assert "refused" in log and "not signed" in log and "does not verify" in log

    open_sim = sim_factory(prefix="open")  # no key: a heartbeat is taken at its word
    _forge(lcm_bus, "open", 10.0, alive=open_sim.alive)
    open_sim.popen.wait(timeout=10)
    assert open_sim.popen.returncode == 3
    assert "another simulator (instance 424242) already serves prefix 'open'" in open(open_sim.log.name).read()
