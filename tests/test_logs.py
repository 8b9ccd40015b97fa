"""Seeing what happens: the codec, the recorder, fgrl-log's views, the MCAP export, lcm-spy, the live Foxglove view."""

from __future__ import annotations

import base64
import json
import os
import shutil
import socket
import struct
import subprocess
import sys
import threading
import time
from collections import Counter
from pathlib import Path

import lcm
import numpy as np
import pytest
from mcap.reader import make_reader

from fgrl.logs import codec
from fgrl.logs.mcap_export import export_mcap, read_log
from fgrl.process import Child
from fgrl.task.env import NavEnv
from fgrl.transport import msgs

LOG_CLI = [sys.executable, "-m", "fgrl.logs.cli"]


def _every_message():
    o = msgs.obstacle_t()
    o.kind, o.num_vertices, o.x, o.y = msgs.obstacle_t.CONVEX_POLYGON, 3, [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]
    r = msgs.episode_reset_t()
    r.obstacles, r.num_obstacles = [o], 1
    c = msgs.model_chunk_t()
    c.data, c.num_bytes = b"\x00\xffabc", 5
    s = msgs.laser_scan_t()
    s.ranges, s.num_ranges = [1.0, float("nan"), float("inf")], 3
    return [getattr(msgs, n)() for n in msgs.__all__] + [r, c, s]


@pytest.mark.parametrize("msg", _every_message(), ids=lambda m: type(m).__name__)
def test_every_type_decodes_by_fingerprint_to_json_that_its_schema_describes(msg):
    back = codec.decode(msg.encode())
    assert type(back) is type(msg)
    d = json.loads(json.dumps(codec.to_dict(back)))  # JSON all the way: no NaN, no bytes
    schema = codec.json_schema(type(msg))
    assert schema["title"] == f"fgrl_msgs.{type(msg).__name__}"
    assert set(d) == set(schema["properties"]) == set(type(msg).__slots__)
    if isinstance(msg, msgs.model_chunk_t) and msg.num_bytes:
        assert base64.b64decode(d["data"]) == b"\x00\xffabc"
        assert schema["properties"]["data"]["contentEncoding"] == "base64"
    if isinstance(msg, msgs.laser_scan_t) and msg.num_ranges:
        assert d["ranges"] == [1.0, None, None]


def test_garbage_truncated_and_forged_bytes_are_decode_errors_not_crashes():
    rng = np.random.default_rng(0)
    valid = msgs.laser_scan_t()
    valid.ranges, valid.num_ranges = [1.0] * 24, 24
    data = valid.encode()
    bad = [b"", b"\x00" * 3, rng.bytes(200), data[:30], data[:-1]]
    forged = bytearray(data)  # a count of two billion ranges
    at = data.index(struct.pack(">i", 24))
    forged[at : at + 4] = struct.pack(">i", 2**31 - 1)
    bad.append(bytes(forged))
    for b in bad:
        with pytest.raises(codec.DecodeError):
            codec.decode(b)


def _drive(url: str, steps: int, robot: str = "r0") -> Counter:
    """Random actions in env2 (episodes end and reset); what the agent saw."""
    seen = Counter()
    env = NavEnv("env2", robot=robot, lcm_url=url, layout_seed=5, decision_steps=1)  # a command per scan
    env.reset()
    seen["resets"] += 1
    rng = np.random.default_rng(1)
    for _ in range(steps):
        _, _, terminated, truncated, _ = env.step(rng.uniform(-1, 1, 2))
        seen["steps"] += 1
        if terminated or truncated:
            env.reset()
            seen["resets"] += 1
    env.close()
    return seen


@pytest.fixture
def recorded_log(sim, lcm_bus, tmp_path):
    """A bus log of a short random drive, recorded by fgrl-log record; (path, what the agent saw)."""
    path = tmp_path / "bus.lcmlog"
    recorder = Child([*LOG_CLI, "record", str(path), "--lcm-url", lcm_bus], stderr=subprocess.PIPE)
    deadline = time.monotonic() + 10
    probe = lcm.LCM(lcm_bus)  # wait until the recorder hears the bus
    while time.monotonic() < deadline and (not path.exists() or path.stat().st_size == 0):
        probe.publish("PROBE", b"hello")
        time.sleep(0.1)
    seen = _drive(lcm_bus, 400)
    time.sleep(0.5)
    assert recorder.stop() == 0
    return path, seen


