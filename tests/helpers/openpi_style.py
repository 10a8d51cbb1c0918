"""A stand-in for openpi's side of the wire, written from openpi's protocol, not from our implementation.

- ``reference_codec``: the openpi msgpack-numpy format spelled out directly on msgpack (used when the real
  ``openpi_client.msgpack_numpy`` is not installed).
- ``start_openpi_style_server``: behaves like openpi's ``WebsocketPolicyServer``: metadata first, then
  obs -> ``policy.infer(obs)`` dict (plus ``server_timing``), traceback text frame + 1011 close on error,
  ``/healthz``. It has no reset message and does not understand one.
"""
from __future__ import annotations

import asyncio
import http
import threading
import traceback
import types
from typing import Any, Callable

import msgpack
import numpy as np
import websockets
from websockets.asyncio.server import serve
from websockets.frames import CloseCode


def _pack_hook(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        return {b"__ndarray__": True, b"data": obj.tobytes(), b"dtype": obj.dtype.str, b"shape": obj.shape}
    if isinstance(obj, np.generic):
        return {b"__npgeneric__": True, b"data": obj.item(), b"dtype": obj.dtype.str}
    return obj


def _unpack_hook(obj: dict) -> Any:
    if b"__ndarray__" in obj:
        return np.ndarray(buffer=obj[b"data"], dtype=np.dtype(obj[b"dtype"]), shape=obj[b"shape"])
    if b"__npgeneric__" in obj:
        return np.dtype(obj[b"dtype"]).type(obj[b"data"])
    return obj


reference_codec = types.SimpleNamespace(
    packb=lambda obj: msgpack.packb(obj, default=_pack_hook),
    unpackb=lambda data: msgpack.unpackb(data, object_hook=_unpack_hook),
)


def start_openpi_style_server(infer: Callable[[dict], dict], codec: Any = reference_codec,
                              metadata: dict | None = None) -> tuple[int, Callable[[], None]]:
    """Serve ``infer`` on 127.0.0.1 (free port) in a daemon thread; returns (port, stop)."""
    ready, state = threading.Event(), {}

    async def handler(ws) -> None:
        await ws.send(codec.packb(metadata or {}))
        while True:
            try:
                obs = codec.unpackb(await ws.recv())
                action = infer(obs)
                action["server_timing"] = {"infer_ms": 0.0}
                await ws.send(codec.packb(action))
            except websockets.ConnectionClosed:
                break
            except Exception:
                await ws.send(traceback.format_exc())
                await ws.close(code=CloseCode.INTERNAL_ERROR, reason="Internal server error.")
                raise

    def health(connection, request):
        return connection.respond(http.HTTPStatus.OK, "OK\n") if request.path == "/healthz" else None

    async def main() -> None:
        state["loop"], state["stop"] = asyncio.get_running_loop(), asyncio.Event()
        async with serve(handler, "127.0.0.1", 0, compression=None, max_size=None, process_request=health) as server:
            state["port"] = server.sockets[0].getsockname()[1]
            ready.set()
            await state["stop"].wait()

    thread = threading.Thread(target=lambda: asyncio.run(main()), daemon=True)
    thread.start()
    assert ready.wait(10), "openpi-style server did not start"

    def stop() -> None:
        state["loop"].call_soon_threadsafe(state["stop"].set)
        thread.join(10)

    return state["port"], stop


class ReferenceOpenpiClient:
    """Behaves like openpi's ``WebsocketClientPolicy``: no reset message, a text frame means a server error."""

    def __init__(self, uri: str, codec: Any = reference_codec) -> None:
        from websockets.sync.client import connect

        self._codec = codec
        self._ws = connect(uri, compression=None, max_size=None, proxy=None, legacy=True)
        self.metadata = codec.unpackb(self._ws.recv(timeout=10))

    def infer(self, obs: dict) -> dict:
        self._ws.send(self._codec.packb(obs))
        response = self._ws.recv(timeout=10)
        if isinstance(response, str):
            raise RuntimeError(f"Error in inference server:\n{response}")
        return self._codec.unpackb(response)

    def close(self) -> None:
        self._ws.close()
