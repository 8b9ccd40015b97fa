"""Per-channel message rates, sizes and decode errors (what `ros2 topic hz` and lcm-spy show)."""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

from fgrl.logs.codec import SELF_TEST_CHANNEL, DecodeError, decode, type_name
from fgrl.transport import msgs


@dataclass
class ChannelRecord:
    type: str = "?"
    messages: int = 0
    bytes: int = 0
    decode_errors: int = 0
    recent: deque = field(default_factory=deque)  # receive times [s] within the rate window
    first: float | None = None  # [s], the channel's first message
    last: float | None = None  # [s], and its last


class BusStats:
    """Counts what arrives, channel by channel; the rate is over the last `window_s` seconds."""

    def __init__(self, window_s: float = 2.0) -> None:
        self.window_s = window_s
        self.channels: dict[str, ChannelRecord] = {}
        self.last_status: msgs.sim_status_t | None = None

    def add(self, channel: str, data: bytes, t: float) -> None:
        rec = self.channels.setdefault(channel, ChannelRecord())
        rec.messages += 1
        rec.bytes += len(data)
        rec.recent.append(t)
        rec.first = t if rec.first is None else rec.first
        rec.last = t
        if channel == SELF_TEST_CHANNEL:
            rec.type = "lcm self-test"
            return
        try:
            msg = decode(data)
        except DecodeError:
            rec.decode_errors += 1
            return
        rec.type = type_name(msg)
        if isinstance(msg, msgs.sim_status_t):
            self.last_status = msg

    def rows(self, now: float) -> list[dict]:
        out = []
        for name in sorted(self.channels):
            rec = self.channels[name]
            while rec.recent and rec.recent[0] < now - self.window_s:
                rec.recent.popleft()
            out.append({
                "channel": name, "type": rec.type, "messages": rec.messages,
                "rate_hz": round(len(rec.recent) / self.window_s, 1),
                "mean_bytes": round(rec.bytes / rec.messages, 1), "decode_errors": rec.decode_errors,
            })  # fmt: skip
        return out

    def rows_while_active(self) -> list[dict]:
        """For a whole log: each channel's rate over the time it was active (its first message to
        its last), not over the log's span; a channel that spoke once has no rate (0)."""
        out = []
        for name in sorted(self.channels):
            rec = self.channels[name]
            active = (rec.last - rec.first) if rec.messages > 1 else 0.0
            out.append({
                "channel": name, "type": rec.type, "messages": rec.messages,
                "rate_hz": round((rec.messages - 1) / active, 1) if active > 0 else 0.0,
                "active_s": round(active, 3),
                "mean_bytes": round(rec.bytes / rec.messages, 1), "decode_errors": rec.decode_errors,
            })  # fmt: skip
        return out

    def simulator_counters(self) -> dict[str, int] | None:
        """The simulator's own drop counters from its latest status message."""
        s = self.last_status
        if s is None:
            return None
        names = ("decode_errors", "rejected_resets", "rejected_commands", "clamped_commands", "stale_commands",
                 "unknown_robot_messages")  # fmt: skip
        return {n: int(getattr(s, n)) for n in names}