def test_the_recorder_keeps_every_message_of_a_run(recorded_log):
    path, seen = recorded_log
    counts = Counter(channel for _, channel, _ in read_log(path))
    assert counts["fgrl/r0/CMD"] == seen["steps"]
    assert counts["fgrl/SIM/RESET"] >= seen["resets"]  # a reset may be retransmitted
    # Every step and every reset is answered by one scan and one odometry; a retransmitted reset is
    # answered again with the same first observation.
    assert counts["fgrl/r0/SCAN"] == counts["fgrl/r0/ODOM"]
    assert seen["steps"] + seen["resets"] <= counts["fgrl/r0/SCAN"] <= seen["steps"] + counts["fgrl/SIM/RESET"]


def test_stats_and_echo_read_a_log(recorded_log):
    path, seen = recorded_log
    out = subprocess.run([*LOG_CLI, "stats", "--log", str(path), "--json"], capture_output=True, text=True, check=True)
    rows = {r["channel"]: r for r in json.loads(out.stdout.strip().splitlines()[-1])["channels"]}
    assert rows["fgrl/r0/SCAN"]["type"] == "fgrl_msgs.laser_scan_t"
    assert rows["fgrl/r0/SCAN"]["messages"] == rows["fgrl/r0/ODOM"]["messages"] >= seen["steps"] + seen["resets"]
    assert rows["PROBE"]["decode_errors"] == rows["PROBE"]["messages"] > 0  # not a project message: counted
    out = subprocess.run(
        [*LOG_CLI, "echo", "fgrl/r0/ODOM", "--log", str(path), "--count", "3"],
        capture_output=True,
        text=True,
        check=True,
    )
    lines = [json.loads(x) for x in out.stdout.splitlines()]
    assert len(lines) == 3 and all(x["type"] == "fgrl_msgs.odometry_t" for x in lines)
    assert [x["message"]["seq"] for x in lines] == sorted(x["message"]["seq"] for x in lines)


def test_mcap_has_foxglove_schemas_every_message_and_the_simulations_time(recorded_log, tmp_path):
    path, seen = recorded_log
    source = list(read_log(path))
    counts = Counter(channel for _, channel, _ in source)
    out = tmp_path / "bus.mcap"
    summary = export_mcap(path, out)
    assert summary.decode_errors == counts["PROBE"]
    with out.open("rb") as f:
        reader = make_reader(f, decoder_factories=_decoders())
        info = reader.get_summary()
        schema_of = {c.topic: info.schemas[c.schema_id].name for c in info.channels.values()}
        per_topic = {info.channels[k].topic: v for k, v in info.statistics.channel_message_counts.items()}
        messages = list(reader.iter_decoded_messages())
    assert schema_of["fgrl/r0/SCAN"] == "foxglove.LaserScan"
    assert schema_of["fgrl/r0/tf"] == "foxglove.FrameTransform"
    assert schema_of["fgrl/r0/scene"] == "foxglove.SceneUpdate"
    assert schema_of["fgrl/r0/path"] == "foxglove.PosesInFrame"
    for topic in ("fgrl/r0/ODOM", "fgrl/r0/CMD", "fgrl/SIM/RESET", "fgrl/SIM/STATUS"):
        assert schema_of[topic].startswith("fgrl_msgs.")
    assert per_topic["fgrl/r0/SCAN"] == per_topic["fgrl/r0/tf"] == per_topic["fgrl/r0/ODOM"] == counts["fgrl/r0/SCAN"]
    assert per_topic["fgrl/r0/CMD"] == counts["fgrl/r0/CMD"]
    assert per_topic["fgrl/r0/scene"] == per_topic["fgrl/SIM/RESET"] == counts["fgrl/SIM/RESET"]
    # Time order on every topic, and the times are the simulation's: seq steps of 1/30 s.
    last: dict[str, int] = {}
    for _, channel, message, _ in messages:
        assert message.log_time >= last.get(channel.topic, 0), channel.topic
        last[channel.topic] = message.log_time
    first_scan = next(d for _, c, _, d in messages if c.topic == "fgrl/r0/SCAN")
    lcm_scan = msgs.laser_scan_t.decode(next(data for _, ch, data in source if ch == "fgrl/r0/SCAN"))
    assert first_scan.frame_id == "r0"
    assert list(first_scan.ranges) == pytest.approx(list(lcm_scan.ranges))
    assert first_scan.start_angle == pytest.approx(lcm_scan.angle_min)
    assert first_scan.end_angle == pytest.approx(lcm_scan.angle_min + 23 * lcm_scan.angle_increment)
    stamp = first_scan.timestamp.seconds * 10**6 + first_scan.timestamp.nanos // 1000
    assert stamp == lcm_scan.utime == pytest.approx(lcm_scan.seq * 1e6 / 30, abs=1)


