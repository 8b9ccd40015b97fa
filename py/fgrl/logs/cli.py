"""fgrl-log: look at the bus of a run, live or from a log file.

  fgrl-log stats [--log FILE]          message rates, sizes and decode errors per channel
  fgrl-log echo CHANNEL [--log FILE]   decoded messages as JSON lines (CHANNEL is a regex)
  fgrl-log record FILE                 record the bus to a log file (lcm-logger's format)
  fgrl-log play FILE [--speed S]       replay a log on the bus (lcm-logplayer)
  fgrl-log mcap IN.lcmlog OUT.mcap     convert a log for Foxglove
  fgrl-log foxglove [--port P]         serve the live bus to Foxglove (WebSocket, 127.0.0.1)

Logs are lcm-logger's format (lcm-logplayer, lcm-spy and lcm.EventLog read them);
`fgrl-launch --log` records one per run (bus.lcmlog). Listeners ask for a 4 MiB socket
buffer and a deep queue: LCM's default queue of 30 messages made lcm-logger lose 7-10%
of a busy 2-core run's messages (docs/observability.md).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import select
import signal
import sys
import time
from pathlib import Path

import lcm

from fgrl.logs.codec import DecodeError, decode, to_dict, type_name
from fgrl.logs.foxglove_bus import FoxgloveBus
from fgrl.logs.mcap_export import export_mcap, read_log
from fgrl.logs.stats import BusStats
from fgrl.logs.ws_subprotocol import LEGACY, SDK, SubprotocolFrontDoor
from fgrl.transport import channels


def lcm_tool(name: str) -> str:
    """Path of one of the LCM wheel's programs (lcm-logger, lcm-logplayer, lcm-spy)."""
    path = Path(lcm.__file__).resolve().parent.parent / "bin" / name
    if not path.exists():
        raise FileNotFoundError(f"{name} is not in the lcm wheel at {path.parent}: reinstall lcm (make sim)")
    return str(path)


RECEIVE_BUFFER = 4 * 1024 * 1024  # asked of the kernel, which grants at most net.core.rmem_max
QUEUE_CAPACITY = 100_000  # LCM's default, 30 messages, drops whole bursts when the listener is descheduled


def listening_url(url: str | None) -> str:
    """The bus URL with a large socket buffer: a listener must not lose what a busy machine delays."""
    url = url or os.environ.get("LCM_DEFAULT_URL") or "udpm://239.255.76.67:7667?ttl=0"
    if not url.startswith(("udpm://", "mpudpm://")) or "recv_buf_size=" in url:
        return url
    return f"{url}{'&' if '?' in url else '?'}recv_buf_size={RECEIVE_BUFFER}"


def live(url: str | None, pattern: str, handler, duration_s: float | None, tick=None, tick_s: float = 1.0) -> None:
    """Calls handler(channel, data, t) for every message on the bus until duration_s (None: Ctrl-C)."""
    bus = lcm.LCM(listening_url(url))
    sub = bus.subscribe(pattern, lambda channel, data: handler(channel, data, time.monotonic()))
    sub.set_queue_capacity(QUEUE_CAPACITY)
    end = None if duration_s is None else time.monotonic() + duration_s
    next_tick = time.monotonic() + tick_s
    fd = bus.fileno()
    try:
        while end is None or time.monotonic() < end:
            ready, _, _ = select.select([fd], [], [], 0.1)
            if ready:
                bus.handle()
            if tick and time.monotonic() >= next_tick:
                tick()
                next_tick += tick_s
    except KeyboardInterrupt:  # SIGTERM at the end of a run: what already arrived is still handled
        drain_until = time.monotonic() + 1.0
        while time.monotonic() < drain_until and select.select([fd], [], [], 0.05)[0]:
            bus.handle()
        raise


