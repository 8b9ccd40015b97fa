"""Models over LCM: chunked, paced, checked by a digest, and re-requested where lost.

A model (actor, critics, targets) is about 1.8 MB; UDP multicast loses large messages
and floods (docs/federated.md measures it), so a transfer is cut into chunks well under one
datagram, sent at a bounded rate, and assembled by each receiver, which asks for the
chunks it lacks and confirms when the SHA-256 of the whole matches. Nothing depends on
raising kernel buffer limits. Only the payload (parameters) and the round's two scalars
(zeta, phi) travel.

One LCM instance, one thread: call poll() (or the blocking helpers, which poll) to move
messages in both directions.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import random
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import lcm
import torch
from safetensors.torch import load as load_tensors
from safetensors.torch import save as save_tensors

from fgrl.transport import channels, msgs
from fgrl.transport.bus import open_lcm

CHUNK_BYTES = 16_000  # well under one 65,499-byte datagram
RATE_BYTES_PER_S = 20e6  # what one Python subscriber keeps up with on loopback
GAP_S = 0.03  # a receiver asks for missing chunks after this long without news
NUDGE_S = 0.25  # a sender repeats its last chunk after this long without an answer
MAX_PAYLOAD_BYTES = 256 << 20  # far above any model here; a forged size is refused, not allocated
TRANSFERS_PER_SENDER = 8  # incoming transfers remembered per sender; forged ids cannot fill memory
# Messages handled per poll and seconds of re-sending per poll: a flood of requests (every
# receiver asks again each GAP_S while a resend is still on its way) must never keep the loop
# from its deadlines.
MESSAGES_PER_POLL = 512
RESEND_S_PER_POLL = 0.05


def pack_model(tensors: dict[str, torch.Tensor], metadata: dict[str, str] | None = None) -> bytes:
    """A model as safetensors bytes (no pickled code), with string metadata in its header."""
    return save_tensors({k: v.detach().contiguous().cpu() for k, v in tensors.items()}, metadata=metadata)


def unpack_model(payload: bytes) -> dict[str, torch.Tensor]:
    """pack_model's tensors back."""
    return dict(load_tensors(payload))


def read_metadata(payload: bytes) -> dict[str, str]:
    """pack_model's metadata back (the safetensors header's __metadata__; its first 8 bytes give
    the header's length). ValueError for bytes that are not safetensors."""
    try:
        n = int.from_bytes(payload[:8], "little")
        header = json.loads(payload[8 : 8 + n])
        meta = header.get("__metadata__", {}) if isinstance(header, dict) else None
    except (ValueError, UnicodeDecodeError) as exc:
        raise ValueError(f"not a safetensors header ({exc})") from None
    if not isinstance(meta, dict):
        raise ValueError("not a safetensors header")
    return meta


@dataclass
class Received:
    """A complete transfer whose digest matched."""

    sender: str
    round: int
    kind: int
    zeta: float
    phi: float
    payload: bytes
    transfer_id: int


@dataclass
class _Incoming:
    first: msgs.model_chunk_t
    chunks: dict[int, bytes] = field(default_factory=dict)
    last_news: float = 0.0
    done: bool = False
    answer: int = 0  # COMPLETE or REJECTED, once done


@dataclass
class Transfer:
    """One outgoing transfer and who has confirmed it."""

    channel: str
    chunks: list[msgs.model_chunk_t]
    receivers: set[str]
    confirmed: set[str] = field(default_factory=set)
    rejected: set[str] = field(default_factory=set)
    last_news: float = 0.0
    # Chunks asked for and not yet sent again, in the order asked (a dict as an ordered set):
    # receivers that ask for the same chunks again and again get each one once.
    requested: dict[int, None] = field(default_factory=dict)

    @property
    def complete(self) -> bool:
        return self.receivers <= self.confirmed


