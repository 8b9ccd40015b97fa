"""An LCM log file (lcm-logger's format) to an MCAP file that Foxglove opens as it is."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import foxglove
import lcm

from fgrl.logs.foxglove_bus import FoxgloveBus

LOG_SYNC = bytes.fromhex("EDA1DA01")  # every event of an LCM log starts with it (lcm-logger's format)


@dataclass
class ExportSummary:
    lcm_messages: int
    mcap_messages: int
    decode_errors: int
    topics: dict[str, int]


def read_log(path: Path):
    """(receive utime, channel, data) of every event of an LCM log; a clear error for a file that is not one."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no such log file: {path}")
    with path.open("rb") as f:
        head = f.read(4)
    if head and head != LOG_SYNC:  # lcm.EventLog would skip a whole foreign file looking for events
        raise ValueError(f"{path}: not an LCM log (it does not start with an event header)")
    try:
        log = lcm.EventLog(str(path), "r")
    except OSError as exc:
        raise ValueError(f"{path}: not an LCM log ({exc})") from exc
    try:
        while True:
            try:
                event = log.read_next_event()
            except (OSError, ValueError) as exc:  # a truncated tail, as a crash leaves it: stop there
                raise ValueError(f"{path}: unreadable event ({exc})") from exc
            if event is None:
                return
            yield event.timestamp, event.channel, event.data
    finally:
        log.close()


def export_mcap(source: Path, target: Path, *, overwrite: bool = False, model_data: bool = False) -> ExportSummary:
    """Converts `source` to `target`, atomically: a failed conversion leaves no half file behind."""
    target = Path(target)
    if target.exists() and not overwrite:
        raise FileExistsError(f"{target} exists (pass --force to overwrite it)")
    partial = target.with_name(target.name + ".partial")
    context = foxglove.Context()
    bus = FoxgloveBus(context, model_data=model_data)
    n = 0
    writer = foxglove.open_mcap(partial, allow_overwrite=True, context=context)
    try:
        for _, channel, data in read_log(source):
            bus.handle(channel, data)
            n += 1
        writer.close()
    except BaseException:
        writer.close()
        partial.unlink(missing_ok=True)
        raise
    os.replace(partial, target)
    return ExportSummary(
        lcm_messages=n,
        mcap_messages=sum(bus.counts.values()),
        decode_errors=sum(bus.decode_errors.values()),
        topics=dict(bus.counts),
    )