def _decoders():
    """Protobuf decoders for Foxglove's schemas (from the file's own descriptors) and JSON."""
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
    from mcap.decoder import DecoderFactory

    class Factory(DecoderFactory):
        def decoder_for(self, encoding, schema):
            if encoding == "json":
                return lambda data: json.loads(data)
            if encoding != "protobuf":
                return None
            fds = descriptor_pb2.FileDescriptorSet.FromString(schema.data)
            pool = descriptor_pool.DescriptorPool()
            for fd in fds.file:
                pool.Add(fd)
            cls = message_factory.GetMessageClass(pool.FindMessageTypeByName(schema.name))
            return lambda data: cls.FromString(data)

    return [Factory()]


def test_conversion_of_a_damaged_log_counts_what_it_skips_and_bad_files_are_refused(tmp_path):
    path = tmp_path / "mixed.lcmlog"
    log = lcm.EventLog(str(path), "w", overwrite=True)
    odom = msgs.odometry_t()
    odom.robot, odom.utime = "r0", 1000
    log.write_event(1, "fgrl/r0/ODOM", odom.encode())
    log.write_event(2, "fgrl/r0/ODOM", odom.encode()[:-3])  # truncated
    log.write_event(3, "fgrl/r0/SCAN", b"\x01" * 40)  # garbage
    log.close()
    summary = export_mcap(path, tmp_path / "out.mcap")
    assert (summary.lcm_messages, summary.decode_errors) == (3, 2)
    assert summary.topics == {"fgrl/r0/tf": 1, "fgrl/r0/ODOM": 1, "fgrl/r0/path": 1}

    not_a_log = tmp_path / "notes.txt"
    not_a_log.write_text("hello\n" * 100)
    for argv, message in (
        (["mcap", str(not_a_log), str(tmp_path / "x.mcap")], "notes.txt"),
        (["mcap", str(tmp_path / "missing.lcmlog"), str(tmp_path / "x.mcap")], "no such log file"),
        (["mcap", str(path), str(tmp_path / "out.mcap")], "exists"),
        (["stats", "--log", str(tmp_path / "missing.lcmlog")], "no such log file"),
    ):
        done = subprocess.run([*LOG_CLI, *argv], capture_output=True, text=True)
        assert done.returncode == 2 and message in done.stderr, (argv, done.stderr)
    assert not (tmp_path / "x.mcap").exists() and not (tmp_path / "x.mcap.partial").exists()


def _ws_text_frames(sock: socket.socket, timeout_s: float = 10.0):
    """Text frames from a WebSocket server, one by one (unmasked server frames, no fragmentation)."""
    sock.settimeout(timeout_s)
    buf = b""

    def need(k):
        nonlocal buf
        while len(buf) < k:
            chunk = sock.recv(65536)
            if not chunk:
                raise ConnectionError("closed")
            buf += chunk

    while True:
        need(2)
        opcode, length = buf[0] & 0x0F, buf[1] & 0x7F
        head = 2
        if length == 126:
            need(4)
            length, head = struct.unpack(">H", buf[2:4])[0], 4
        elif length == 127:
            need(10)
            length, head = struct.unpack(">Q", buf[2:10])[0], 10
        need(head + length)
        payload, buf = buf[head : head + length], buf[head + length :]
        if opcode == 1:
            yield payload.decode()


