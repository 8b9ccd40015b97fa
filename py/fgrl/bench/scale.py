"""fgrl-bench scale: how the cost grows with the number of robots on one bus.

For K = 1, 2, 4, 8, 16 robots served by one simulator, each stepped in lockstep by a process of
its own (as a training's agents are), in a private network namespace:
lockstep_steps_per_s: the steps per second of all K robots together;
packets_per_client_step: the datagrams one client's sockets received (robot bench0's), per step
  of its own robot. A probe binds the very ports that client listens on and counts what arrives
  there while the robots run.
Measured on LCM's multi-port provider (fgrl.transport.netns.FLEET_LCM_URL, `--lcm-url
mpudpm://...` for a run: every channel on its own port of one group, so a socket hears only
its channels) and on LCM's single-port udpm, the default (`udpm_` keys: every client hears
every robot).
"""

from __future__ import annotations

import socket
import struct
import subprocess
import threading
import time
from urllib.parse import parse_qs, urlparse

from fgrl.bench.sim import many
from fgrl.sim.process import start_sim
from fgrl.transport import channels
from fgrl.transport.netns import FLEET_LCM_URL, PRIVATE_LCM_URL, private_network_or_default

FLEETS = (1, 2, 4, 8, 16)


def add_arguments(p) -> None:
    p.add_argument("--duration", type=float, default=3.0, help="seconds each fleet steps, after warm-up (default 3)")
    p.add_argument("--fleets", default=",".join(map(str, FLEETS)), help="the K to measure (default 1,2,4,8,16)")


def channel_port(url: str, channel: str) -> int:
    """The port LCM's provider of `url` carries `channel` on: udpm one port for all; mpudpm the
    start port plus the channel's djb2 hash modulo nports (500 unless the URL says)."""
    parsed = urlparse(url)
    start = parsed.port or 7667
    if parsed.scheme != "mpudpm":
        return start
    nports = int(parse_qs(parsed.query).get("nports", ["500"])[0])
    h = 5381
    for byte in channel.encode():
        h = (h + (h << 5) + byte) & 0xFFFFFFFF
    return start + h % nports


def client_ports(url: str, robot: str, prefix: str = channels.DEFAULT_PREFIX) -> set[int]:
    """The ports a SimClient of `robot` listens on (its scan, odometry and the statuses; with
    mpudpm also the start port, where the providers share their channel-to-port maps)."""
    subscribed = (channels.scan(prefix, robot), channels.odometry(prefix, robot), channels.status(prefix))
    ports = {channel_port(url, c) for c in subscribed}
    if urlparse(url).scheme == "mpudpm":
        ports.add(urlparse(url).port or 7667)
    return ports


class Probe:
    """Counts the datagrams arriving at a set of ports of the bus's multicast group."""

    def __init__(self, url: str, ports: set[int]) -> None:
        group = urlparse(url).hostname or "239.255.76.67"
        self.count, self._stop, self._socks = 0, threading.Event(), []
        for port in ports:
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            s.bind((group, port))
            membership = struct.pack("4s4s", socket.inet_aton(group), socket.inet_aton("0.0.0.0"))
            s.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP, membership)
            s.settimeout(0.05)
            self._socks.append(s)
        self._threads = [threading.Thread(target=self._read, args=(s,), daemon=True) for s in self._socks]
        for t in self._threads:
            t.start()

    def _read(self, s: socket.socket) -> None:
        while not self._stop.is_set():
            try:
                s.recv(65536)
            except TimeoutError:
                continue
            except OSError:
                return
            self.count += 1  # one reader per socket; the GIL makes the increment whole

    def close(self) -> int:
        self._stop.set()
        for t in self._threads:
            t.join(1.0)
        for s in self._socks:
            s.close()
        return self.count


def fleet(url: str, k: int, duration_s: float) -> tuple[float, float]:
    """(all robots' steps per second, bench0's client's datagrams per step of bench0)."""
    sim = start_sim(lcm_url=url, prefix=channels.DEFAULT_PREFIX, stderr=subprocess.DEVNULL)
    try:
        probe = Probe(url, client_ports(url, "bench0"))
        try:
            robots = many(k, url, duration_s)
        finally:
            time.sleep(0.05)
            packets = probe.close()
    finally:
        sim.stop()
    return sum(rate for rate, _ in robots.values()), packets / robots["bench0"][1]


def run(args) -> dict:
    ks = [int(k) for k in args.fleets.split(",") if k.strip()]
    if not ks or min(ks) < 1 or args.duration <= 0:
        raise ValueError("--fleets must list K >= 1 and --duration be > 0")
    out: dict = {"fleets": ks, "duration_s": args.duration}
    with private_network_or_default() as url:
        if url is None:
            raise RuntimeError("needs a private network namespace (root): the probe and 16 robots must not meet a LAN")
        for name, bus in (("project", FLEET_LCM_URL), ("udpm", PRIVATE_LCM_URL)):
            steps, packets = {}, {}
            for k in ks:
                rate, per_step = fleet(bus, k, args.duration)
                steps[str(k)], packets[str(k)] = round(rate, 1), round(per_step, 2)
            key = "" if name == "project" else "udpm_"
            out[f"{key}lockstep_steps_per_s"], out[f"{key}packets_per_client_step"] = steps, packets
        out["url"] = FLEET_LCM_URL
    big, small = str(max(ks)), "4" if 4 in ks else str(min(ks))
    out["aggregate_ratio_16_over_4"] = round(out["lockstep_steps_per_s"][big] / out["lockstep_steps_per_s"][small], 3)
    return out


def report(r: dict) -> list[str]:
    lines = [f"K robots, one simulator, a process each ({r['url']}; the default udpm beside it):"]
    for k in map(str, r["fleets"]):
        lines.append(
            f"  K={k:>2}: {r['lockstep_steps_per_s'][k]:8.0f} steps/s, {r['packets_per_client_step'][k]:5.2f} "
            f"packets per client step | udpm {r['udpm_lockstep_steps_per_s'][k]:8.0f} steps/s, "
            f"{r['udpm_packets_per_client_step'][k]:5.2f} packets"
        )
    return lines