def _table(rows: list[dict], counters: dict | None) -> str:
    header = f"{'channel':40s} {'type':26s} {'msgs':>9s} {'rate Hz':>9s} {'bytes':>9s} {'errors':>7s}"
    lines = [header, "-" * len(header)]
    for r in rows:
        lines.append(
            f"{r['channel'][:40]:40s} {r['type'][:26]:26s} {r['messages']:9d} {r['rate_hz']:9.1f} "
            f"{r['mean_bytes']:9.0f} {r['decode_errors']:7d}"
        )
    if counters:
        lines.append("simulator drops: " + ", ".join(f"{k} {v}" for k, v in counters.items()))
    return "\n".join(lines)


def cmd_stats(args) -> int:
    stats = BusStats(window_s=args.window)
    if args.log:
        first = last = None
        for utime, channel, data in read_log(args.log):
            t = utime / 1e6
            first = t if first is None else first
            last = t
            stats.add(channel, data, t)
        span = max((last or 0.0) - (first or 0.0), 1e-9)
        rows = stats.rows_while_active()  # a channel's rate over the time it was active
        if args.json:
            print(json.dumps({"channels": rows, "simulator": stats.simulator_counters(), "span_s": round(span, 3)}))
        else:
            print(_table(rows, stats.simulator_counters()))
        return 0

    def show() -> None:
        rows = stats.rows(time.monotonic())
        if args.json:
            print(json.dumps({"channels": rows, "simulator": stats.simulator_counters()}), flush=True)
        elif sys.stdout.isatty():
            print("\x1b[H\x1b[2J" + _table(rows, stats.simulator_counters()), flush=True)
        else:
            print(_table(rows, stats.simulator_counters()) + "\n", flush=True)

    try:
        live(args.lcm_url, ".*", stats.add, args.duration, tick=show, tick_s=args.interval)
    except KeyboardInterrupt:
        pass
    show()
    return 0


def cmd_echo(args) -> int:
    pattern = re.compile(args.channel)
    state = {"n": 0}

    class Done(Exception):
        pass

    def emit(channel: str, data: bytes, t: float) -> None:
        if not pattern.fullmatch(channel):
            return
        try:
            msg = decode(data)
            line = {"channel": channel, "t": t, "type": type_name(msg), "message": to_dict(msg)}
        except DecodeError as exc:
            line = {"channel": channel, "t": t, "error": str(exc), "bytes": len(data)}
        print(json.dumps(line), flush=True)
        state["n"] += 1
        if args.count and state["n"] >= args.count:
            raise Done

    try:
        if args.log:
            for utime, channel, data in read_log(args.log):
                emit(channel, data, utime / 1e6)
        else:
            live(args.lcm_url, args.channel, lambda c, d, _: emit(c, d, time.time()), args.duration)  # wall clock
    except (Done, KeyboardInterrupt):
        pass
    except BrokenPipeError:  # `fgrl-log echo ... | head`
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
    return 0


def _interrupt(*_) -> None:
    raise KeyboardInterrupt


def cmd_record(args) -> int:
    """Writes every message of the bus to an LCM log (lcm-logger's format) until SIGINT/SIGTERM."""
    out = Path(args.file)
    if out.exists() and not args.force:
        print(f"fgrl-log: error: {out} exists (pass --force to overwrite it)", file=sys.stderr)
        return 2
    log = lcm.EventLog(str(out), "w", overwrite=True)
    state = {"n": 0}

    def write(channel: str, data: bytes, t: float) -> None:
        log.write_event(int(time.time() * 1e6), channel, data)
        state["n"] += 1

    signal.signal(signal.SIGTERM, _interrupt)  # a launcher stops its children with SIGTERM
    try:
        live(args.lcm_url, args.channels, write, args.duration)
    except KeyboardInterrupt:
        pass
    finally:
        log.close()
    if not args.quiet:
        print(f"{out}: {state['n']} messages", file=sys.stderr)
    return 0