def start_live_view(lcm_bus, tmp_path):
    """fgrl-log foxglove on a free port: (the process, its log, the port it said it serves)."""
    port_log = tmp_path / "foxglove.log"
    server = Child([*LOG_CLI, "foxglove", "--port", "0", "--lcm-url", lcm_bus], stderr=port_log.open("w"))
    deadline = time.monotonic() + 15
    while "ws://" not in port_log.read_text() and time.monotonic() < deadline:
        time.sleep(0.1)
    return server, port_log, int(port_log.read_text().split("ws://127.0.0.1:")[1].split()[0])


def test_live_foxglove_view_advertises_the_bus_with_foxglove_schemas(sim, lcm_bus, tmp_path):
    server, port_log, port = start_live_view(lcm_bus, tmp_path)
    try:
        _drive(lcm_bus, 30)
        with socket.create_connection(("127.0.0.1", port)) as sock:
            key = base64.b64encode(os.urandom(16)).decode()
            sock.sendall(
                (
                    f"GET / HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
                    f"Sec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n"
                    "Sec-WebSocket-Protocol: foxglove.sdk.v1\r\n\r\n"
                ).encode()
            )
            response = b""
            while b"\r\n\r\n" not in response:
                response += sock.recv(1)
            assert b" 101 " in response.split(b"\r\n")[0]
            advertised = {}
            frames = _ws_text_frames(sock)
            while "fgrl/r0/scene" not in advertised or "fgrl/r0/SCAN" not in advertised:
                m = json.loads(next(frames))
                if m.get("op") == "advertise":
                    advertised.update({c["topic"]: c["schemaName"] for c in m["channels"]})
        assert advertised["fgrl/r0/SCAN"] == "foxglove.LaserScan"
        assert advertised["fgrl/r0/tf"] == "foxglove.FrameTransform"
        assert advertised["fgrl/r0/scene"] == "foxglove.SceneUpdate"
    finally:
        assert server.stop() == 0


@pytest.mark.parametrize("subprotocol", ["foxglove.sdk.v1", "foxglove.websocket.v1"])
def test_the_live_view_serves_viewers_of_either_subprotocol_name(sim, lcm_bus, tmp_path, subprotocol):
    from websockets.sync.client import connect  # an independent client, not the project's

    server, port_log, port = start_live_view(lcm_bus, tmp_path)
    try:
        _drive(lcm_bus, 30)
        with connect(f"ws://127.0.0.1:{port}", subprotocols=[subprotocol], open_timeout=10) as ws:
            assert ws.subprotocol == subprotocol
            schema_of, id_of, info = {}, {}, None
            while "fgrl/r0/SCAN" not in schema_of:
                m = json.loads(ws.recv(timeout=10))
                info = m if m.get("op") == "serverInfo" else info
                for c in m.get("channels", []) if m.get("op") == "advertise" else []:
                    schema_of[c["topic"]], id_of[c["topic"]] = c["schemaName"], c["id"]
            assert info is not None and schema_of["fgrl/r0/SCAN"] == "foxglove.LaserScan"
            # Subscribed, the scans arrive as binary message frames (opcode 1, then the subscription id).
            ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": 1, "channelId": id_of["fgrl/r0/SCAN"]}]}))
            _drive(lcm_bus, 10)
            frame = ws.recv(timeout=10)
            while isinstance(frame, str):
                frame = ws.recv(timeout=10)
            assert frame[0] == 1 and struct.unpack_from("<I", frame, 1)[0] == 1
        assert f"a viewer connected ({subprotocol})" in port_log.read_text()
    finally:
        assert server.stop() == 0


