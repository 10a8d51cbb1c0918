"""Client side of the websocket policy protocol: score a policy that runs in another process or machine.

Wire protocol (openpi's, so this client also scores an openpi ``WebsocketPolicyServer``):

1. The client opens a websocket; the server first sends its metadata, a msgpack map (binary frame).
2. Per step the client sends the observation dict and the server answers ``{"actions": (H, 7) array, ...}``,
   both msgpack with numpy arrays as in ``slim_envs.policies.msgpack_numpy``; extra reply keys (openpi adds
   ``server_timing``) are ignored.
3. If the policy raises, the server sends the traceback as a text frame and closes with code 1011.

Reset: openpi has no reset message. ``reset`` keeps the instruction client-side (it is sent inside every
observation) and sends ``{"__reset__": True, "instruction": ..., "seed": ...}`` (seed only when given) only
to servers whose metadata says ``"supports_reset": True`` (ours does), which acknowledge with
``{"__reset__": True}``. An openpi server
never sees a message it would not understand. Our server also resets its policy by itself for clients that
never send a reset (see server.py).

Privileged state: ``observation["privileged"]`` is sent only when the server's metadata says
``"uses_privileged": True``; openpi servers do not say so and never receive it.

Failure handling: every failure (server traceback, timeout, connection lost, a reply that breaks the
protocol such as a bad reset acknowledgement) closes the connection, because
a late reply would otherwise be read as the answer to the next request; later ``act`` calls raise until
``reset`` opens a fresh connection for the next episode. Keepalive pings are off: an openpi server blocks
its event loop during inference and would miss them; ``timeout_s`` bounds every wait instead.
"""
from __future__ import annotations

import time
from typing import Any, Mapping

import numpy as np
from websockets.exceptions import ConnectionClosed, InvalidHandshake, InvalidURI
from websockets.frames import CloseCode
from websockets.protocol import State
from websockets.sync.client import ClientConnection, connect

from slim_envs.policies import msgpack_numpy
from slim_envs.policies.base import Policy, PolicyError, validate_chunk

RESET_KEY = "__reset__"
# The largest message either side accepts (websockets closes with 1009 above it): 16 MiB, ~50 times an
# observation with two 224 px views (2 x 150 KB) and room for 4 views of 1024 px; a peer cannot make
# the other side buffer an unbounded frame.
MAX_MESSAGE_BYTES = 16 * 2**20


class RemotePolicyError(PolicyError):
    """The remote policy failed: the server raised, the connection was lost, or the reply was unusable."""


class RemotePolicyTimeout(RemotePolicyError, TimeoutError):
    """The server did not answer within ``timeout_s``."""


def _jsonable(value: Any) -> Any:
    """Server metadata as JSON-safe data (results record it; an openpi server may send arrays or bytes)."""
    if isinstance(value, dict):
        return {(k.decode() if isinstance(k, bytes) else str(k)): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, (np.ndarray, np.generic)):
        return value.tolist()
    if isinstance(value, bytes):
        return value.decode("utf-8", errors="replace")
    return value