def cmd_play(args) -> int:
    if not Path(args.file).is_file():
        print(f"fgrl-log: error: no such log file: {args.file}", file=sys.stderr)
        return 2
    argv = [lcm_tool("lcm-logplayer"), "--speed", str(args.speed)]
    if args.lcm_url:
        argv += ["--lcm-url", args.lcm_url]
    if args.channels:
        argv += ["--regexp", args.channels]
    os.execv(argv[0], [*argv, str(args.file)])


def cmd_mcap(args) -> int:
    t0 = time.monotonic()
    summary = export_mcap(args.input, args.output, overwrite=args.force, model_data=args.model_data)
    wall = time.monotonic() - t0
    print(
        f"{args.output}: {summary.mcap_messages} messages on {len(summary.topics)} topics from "
        f"{summary.lcm_messages} LCM messages ({summary.decode_errors} undecodable, skipped) in {wall:.1f} s"
    )
    return 0


class _Subscriptions:
    """The live view's ServerListener: says when a viewer has subscribed to what it will watch
    (fgrl-launch --foxglove-wait holds the run until then)."""

    def __init__(self, advertised: int) -> None:
        self.advertised = advertised
        self.topics: dict[int, set[str]] = {}  # per client id
        self.changed = 0.0  # when a subscription last came [monotonic s]
        self.ready_said = False

    def on_subscribe(self, client, channel) -> None:
        self.topics.setdefault(client.id, set()).add(channel.topic)
        self.changed = time.monotonic()

    def on_unsubscribe(self, client, channel) -> None:
        self.topics.get(client.id, set()).discard(channel.topic)

    def check(self, connected_at: float | None) -> None:
        """Once: 'the run may start' when a viewer has subscribed to every advertised channel, or
        its subscriptions have rested SETTLE_S (a viewer subscribes to what its panels show), or
        none came within IDLE_VIEWER_S of its connection."""
        if self.ready_said or connected_at is None:
            return
        most = max((len(t) for t in self.topics.values()), default=0)
        now = time.monotonic()
        if most and (most >= self.advertised or now - self.changed >= SETTLE_S):
            what = (
                "every advertised channel"
                if most >= self.advertised
                else f"{most} of the {self.advertised} advertised channels"
            )
            print(f"fgrl-log: the viewer subscribed to {what}; the run may start", file=sys.stderr, flush=True)
        elif not most and now - connected_at >= IDLE_VIEWER_S:
            print(f"fgrl-log: the viewer subscribed to none of the {self.advertised} advertised channels in "
                  f"{IDLE_VIEWER_S:g} s; the run may start", file=sys.stderr, flush=True)  # fmt: skip
        else:
            return
        self.ready_said = True


SETTLE_S = 2.0
"""Seconds without a new subscription after which a viewer has subscribed to what it watches."""
IDLE_VIEWER_S = 10.0
"""Seconds a connected viewer that subscribes to nothing holds the run."""