class Exchange:
    def __init__(
        self,
        name: str,
        *,
        lcm_url: str | None = None,
        prefix: str = channels.DEFAULT_PREFIX,
        receive: tuple[str, ...] = (),
        drop: float = 0.0,
        seed: int | None = None,
        rate_bytes_per_s: float = RATE_BYTES_PER_S,
        lc: lcm.LCM | None = None,
    ) -> None:
        """name: who this process is; receive: the chunk channels it listens to;
        drop: the fraction of its outgoing packets it throws away (fault injection)."""
        self.name, self.prefix = name, prefix
        self.lc = lc or open_lcm(lcm_url)
        self.drop, self.rng = drop, random.Random(seed)
        self.rate = rate_bytes_per_s
        self.requests_channel = channels.transfer_requests(prefix)
        self.incoming: dict[tuple[str, int], _Incoming] = {}
        self.outgoing: dict[int, Transfer] = {}
        self.completed: list[Received] = []
        self.errors = 0  # undecodable messages and digest mismatches
        self.accept: Callable[[msgs.model_chunk_t], bool] = lambda chunk: True
        # Chunks this receiver will never take (a past round, say): their sender is told at once.
        self.refuse: Callable[[msgs.model_chunk_t], bool] = lambda chunk: False
        self._refused: set[tuple[str, int]] = set()
        self._subs = [self.lc.subscribe(self.requests_channel, self._on_request)]
        for ch in receive:
            sub = self.lc.subscribe(ch, self._on_chunk)
            # LCM keeps 30 messages per subscription by default: a model is ~110 chunks.
            sub.set_queue_capacity(2048)
            self._subs.append(sub)
        self._next_send = 0.0

    # -- sending -----------------------------------------------------------------------
    def _publish(self, channel: str, data: bytes) -> None:
        if self.drop and self.rng.random() < self.drop:
            return
        # Pace: never faster than the rate, so receivers' socket buffers do not overflow.
        now = time.monotonic()
        if now < self._next_send:
            time.sleep(self._next_send - now)
        self._next_send = max(now, self._next_send) + len(data) / self.rate
        self.lc.publish(channel, data)

    def start(
        self,
        channel: str,
        payload: bytes,
        *,
        kind: int,
        round: int,
        receivers: set[str],
        zeta: float = 0.0,
        phi: float = 0.0,
    ) -> Transfer:
        digest = hashlib.sha256(payload).hexdigest()
        tid = self.rng.getrandbits(62)
        n = max(1, -(-len(payload) // CHUNK_BYTES))
        chunks = []
        for i in range(n):
            c = msgs.model_chunk_t()
            c.sender, c.transfer_id, c.round, c.kind = self.name, tid, int(round), int(kind)
            c.zeta, c.phi, c.total_bytes, c.digest = float(zeta), float(phi), len(payload), digest
            c.chunk_index, c.num_chunks = i, n
            c.data = payload[i * CHUNK_BYTES : (i + 1) * CHUNK_BYTES]
            c.num_bytes = len(c.data)
            chunks.append(c)
        t = Transfer(channel, chunks, set(receivers))
        self.outgoing[tid] = t
        for c in chunks:
            self._send_chunk(t, c)
            self._pump_nowait()
        t.last_news = time.monotonic()
        return t

    def _send_chunk(self, t: Transfer, c: msgs.model_chunk_t) -> None:
        c.utime = int(time.time() * 1e6)
        self._publish(t.channel, c.encode())

    def _on_request(self, _channel: str, data: bytes) -> None:
        try:
            r = msgs.transfer_request_t.decode(data)
        except Exception:
            self.errors += 1
            return
        if r.sender != self.name or r.transfer_id not in self.outgoing:
            return
        t = self.outgoing[r.transfer_id]
        t.last_news = time.monotonic()
        if r.kind == msgs.transfer_request_t.COMPLETE:
            t.confirmed.add(r.requester)
        elif r.kind == msgs.transfer_request_t.REJECTED:
            t.rejected.add(r.requester)
        elif r.kind == msgs.transfer_request_t.MISSING:
            t.requested.update((i, None) for i in r.missing if 0 <= i < len(t.chunks))

    def _send_requested(self) -> None:
        """Sends requested chunks for at most RESEND_S_PER_POLL (paced, so this is also the
        limit on what one poll sends); the rest wait for the next poll."""
        end = time.monotonic() + RESEND_S_PER_POLL
        for t in list(self.outgoing.values()):
            while t.requested and time.monotonic() < end:
                i = next(iter(t.requested))
                del t.requested[i]
                self._send_chunk(t, t.chunks[i])

    # -- receiving ---------------------------------------------------------------------
    def _answer(self, sender: str, tid: int, kind: int, missing: list[int] = ()) -> None:
        r = msgs.transfer_request_t()
        r.utime, r.requester, r.sender, r.transfer_id, r.kind = int(time.time() * 1e6), self.name, sender, tid, kind
        r.missing = list(missing)[:4000]
        r.num_missing = len(r.missing)
        self._publish(self.requests_channel, r.encode())

    def _on_chunk(self, _channel: str, data: bytes) -> None:
        try:
            c = msgs.model_chunk_t.decode(data)
        except Exception:
            self.errors += 1
            return
        if not self._plausible(c):
            self.errors += 1
            return
        if self.refuse(c):
            if (c.sender, c.transfer_id) not in self._refused or c.chunk_index == c.num_chunks - 1:
                self._refused.add((c.sender, c.transfer_id))
                self._answer(c.sender, c.transfer_id, msgs.transfer_request_t.REJECTED)
            return
        if not self.accept(c):
            return
        key = (c.sender, c.transfer_id)
        inc = self.incoming.get(key)
        if inc is None:
            mine = [k for k in self.incoming if k[0] == c.sender]
            if len(mine) >= TRANSFERS_PER_SENDER:  # forget the quietest
                del self.incoming[min(mine, key=lambda k: self.incoming[k].last_news)]
            inc = self.incoming[key] = _Incoming(c)
        elif (c.num_chunks, c.total_bytes, c.digest, c.round) != (
            inc.first.num_chunks,
            inc.first.total_bytes,
            inc.first.digest,
            inc.first.round,
        ):
            self.errors += 1  # a chunk that contradicts its transfer's first one
            return
        if inc.done:  # our answer was lost: say it again
            self._answer(c.sender, c.transfer_id, inc.answer)
            return
        inc.chunks[c.chunk_index] = bytes(c.data)
        inc.last_news = time.monotonic()
        if len(inc.chunks) == inc.first.num_chunks:
            payload = b"".join(inc.chunks[i] for i in range(inc.first.num_chunks))
            inc.done = True
            inc.chunks = {}
            if hashlib.sha256(payload).hexdigest() != inc.first.digest or len(payload) != inc.first.total_bytes:
                self.errors += 1
                inc.answer = msgs.transfer_request_t.REJECTED
            else:
                f = inc.first
                self.completed.append(Received(f.sender, f.round, f.kind, f.zeta, f.phi, payload, f.transfer_id))
                inc.answer = msgs.transfer_request_t.COMPLETE
            self._answer(c.sender, c.transfer_id, inc.answer)

    @staticmethod
    def _plausible(c: msgs.model_chunk_t) -> bool:
        """A chunk whose sizes agree with each other and with how start() cuts payloads."""
        if not 0 <= c.total_bytes <= MAX_PAYLOAD_BYTES or c.num_chunks != max(1, -(-c.total_bytes // CHUNK_BYTES)):
            return False
        if not 0 <= c.chunk_index < c.num_chunks or c.num_bytes != len(c.data):
            return False
        last = c.total_bytes - (c.num_chunks - 1) * CHUNK_BYTES
        return c.num_bytes == (last if c.chunk_index == c.num_chunks - 1 else CHUNK_BYTES)

    # -- the loop ----------------------------------------------------------------------
    def _pump_nowait(self) -> None:
        for _ in range(MESSAGES_PER_POLL):
            if self.lc.handle_timeout(0) <= 0:
                return

    def poll(self, timeout_s: float = 0.01) -> None:
        """Handles what arrived (waiting up to timeout_s for the first), then the timers."""
        if self.lc.handle_timeout(max(0, int(timeout_s * 1000))) > 0:
            self._pump_nowait()
        self._send_requested()
        now = time.monotonic()
        # A transfer this receiver would no longer take (its round has passed) is forgotten, not
        # asked for: asking for it again and again kept its sender busy forever.
        self.incoming = {k: inc for k, inc in self.incoming.items() if inc.done or self.accept(inc.first)}
        for (sender, tid), inc in self.incoming.items():
            if not inc.done and now - inc.last_news > GAP_S:
                missing = list(itertools.islice((i for i in range(inc.first.num_chunks) if i not in inc.chunks), 4000))
                self._answer(sender, tid, msgs.transfer_request_t.MISSING, missing)
                inc.last_news = now
        for t in self.outgoing.values():
            if not t.complete and now - t.last_news > NUDGE_S:
                # Nobody answered: the last chunk tells a receiver that lost everything how many there are.
                self._send_chunk(t, t.chunks[-1])
                t.last_news = now

    def wait(self, transfer: Transfer, timeout_s: float) -> bool:
        """Polls until every receiver confirmed the transfer, or the time is up."""
        deadline = time.monotonic() + timeout_s
        while not transfer.complete and time.monotonic() < deadline:
            self.poll(0.005)
        return transfer.complete

    def take(self, timeout_s: float, count: int = 1) -> list[Received]:
        """Polls until count transfers completed (or the time is up) and hands them over."""
        deadline = time.monotonic() + timeout_s
        while len(self.completed) < count and time.monotonic() < deadline:
            self.poll(0.005)
        out, self.completed = self.completed[:count], self.completed[count:]
        return out

    def reoffer(self, transfer: Transfer) -> None:
        """Sends the transfer's last chunk again, as if nobody had confirmed it: a receiver
        that lost it (a restarted one) asks for the rest; one that has it confirms again."""
        self._send_chunk(transfer, transfer.chunks[-1])

    def forget(self, transfer: Transfer) -> None:
        self.outgoing = {k: v for k, v in self.outgoing.items() if v is not transfer}

    def close(self) -> None:
        for s in self._subs:
            self.lc.unsubscribe(s)
        self._subs = []
