"""The weight exchange: models arrive whole, with 5% of the packets dropped, on a private bus."""

from __future__ import annotations

import hashlib
import threading
import time

import torch

from fgrl.federated.exchange import GAP_S, Exchange, pack_model, unpack_model
from fgrl.rl.config import TD3Config
from fgrl.rl.td3 import TD3
from fgrl.transport import channels, msgs


def a_model(seed=0) -> dict:
    return TD3(28, 2, TD3Config(), seed=seed).model_tensors()


def receive_in_thread(name, url, count, timeout_s, drop, out, prefix="fgrl"):
    """A receiver in a thread; returns once it has subscribed (no sleep that hopes it has)."""
    subscribed = threading.Event()

    def run():
        ex = Exchange(name, lcm_url=url, prefix=prefix, receive=(channels.local_models(prefix),), drop=drop, seed=7)
        subscribed.set()
        out.extend(ex.take(timeout_s, count))
        # Keep answering for a moment: a sender may still be waiting for a lost confirmation.
        end = time.monotonic() + 1.0
        while time.monotonic() < end:
            ex.poll(0.01)
        ex.close()

    t = threading.Thread(target=run)
    t.start()
    assert subscribed.wait(30), "the receiver did not start"
    return t


def test_a_model_round_trips_bit_for_bit(lcm_bus):
    model = a_model()
    payload = pack_model(model)
    assert len(payload) > 1_500_000  # actor, twin critics and their targets
    back = unpack_model(payload)
    assert set(back) == set(model) and all(torch.equal(back[k], model[k]) for k in model)


def test_transfer_completes_and_digest_matches(lcm_bus):
    got = []
    t = receive_in_thread("aggregator", lcm_bus, 1, 20.0, 0.0, got)
    sender = Exchange("agent0", lcm_url=lcm_bus)
    payload = pack_model(a_model(1))
    tr = sender.start(
        channels.local_models("fgrl"),
        payload,
        kind=msgs.model_chunk_t.LOCAL_MODEL,
        round=3,
        receivers={"aggregator"},
        zeta=0.6,
        phi=450.0,
    )
    assert sender.wait(tr, 20.0)
    t.join(30)
    assert len(got) == 1
    r = got[0]
    assert (r.sender, r.round, r.zeta, r.phi) == ("agent0", 3, 0.6, 450.0)
    assert hashlib.sha256(r.payload).digest() == hashlib.sha256(payload).digest()


def test_transfer_completes_with_five_percent_of_packets_dropped_both_ways(lcm_bus):
    got = []
    t = receive_in_thread("aggregator", lcm_bus, 2, 60.0, 0.05, got)
    sender = Exchange("agent1", lcm_url=lcm_bus, drop=0.05, seed=3)
    payloads = [pack_model(a_model(s)) for s in (2, 3)]
    transfers = [
        sender.start(
            channels.local_models("fgrl"), p, kind=msgs.model_chunk_t.LOCAL_MODEL, round=1, receivers={"aggregator"}
        )
        for p in payloads
    ]
    assert all(sender.wait(tr, 60.0) for tr in transfers)
    t.join(60)
    assert sorted(r.payload for r in got) == sorted(payloads)


class Corrupting(Exchange):
    """Flips one byte of every chunk 0 it sends, as a bad link (or a forger) would."""

    corrupted: set = set()

    def _send_chunk(self, t, c):
        if c.chunk_index == 0 and id(c) not in self.corrupted:
            c.data = bytes([c.data[0] ^ 0xFF]) + bytes(c.data[1:])
            self.corrupted.add(id(c))
        super()._send_chunk(t, c)


def test_a_corrupt_transfer_is_rejected_not_delivered(lcm_bus):
    got = []
    t = receive_in_thread("aggregator", lcm_bus, 1, 3.0, 0.0, got)
    sender = Corrupting("agent2", lcm_url=lcm_bus)
    payload = pack_model({"w": torch.ones(10_000)})
    tr = sender.start(channels.local_models("fgrl"), payload, kind=1, round=1, receivers={"aggregator"})
    assert not sender.wait(tr, 2.0)
    t.join(10)
    assert got == []
    assert tr.rejected == {"aggregator"} and not tr.confirmed