class RemotePolicy(Policy):
    """A policy served at ``uri`` (``ws://host:port``). Connects on first use, not on construction."""

    def __init__(self, uri: str, timeout_s: float = 30.0, connect_timeout_s: float = 10.0,
                 retry_delay_s: float = 0.2) -> None:
        if not uri.startswith(("ws://", "wss://")):
            raise ValueError(f"remote policy address must start with ws:// or wss://, got {uri!r}")
        self.uri = uri
        self.timeout_s = float(timeout_s)
        self.connect_timeout_s = float(connect_timeout_s)
        self.retry_delay_s = float(retry_delay_s)
        self._ws: ClientConnection | None = None
        self._server_metadata: dict[str, Any] | None = None
        self._broken: str | None = None  # why the connection was dropped mid-episode, if it was
        self._instruction: str | None = None

    # ----------------------------------------------------------------- Policy interface

    @property
    def uses_privileged(self) -> bool:  # type: ignore[override]  # known only once the server has said
        return bool(self.server_metadata.get("uses_privileged", False))

    @property
    def server_metadata(self) -> dict[str, Any]:
        """What the server sent on its latest connect (connects if it never has)."""
        if self._server_metadata is None:
            self._ensure_connected()
        assert self._server_metadata is not None
        return self._server_metadata

    def metadata(self) -> dict[str, Any]:
        return {"name": "remote", "uri": self.uri, "uses_privileged": self.uses_privileged,
                "server": _jsonable(self.server_metadata)}

    def reset(self, instruction: str, seed: int | None = None) -> None:
        """Start an episode. ``seed`` (the episode's policy seed) reaches the served policy's
        ``reset(instruction, seed=...)`` when both our server and that policy accept one."""
        self._instruction = instruction
        # A connection lost in the previous episode, or since (server restarted between episodes), is
        # replaced by a fresh one: an episode boundary is the one safe place to reconnect.
        if self._broken is not None or (self._ws is not None and self._ws.state is not State.OPEN):
            self._drop()
            self._broken = None
        self._ensure_connected()
        if self.server_metadata.get("supports_reset") is True:
            message = {RESET_KEY: True, "instruction": instruction}
            if seed is not None:
                message["seed"] = int(seed)
            reply = self._request(message)
            if not (isinstance(reply, dict) and reply.get(RESET_KEY) is True):
                # Out of step with the server (a late reply, another protocol): this connection is unusable.
                self._fail("bad reset acknowledgement")
                raise RemotePolicyError(f"policy server at {self.uri} did not acknowledge reset; got {reply!r:.200}")

    def act(self, observation: Mapping[str, Any]) -> np.ndarray:
        if self._broken is not None:
            raise RemotePolicyError(f"the connection to {self.uri} was lost earlier in this episode "
                                    f"({self._broken}); call reset() to start a new one")
        send_privileged = self.uses_privileged
        request = {k: v for k, v in observation.items() if k != "privileged" or send_privileged}
        if "instruction" not in request and self._instruction is not None:
            request["instruction"] = self._instruction
        reply = self._request(request)
        if not isinstance(reply, dict) or "actions" not in reply:
            self._fail("reply without actions")
            keys = sorted(map(str, reply)) if isinstance(reply, dict) else type(reply).__name__
            raise RemotePolicyError(f"policy server at {self.uri} replied without 'actions' (got {keys})")
        try:
            return validate_chunk(reply["actions"])
        except PolicyError as exc:
            raise RemotePolicyError(f"policy server at {self.uri}: {exc}") from exc

    def close(self) -> None:
        self._drop()

    def __enter__(self) -> "RemotePolicy":
        return self

    def __exit__(self, *exc_info: Any) -> None:
        self.close()

    # ----------------------------------------------------------------- connection

    def _ensure_connected(self) -> None:
        if self._ws is not None:
            return
        ws = self._open_with_retries()
        try:
            frame = ws.recv(timeout=self.timeout_s)
        except TimeoutError:
            ws.close()
            raise RemotePolicyTimeout(f"policy server at {self.uri} sent no metadata within {self.timeout_s:g} s "
                                      f"(it serves one client at a time; is another one connected?)") from None
        except ConnectionClosed as exc:
            if _too_big(exc):
                raise RemotePolicyError(f"policy server at {self.uri} sent metadata, but {_describe_close(exc)}") from None
            raise RemotePolicyError(f"policy server at {self.uri} closed the connection before sending metadata "
                                    f"({_describe_close(exc)})") from None
        if isinstance(frame, str):
            ws.close()
            raise RemotePolicyError(f"policy server at {self.uri} failed while setting up the policy:\n{frame}")
        metadata = self._unpack(frame, ws)
        if not isinstance(metadata, dict):
            ws.close()
            raise RemotePolicyError(f"policy server at {self.uri} sent {type(metadata).__name__} as metadata, "
                                    f"not a map")
        self._ws, self._server_metadata = ws, metadata

    def _open_with_retries(self) -> ClientConnection:
        """Open the websocket, retrying refused/unreachable connects until ``connect_timeout_s`` has passed."""
        deadline = time.monotonic() + self.connect_timeout_s
        delay, attempts = self.retry_delay_s, 0
        while True:
            attempts += 1
            try:
                # proxy=None: a policy server is never reached through the user's HTTP proxy settings.
                return connect(self.uri, legacy=True, compression=None, max_size=MAX_MESSAGE_BYTES, proxy=None,
                               open_timeout=max(deadline - time.monotonic(), 0.1), ping_interval=None,
                               close_timeout=1.0)
            except (InvalidURI, InvalidHandshake) as exc:  # reached something that is not our server: no retry
                raise RemotePolicyError(f"could not open a websocket to {self.uri}: {exc}") from exc
            except OSError as exc:  # refused, unreachable, handshake timeout (TimeoutError is an OSError)
                if time.monotonic() + delay >= deadline:
                    raise RemotePolicyError(f"could not connect to policy server at {self.uri} within "
                                            f"{self.connect_timeout_s:g} s ({attempts} attempts): {exc}") from exc
                time.sleep(delay)
                delay = min(2 * delay, 2.0)

    def _request(self, message: dict[str, Any]) -> Any:
        self._ensure_connected()
        assert self._ws is not None
        data = msgpack_numpy.packb(message)  # a TypeError here is the caller's data: the connection stays usable
        try:
            self._ws.send(data)
            frame = self._ws.recv(timeout=self.timeout_s)
        except TimeoutError:
            self._fail(f"no reply within {self.timeout_s:g} s")
            raise RemotePolicyTimeout(f"policy server at {self.uri} did not reply within {self.timeout_s:g} s "
                                      "(it serves one client at a time; is another one connected?)") from None
        except ConnectionClosed as exc:
            reason = _describe_close(exc)
            self._fail(reason)
            if _too_big(exc):
                raise RemotePolicyError(f"policy server at {self.uri} replied, but {reason}") from None
            raise RemotePolicyError(f"the connection to policy server {self.uri} closed mid-episode ({reason}); "
                                    f"did the server stop or crash?") from None
        if isinstance(frame, str):  # the protocol's error channel: the server's traceback
            self._fail("the server raised")
            raise RemotePolicyError(f"policy server at {self.uri} raised an error:\n{frame}")
        return self._unpack(frame, self._ws)

    def _unpack(self, frame: bytes, ws: ClientConnection) -> Any:
        try:
            return msgpack_numpy.unpackb(frame)
        except Exception as exc:
            if ws is self._ws:
                self._fail("unreadable reply")
            else:
                ws.close()
            raise RemotePolicyError(f"policy server at {self.uri} sent an unreadable message: {exc}") from exc

    def _fail(self, reason: str) -> None:
        self._drop()
        self._broken = reason

    def _drop(self) -> None:
        ws, self._ws = self._ws, None  # the metadata stays: it describes the policy, not the connection
        if ws is not None:
            ws.close()


def _too_big(exc: ConnectionClosed) -> bool:
    """Whether this side closed the connection because the peer's message was over MAX_MESSAGE_BYTES."""
    return exc.sent is not None and exc.sent.code == CloseCode.MESSAGE_TOO_BIG


def _describe_close(exc: ConnectionClosed) -> str:
    if _too_big(exc):
        return (f"its message was larger than the {MAX_MESSAGE_BYTES / 2**20:g} MiB limit, so this client "
                f"closed the connection (code {int(CloseCode.MESSAGE_TOO_BIG)})")
    if exc.rcvd is None:
        return "no close frame: the server process went away"
    return f"close code {exc.rcvd}"  # e.g. "1001 (going away)"
