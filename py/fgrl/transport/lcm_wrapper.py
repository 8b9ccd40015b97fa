"""The base of every layer between a process and its lcm.LCM (faults for the tests, authentication):
it forwards everything, and a layer overrides what it changes."""

from __future__ import annotations


class WrappedLCM:
    """An lcm.LCM seen through a layer that changes what goes in or out (publish, subscribe);
    the rest goes straight to the inner instance."""

    def __init__(self, inner) -> None:
        self.inner = inner

    def publish(self, channel: str, data: bytes) -> None:
        self.inner.publish(channel, data)

    def subscribe(self, channel: str, handler):
        return self.inner.subscribe(channel, handler)

    def unsubscribe(self, subscription) -> None:
        self.inner.unsubscribe(subscription)

    def handle_timeout(self, timeout_ms: int) -> int:
        return self.inner.handle_timeout(timeout_ms)

    def handle(self) -> None:
        self.inner.handle()

    def fileno(self) -> int:
        return self.inner.fileno()