def cmd_foxglove(args) -> int:
    import foxglove

    context = foxglove.Context()
    bus = FoxgloveBus(context)
    robots = [r for r in (args.robots or "").split(",") if r]
    subscriptions = _Subscriptions(bus.advertise(args.prefix, robots) if robots else 0)
    # The SDK's server on a private port; the front door on the public one serves viewers of
    # either subprotocol name (fgrl.logs.ws_subprotocol says why).
    server = foxglove.start_server(
        name="fgrl", host="127.0.0.1", port=0, context=context, server_listener=subscriptions
    )  # fmt: skip
    connected_at = None

    def viewer(subprotocol: str) -> None:
        nonlocal connected_at
        connected_at = connected_at or time.monotonic()
        print(f"fgrl-log: a viewer connected ({subprotocol})", file=sys.stderr, flush=True)

    door = SubprotocolFrontDoor(args.host, args.port, server.port, on_viewer=viewer)
    try:
        port = door.start()
    except OSError as exc:
        server.stop()
        print(f"fgrl-log: error: cannot listen on {args.host}:{args.port}: {exc}", file=sys.stderr)
        return 2
    print(
        f"Foxglove: open ws://{args.host}:{port} (Open connection > Foxglove WebSocket; subprotocol {SDK} or {LEGACY})",
        file=sys.stderr,
        flush=True,
    )
    signal.signal(signal.SIGTERM, _interrupt)
    try:
        live(args.lcm_url, ".*", lambda channel, data, t: bus.handle(channel, data), args.duration,
             tick=lambda: subscriptions.check(connected_at), tick_s=0.1)  # fmt: skip
    except KeyboardInterrupt:
        pass
    finally:
        server.stop()  # first: it closes each viewer's connection with a close frame, through the door
        door.stop()
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="fgrl-log", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    sub = p.add_subparsers(dest="command", required=True)

    def bus_options(q, *, duration=True):
        q.add_argument("--lcm-url", default=None, help="LCM provider URL (default: LCM's)")
        if duration:
            q.add_argument(
                "--duration", type=float, default=None, help="stop after this many seconds (default: Ctrl-C)"
            )

    q = sub.add_parser("stats", help="message rates, sizes and decode errors per channel")
    q.add_argument("--log", type=Path, default=None, help="summarise a log file instead of the live bus")
    q.add_argument("--interval", type=float, default=1.0, help="seconds between refreshes")
    q.add_argument("--window", type=float, default=2.0, help="seconds the live rate is averaged over")
    q.add_argument("--json", action="store_true", help="one JSON object per refresh")
    bus_options(q)
    q.set_defaults(run=cmd_stats)

    q = sub.add_parser("echo", help="decoded messages as JSON lines")
    q.add_argument("channel", help="channel name or regular expression (whole name), e.g. 'fgrl/r0/ODOM' or '.*'")
    q.add_argument("--log", type=Path, default=None, help="read a log file instead of the live bus")
    q.add_argument("--count", type=int, default=0, help="stop after this many messages (0: no limit)")
    bus_options(q)
    q.set_defaults(run=cmd_echo)

    q = sub.add_parser("record", help="record the bus to an LCM log file (until Ctrl-C or SIGTERM)")
    q.add_argument("file", type=Path)
    q.add_argument("--channels", default=".*", help="regular expression of the channels to record")
    q.add_argument("--force", action="store_true", help="overwrite FILE")
    q.add_argument("--quiet", action="store_true", help="no summary at the end")
    bus_options(q)
    q.set_defaults(run=cmd_record)

    q = sub.add_parser("play", help="replay a log file on the bus (lcm-logplayer)")
    q.add_argument("file", type=Path)
    q.add_argument("--speed", type=float, default=1.0, help="playback speed multiplier")
    q.add_argument("--channels", default=None, help="regular expression of the channels to play")
    bus_options(q, duration=False)
    q.set_defaults(run=cmd_play)

    q = sub.add_parser("mcap", help="convert a log file to MCAP with Foxglove's schemas")
    q.add_argument("input", type=Path)
    q.add_argument("output", type=Path)
    q.add_argument("--force", action="store_true", help="overwrite OUTPUT")
    q.add_argument("--model-data", action="store_true", help="keep the model chunks' bytes (base64; large)")
    q.set_defaults(run=cmd_mcap)

    q = sub.add_parser("foxglove", help="serve the live bus over Foxglove's WebSocket protocol")
    q.add_argument("--port", type=int, default=8765, help="TCP port (0: any free one)")
    q.add_argument("--host", default="127.0.0.1", help="address to bind (default: this host only)")
    q.add_argument("--prefix", default=channels.DEFAULT_PREFIX, help="the run's prefix, for --robots (default: fgrl)")
    q.add_argument(
        "--robots",
        default=None,
        metavar="A,B,...",
        help="advertise these robots' channels and the run's own before the first message, and say on stderr "
        "when a viewer has subscribed (fgrl-launch --foxglove-wait waits for that)",
    )
    bus_options(q)
    q.set_defaults(run=cmd_foxglove)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.run(args)
    except (FileNotFoundError, FileExistsError, ValueError, OSError) as exc:
        print(f"fgrl-log: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
