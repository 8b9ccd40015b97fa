"""The live view for viewers of both Foxglove WebSocket subprotocol names.

foxglove-sdk's server accepts only the subprotocol `foxglove.sdk.v1`; Lichtblick (before
its late-2025 releases), the ws-protocol reference clients and older Foxglove apps offer
`foxglove.websocket.v1`, which names the same protocol (Foxglove's own statement; the
frames are identical) and are refused with HTTP 400. This front door listens on the
public port, forwards each connection to the SDK's server on a private loopback port and,
for a client that offers only `foxglove.websocket.v1`, swaps the name in the two handshake
headers; every byte after the handshake passes unchanged. Written by hand because no
option of the SDK selects the subprotocol and no maintained server speaks both names;
the protocol itself stays the SDK's.
"""

from __future__ import annotations

import asyncio
import re
import threading

SDK = "foxglove.sdk.v1"
LEGACY = "foxglove.websocket.v1"
_PROTOCOL_HEADER = re.compile(rb"(?im)^sec-websocket-protocol:[ \t]*([^\r\n]*)\r\n")


def rewrite_request(head: bytes) -> tuple[bytes, str | None]:
    """(the handshake request to forward, the subprotocol to answer with; None: leave the answer)."""
    match = _PROTOCOL_HEADER.search(head)
    if match is None:
        return head, None
    offered = [p.strip() for p in match.group(1).decode("latin-1").split(",")]
    if SDK in offered or LEGACY not in offered:
        return head, None
    return head[: match.start(1)] + SDK.encode() + head[match.end(1) :], LEGACY


def rewrite_response(head: bytes, answer: str | None) -> bytes:
    if answer is None:
        return head
    return _PROTOCOL_HEADER.sub(lambda m: b"Sec-WebSocket-Protocol: " + answer.encode() + b"\r\n", head, count=1)


class SubprotocolFrontDoor:
    """Listens on (host, port), forwards to the SDK's server at 127.0.0.1:backend_port; see the module."""

    def __init__(self, host: str, port: int, backend_port: int, *, on_viewer=None) -> None:
        self.host, self.requested_port, self.backend_port = host, port, backend_port
        self.on_viewer = on_viewer or (lambda subprotocol: None)
        self.viewers = 0
        self.port: int | None = None
        self._loop = asyncio.new_event_loop()
        self._ready = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._server: asyncio.AbstractServer | None = None
        self._error: BaseException | None = None

    def start(self) -> int:
        self._thread.start()
        self._ready.wait(10)
        if self._error is not None:
            raise self._error
        assert self.port is not None
        return self.port

    def stop(self, grace_s: float = 2.0) -> None:
        """Stops listening and lets each open connection finish (stop the SDK's server first: its
        close frames then reach the viewers through the door) for up to grace_s; what is left is
        cancelled, never abandoned mid-task."""
        if self._thread.is_alive():
            try:
                asyncio.run_coroutine_threadsafe(self._shutdown(grace_s), self._loop).result(grace_s + 3)
            except (TimeoutError, RuntimeError):
                pass
            self._loop.call_soon_threadsafe(self._loop.stop)
        self._thread.join(5)

    async def _shutdown(self, grace_s: float) -> None:
        if self._server is not None:
            self._server.close()
        others = [t for t in asyncio.all_tasks() if t is not asyncio.current_task()]
        if others:
            _, pending = await asyncio.wait(others, timeout=grace_s)
            for t in pending:
                t.cancel()
            await asyncio.gather(*pending, return_exceptions=True)

    def _run(self) -> None:
        asyncio.set_event_loop(self._loop)
        try:
            self._server = self._loop.run_until_complete(
                asyncio.start_server(self._serve, self.host, self.requested_port)
            )
            self.port = self._server.sockets[0].getsockname()[1]
        except OSError as exc:
            self._error = exc
            self._ready.set()
            return
        self._ready.set()
        self._loop.run_forever()

    async def _serve(self, client_r: asyncio.StreamReader, client_w: asyncio.StreamWriter) -> None:
        try:
            request = await client_r.readuntil(b"\r\n\r\n")
            request, answer = rewrite_request(request)
            server_r, server_w = await asyncio.open_connection("127.0.0.1", self.backend_port)
            server_w.write(request)
            response = await server_r.readuntil(b"\r\n\r\n")
            client_w.write(rewrite_response(response, answer))
            if b" 101 " in response.split(b"\r\n", 1)[0]:
                self.viewers += 1
                self.on_viewer(answer or SDK)
            await asyncio.gather(_pipe(client_r, server_w), _pipe(server_r, client_w))
        except (OSError, asyncio.IncompleteReadError, asyncio.LimitOverrunError):
            pass  # a client that leaves mid-handshake, or a server that refuses: nothing to keep
        finally:
            client_w.close()


async def _pipe(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
    try:
        while chunk := await reader.read(65536):
            writer.write(chunk)
            await writer.drain()
    except OSError:
        pass
    finally:
        writer.close()
