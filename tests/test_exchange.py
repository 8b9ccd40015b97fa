"""The weight exchange: models arrive whole, with 5% of the packets dropped, on a private bus."""

from __future__ import annotations

import hashlib
import threading
import time

import torch
from fgrl import channels, msgs
from fgrl.federated.exchange import Exchange, pack_model, unpack_model
from fgrl.nav.config import TD3Config
from fgrl.nav.td3 import TD3


def a_model(seed=0) -> dict:
    return TD3(28, 2, TD3Config(), seed=seed).model_tensors()


def receive_in_thread(name, url, count, timeout_s, drop, out, prefix="fgrl"):
    def run():
        ex = Exchange(name, lcm_url=url, prefix=prefix, receive=(channels.local_models(prefix),), drop=drop, seed=7)
        out.extend(ex.take(timeout_s, count))
        # Keep answering for a moment: a sender may still be waiting for a lost confirmation.
        end = time.monotonic() + 1.0
        while time.monotonic() < end:
            ex.poll(0.01)
        ex.close()

    t = threading.Thread(target=run)
    t.start()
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
    time.sleep(0.3)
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
    time.sleep(0.3)
    sender = Exchange("agent1", lcm_url=lcm_bus, drop=0.05, seed=3)
    payloads = [pack_model(a_model(s)) for s in (2, 3)]
    started = time.monotonic()
    transfers = [
        sender.start(
            channels.local_models("fgrl"), p, kind=msgs.model_chunk_t.LOCAL_MODEL, round=1, receivers={"aggregator"}
        )
        for p in payloads
    ]
    assert all(sender.wait(tr, 60.0) for tr in transfers)
    t.join(60)
    assert sorted(r.payload for r in got) == sorted(payloads)
    assert time.monotonic() - started < 30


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
    time.sleep(0.3)
    sender = Corrupting("agent2", lcm_url=lcm_bus)
    payload = pack_model({"w": torch.ones(10_000)})
    tr = sender.start(channels.local_models("fgrl"), payload, kind=1, round=1, receivers={"aggregator"})
    assert not sender.wait(tr, 2.0)
    t.join(10)
    assert got == []
    assert tr.rejected == {"aggregator"} and not tr.confirmed