class ScriptedBus:
    """An in-process stand-in for lcm.LCM: what is published is recorded, and handle_timeout
    delivers the messages queued by the test (and, when `flood` is set, a fresh one every call:
    a peer that never stops asking)."""

    class _Sub:
        def set_queue_capacity(self, n):
            pass

    def __init__(self):
        self.handlers, self.queue, self.published, self.flood = {}, [], [], None

    def subscribe(self, channel, handler):
        self.handlers[channel] = handler
        return self._Sub()

    def unsubscribe(self, sub):
        pass

    def publish(self, channel, data):
        self.published.append((channel, data))

    def handle_timeout(self, ms):
        if not self.queue and self.flood is None:
            return 0
        channel, data = self.queue.pop(0) if self.queue else self.flood()
        self.handlers[channel](channel, data)
        return 1


def a_request(requester, sender, tid, kind, missing=()):
    r = msgs.transfer_request_t()
    r.utime, r.requester, r.sender, r.transfer_id, r.kind = 0, requester, sender, tid, kind
    r.missing, r.num_missing = list(missing), len(missing)
    return channels.transfer_requests("fgrl"), r.encode()


def test_a_sender_asked_for_the_same_chunks_again_and_again_sends_each_once_and_keeps_its_deadline():
    """Every receiver asks again each GAP_S while a resend is on its way; a sender that answered
    each request in full, inside one loop that ran while requests came, never left that loop
    (an aggregator stuck for minutes in one round, seen in CI under load)."""
    bus = ScriptedBus()
    sender = Exchange("aggregator", lc=bus, rate_bytes_per_s=1e12)
    payload = pack_model({"w": torch.arange(40_000, dtype=torch.float32)})  # 10 chunks
    tr = sender.start("GLOBAL", payload, kind=2, round=2, receivers={"agent0"})
    tid, n = tr.chunks[0].transfer_id, len(tr.chunks)
    bus.published.clear()
    bus.queue = [a_request("agent0", "aggregator", tid, msgs.transfer_request_t.MISSING, range(n))] * 200
    sender.poll(0)
    resent = [msgs.model_chunk_t.decode(d).chunk_index for ch, d in bus.published if ch == "GLOBAL"]
    assert sorted(resent) == list(range(n))  # 200 requests for every chunk: each sent once
    # A peer that never stops asking: wait() still returns at its deadline.
    bus.flood = lambda: a_request("agent0", "aggregator", tid, msgs.transfer_request_t.MISSING, range(n))
    done = threading.Event()
    threading.Thread(target=lambda: (sender.wait(tr, 0.2), done.set()), daemon=True).start()
    assert done.wait(60), "wait() never returned while requests kept coming"


def test_a_receiver_forgets_a_transfer_of_a_round_it_no_longer_takes():
    """An agent that gave up on round 2's global model (its wait ended first) must not ask for
    the rest of it from round 3 on: it would never take those chunks, and its requests kept the
    aggregator re-sending forever."""
    bus = ScriptedBus()
    receiver = Exchange("agent0", lc=bus, receive=(channels.global_model("fgrl"),))
    wanted = {"round": 2}
    receiver.accept = lambda c: c.round == wanted["round"]
    sender = Exchange("aggregator", lc=ScriptedBus(), rate_bytes_per_s=1e12)
    tr = sender.start("unused", pack_model({"w": torch.zeros(40_000)}), kind=2, round=2, receivers={"agent0"})
    bus.queue = [(channels.global_model("fgrl"), tr.chunks[0].encode())]  # the rest is lost
    receiver.poll(0)
    time.sleep(GAP_S * 2)
    receiver.poll(0)

    def missing_requests():
        return [d for ch, d in bus.published if ch == channels.transfer_requests("fgrl")
                and msgs.transfer_request_t.decode(d).kind == msgs.transfer_request_t.MISSING]  # fmt: skip

    assert missing_requests(), "the receiver should ask for the chunks of a transfer it still takes"
    bus.published.clear()
    wanted["round"] = 3
    for _ in range(3):
        time.sleep(GAP_S * 2)
        receiver.poll(0)
    assert missing_requests() == [] and receiver.incoming == {}