@pytest.mark.skipif(shutil.which("Xvfb") is None, reason="Xvfb is not installed (make sim installs it as root)")
def test_lcm_spy_finds_every_project_type_under_xvfb(sim, lcm_bus, tmp_path):
    from PIL import ImageGrab

    from fgrl.logs.spy import spy_command

    display = f":{50 + os.getpid() % 1000}"
    xvfb = Child(["Xvfb", display, "-screen", "0", "1024x640x24", "-nolisten", "tcp"], stderr=subprocess.DEVNULL)
    command, env, relay = spy_command(["--lcm-url", lcm_bus])
    assert (relay is not None) == lcm_bus.startswith("mpudpm://")  # Java's LCM speaks udpm only
    env["DISPLAY"] = display
    out = tmp_path / "spy.out"
    relaying = Child(relay) if relay else None
    try:
        time.sleep(1.0)
        spy = Child(command, stderr=subprocess.STDOUT, env=env, stdout=out.open("w"))
        try:
            _drive(lcm_bus, 200)
            deadline = time.monotonic() + 20
            while "LCM types" not in out.read_text() and time.monotonic() < deadline:
                time.sleep(0.2)
            while time.monotonic() < deadline:  # until the window has painted its table
                image = ImageGrab.grab(xdisplay=display)
                if len(image.crop((0, 0, 800, 100)).getcolors(1 << 16) or ()) > 2:
                    break
                _drive(lcm_bus, 30)
            assert spy.alive()
            image.save(tmp_path / "lcm-spy.png")
            assert (
                len(image.crop((0, 0, 800, 100)).getcolors(1 << 16) or ()) > 2
            )  # a window with text, not a blank screen
        finally:
            spy.stop()
    finally:
        xvfb.stop()
        if relaying:
            relaying.stop()
    types = len(list(Path(__file__).resolve().parents[1].joinpath("lcmtypes").glob("*.lcm")))
    assert f"Found {types} LCM types" in out.read_text()


def test_render_draws_an_episode_of_a_log_as_png_and_gif(recorded_log, tmp_path):
    from PIL import Image

    path, seen = recorded_log
    cli = [sys.executable, "-m", "fgrl.logs.render", str(path)]
    listing = subprocess.run([*cli, "--list"], capture_output=True, text=True, check=True).stdout
    assert listing.startswith("r0: ") and listing.count("steps") == seen["resets"]
    done = subprocess.run(
        [*cli, "--episode", "0", "--out", str(tmp_path), "--stride", "10"], capture_output=True, text=True
    )
    assert done.returncode == 0, done.stderr
    png, gif = Image.open(tmp_path / "r0-ep0.png"), Image.open(tmp_path / "r0-ep0.gif")
    assert png.size[0] > 300 and gif.n_frames > 1
    for bad, message in ((["--robot", "nobody"], "no robot"), (["--episode", "999"], "episodes in the log")):
        done = subprocess.run([*cli, *bad], capture_output=True, text=True)
        assert done.returncode == 2 and message in done.stderr


def test_log_stats_give_a_channels_rate_over_the_time_it_was_active(tmp_path):
    # 100 messages in 0.1 s (1 kHz) on one channel, a second channel once a second for 10 s.
    path = tmp_path / "burst.lcmlog"
    log = lcm.EventLog(str(path), "w", overwrite=True)
    t0 = 1_700_000_000_000_000
    events = [(t0 + k * 1_000_000, "SLOW", b"x") for k in range(11)]
    events += [(t0 + 5_000_000 + k * 1_000 + 1, "BURST", b"y") for k in range(100)]
    for utime, channel, data in sorted(events):  # a log is in time order, as lcm-logger writes it
        log.write_event(utime, channel, data)
    log.close()
    out = subprocess.run([*LOG_CLI, "stats", "--log", str(path), "--json"], capture_output=True, text=True, check=True)
    report = json.loads(out.stdout.strip().splitlines()[-1])
    rows = {r["channel"]: r for r in report["channels"]}
    assert rows["BURST"]["rate_hz"] == pytest.approx(1000.0, rel=0.01)  # not 100 / 10 s
    assert rows["BURST"]["active_s"] == pytest.approx(0.099, abs=1e-3)
    assert rows["SLOW"]["rate_hz"] == pytest.approx(1.0) and report["span_s"] == pytest.approx(10.0)


