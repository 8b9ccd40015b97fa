"""Per-channel message rates, sizes and decode errors (what `ros2 topic hz` and lcm-spy show)."""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

from fgrl import msgs
from fgrl.logs.codec import SELF_TEST_CHANNEL, DecodeError, decode, type_name


@dataclass
class ChannelRecord:
    type: str = "?"
    messages: int = 0
    bytes: int = 0
    decode_errors: int = 0
    recent: deque = field(default_factory=deque)  # receive times [s] within the rate window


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

    def simulator_counters(self) -> dict[str, int] | None:
        """The simulator's own drop counters from its latest status message."""
        s = self.last_status
        if s is None:
            return None
        names = ("decode_errors", "rejected_resets", "rejected_commands", "clamped_commands", "stale_commands",
                 "unknown_robot_messages")  # fmt: skip
        return {n: int(getattr(s, n)) for n in names}