class _Viewer(threading.Thread):
    """An outside foxglove.websocket.v1 client that subscribes to every channel as it is advertised
    and counts the messages of each; it notes whether the server closed with a close frame."""

    def __init__(self, port: int) -> None:
        super().__init__(daemon=True)
        self.port = port
        self.counts: Counter[str] = Counter()
        self.topics: dict[int, str] = {}  # subscription id -> topic
        self.closed = None

    def run(self) -> None:
        from websockets.exceptions import ConnectionClosedError, ConnectionClosedOK
        from websockets.sync.client import connect

        deadline = time.monotonic() + 15
        while True:  # the live view may still be binding its port
            try:
                ws = connect(f"ws://127.0.0.1:{self.port}", subprotocols=["foxglove.websocket.v1"], open_timeout=5)
                break
            except OSError:
                if time.monotonic() > deadline:
                    self.closed = "never connected"
                    return
                time.sleep(0.2)
        with ws:
            try:
                while True:
                    frame = ws.recv(timeout=120)
                    if isinstance(frame, str):
                        m = json.loads(frame)
                        if m.get("op") == "advertise":
                            new = [
                                {"id": len(self.topics) + 1 + k, "channelId": c["id"]}
                                for k, c in enumerate(m["channels"])
                            ]
                            self.topics.update({n["id"]: c["topic"] for n, c in zip(new, m["channels"], strict=True)})
                            ws.send(json.dumps({"op": "subscribe", "subscriptions": new}))
                    elif frame[0] == 1:  # message data: opcode, subscription id, log time, payload
                        self.counts[self.topics[struct.unpack_from("<I", frame, 1)[0]]] += 1
            except ConnectionClosedOK:
                self.closed = "with a close frame"
            except ConnectionClosedError as exc:
                self.closed = f"without a close frame ({exc})"
            except TimeoutError:
                self.closed = "never"


def test_launch_with_foxglove_wait_shows_the_viewer_every_scan_of_the_run(lcm_bus, tmp_path):
    from fgrl.logs.mcap_export import read_log

    with socket.socket() as s:  # a free port for the live view
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    run_dir = tmp_path / "run"
    out = tmp_path / "launch.out"
    launch = Child(
        [sys.executable, "-m", "fgrl.run.launch", "--run-dir", str(run_dir), "--lcm-url", lcm_bus, "--algo", "td3",
         "--agents", "2", "--envs", "env1", "--rounds", "1", "--episodes-per-round", "2", "--max-steps", "60",
         "--foxglove", str(port), "--foxglove-wait", "--log"],
        stdout=out.open("w"), stderr=subprocess.STDOUT,
    )  # fmt: skip
    try:
        deadline = time.monotonic() + 30
        while "waiting for a Foxglove viewer" not in out.read_text() and time.monotonic() < deadline:
            time.sleep(0.1)
        assert "waiting for a Foxglove viewer" in out.read_text(), out.read_text()
        time.sleep(1.0)
        assert not (run_dir / "sim.log").exists()  # held: nothing else started
        viewer = _Viewer(port)
        viewer.start()
        deadline = time.monotonic() + 120
        while launch.alive() and time.monotonic() < deadline:
            time.sleep(0.2)
        assert launch.popen.returncode == 0, out.read_text()
        viewer.join(30)
    finally:
        launch.stop()
    said = out.read_text()
    assert "the viewer subscribed to every advertised channel; the run may start: starting" in said, said
    on_the_bus, resets_naming = Counter(), Counter()
    for _, channel, data in read_log(run_dir / "bus.lcmlog"):
        on_the_bus[channel] += 1
        if channel == "fgrl/SIM/RESET":
            resets_naming.update(r.robot for r in codec.decode(data).robots)
    for robot in ("agent0", "agent1"):
        scans = on_the_bus[f"fgrl/{robot}/SCAN"]
        assert scans >= 2 * 2, on_the_bus  # two episodes of at least two scans each
        assert viewer.counts[f"fgrl/{robot}/SCAN"] == scans  # every scan, the first ones included
        assert viewer.counts[f"fgrl/{robot}/scene"] == resets_naming[robot]  # each episode's scene
    assert viewer.counts["fgrl/SIM/RESET"] == on_the_bus["fgrl/SIM/RESET"]
    assert viewer.closed == "with a close frame"
    assert "Task was destroyed" not in (run_dir / "foxglove.log").read_text()


def test_fgrl_spy_help_tells_and_exits_zero():
    """Its own words, then lcm-spy's options (lcm-spy's --help exits 1: asking for help is no error)."""
    done = subprocess.run([sys.executable, "-m", "fgrl.logs.spy", "--help"], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert "lcm-spy's own options follow" in done.stdout
