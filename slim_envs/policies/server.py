"""Serve any Policy over websocket, in openpi's protocol, so openpi's client and ours can both use it.

Per connection: metadata first (binary msgpack map), then request/reply until the client leaves. A request
is either an observation dict (reply ``{"actions": (H, 7) float32, "server_timing": {"infer_ms": ...}}``,
as openpi's server answers) or our reset message ``{"__reset__": True, "instruction": str, "seed": int}``
(seed optional; reply ``{"__reset__": True}``; the seed is passed on when the policy's ``reset`` takes
one). On any exception the traceback goes to the client as a text frame and the connection closes with
1011, as openpi does; the server itself keeps serving. ``GET /healthz`` answers 200 over plain HTTP.

Metadata: ``{"policy": policy.metadata(), "uses_privileged": bool, "supports_reset": True,
"slim_protocol": 1, **extra}``. Clients that never send a reset (openpi's) still get episodes: the policy is
reset at the first observation of a connection and whenever the observation's instruction changes.

Connections are served one at a time (a GPU model is one resource and a policy has per-episode state);
others wait, before their metadata, until it is their turn. Every policy call runs on one dedicated
thread: the event loop stays free for health checks, keepalive and shutdown, and policies that care about
their thread (GL contexts, CUDA streams) always see the same one.
"""
from __future__ import annotations

import argparse
import asyncio
import concurrent.futures
import http
import inspect
import ipaddress
import logging
import queue
import signal
import sys
import threading
import time
import traceback
from typing import Any, Awaitable, Callable

from websockets.asyncio.server import Request, Response, ServerConnection, serve
from websockets.exceptions import ConnectionClosed
from websockets.protocol import State
from websockets.frames import CloseCode

from slim_envs.policies import msgpack_numpy
from slim_envs.policies.base import Policy, validate_chunk
from slim_envs.policies.remote import RESET_KEY

logger = logging.getLogger(__name__)

PROTOCOL_VERSION = 1
PolicySource = Policy | Callable[[], Policy]


class _ClientGone(Exception):
    """The client's connection closed while we were waiting on something for it."""


class _PolicyThread:
    """One daemon thread that runs every policy call, in submission order."""

    def __init__(self) -> None:
        self._jobs: queue.SimpleQueue = queue.SimpleQueue()
        self._thread = threading.Thread(target=self._loop, name="slim-policy-worker", daemon=True)
        self._thread.start()

    def _loop(self) -> None:
        while (job := self._jobs.get()) is not None:
            future, fn, args = job
            if future.set_running_or_notify_cancel():
                try:
                    future.set_result(fn(*args))
                except BaseException as exc:  # delivered to the awaiting handler, which reports it
                    future.set_exception(exc)

    def submit(self, fn: Callable[..., Any], *args: Any) -> concurrent.futures.Future:
        future: concurrent.futures.Future = concurrent.futures.Future()
        self._jobs.put((future, fn, args))
        return future

    def stop(self, timeout_s: float) -> None:
        """Finish queued jobs (e.g. policy.close) unless one is stuck for longer than ``timeout_s``."""
        self._jobs.put(None)
        self._thread.join(timeout_s)


class _Session:
    """One connection's episode bookkeeping; runs on the policy thread."""

    def __init__(self, policy: Policy) -> None:
        self.policy = policy
        self.client_resets = False  # once a client sends resets, the server stops inferring episode starts
        self.started = False
        self.last_instruction: Any = None

    def handle(self, frame: bytes | str) -> bytes:
        if isinstance(frame, str):
            raise TypeError("expected a binary msgpack frame, got a text frame")
        request = msgpack_numpy.unpackb(frame)
        if not isinstance(request, dict):
            raise TypeError(f"expected an observation dict, got {type(request).__name__}")
        if request.get(RESET_KEY) is True:
            instruction, seed = str(request.get("instruction", "")), request.get("seed")
            if seed is not None and _accepts_seed(self.policy.reset):
                self.policy.reset(instruction, seed=int(seed))
            else:
                self.policy.reset(instruction)
            self.client_resets = True
            return msgpack_numpy.packb({RESET_KEY: True})
        instruction = request.get("instruction")
        if not self.client_resets and (not self.started or instruction != self.last_instruction):
            self.policy.reset(instruction if isinstance(instruction, str) else "")
        self.started, self.last_instruction = True, instruction
        start = time.perf_counter()
        chunk = validate_chunk(self.policy.act(request))
        infer_ms = 1000.0 * (time.perf_counter() - start)
        return msgpack_numpy.packb({"actions": chunk, "server_timing": {"infer_ms": infer_ms}})


def _accepts_seed(reset: Callable[..., Any]) -> bool:
    try:
        params = inspect.signature(reset).parameters.values()
    except (TypeError, ValueError):
        return False
    return any(p.name == "seed" or p.kind is inspect.Parameter.VAR_KEYWORD for p in params)


async def _unless_closed(ws: ServerConnection, awaitable: Awaitable[Any]) -> Any:
    """Await ``awaitable`` but stop waiting (raise _ClientGone) once ``ws`` closes, so shutdown never hangs."""
    task = asyncio.ensure_future(awaitable)
    closed = asyncio.ensure_future(ws.wait_closed())
    try:
        await asyncio.wait({task, closed}, return_when=asyncio.FIRST_COMPLETED)
    finally:
        closed.cancel()
    if task.done():
        return task.result()
    task.cancel()
    raise _ClientGone


def _log_close_failure(future: concurrent.futures.Future) -> None:
    if future.exception() is not None:
        logger.error("policy.close() failed", exc_info=future.exception())


def _health_check(connection: ServerConnection, request: Request) -> Response | None:
    if request.path == "/healthz":
        return connection.respond(http.HTTPStatus.OK, "OK\n")
    return None  # anything else goes on to the websocket handshake


class PolicyServer:
    """Serves ``policy`` (an instance shared by all connections, or a factory called per connection)."""

    def __init__(self, policy: PolicySource, host: str = "127.0.0.1", port: int = 8000, *,
                 metadata: dict[str, Any] | None = None) -> None:
        # A class is a factory too, although it has an ``act`` attribute.
        is_instance = not isinstance(policy, type) and callable(getattr(policy, "act", None))
        self._shared = policy if is_instance else None
        self._factory = None if self._shared is not None else policy
        if self._shared is None and not callable(policy):
            raise TypeError(f"serve a Policy or a callable returning one, not {type(policy).__name__}")
        self.host, self.port = host, port
        self._extra = dict(metadata or {})

    def _open_policy(self) -> tuple[Policy, bytes]:
        policy = self._shared if self._shared is not None else self._factory()
        has_metadata = callable(getattr(policy, "metadata", None))
        described = policy.metadata() if has_metadata else {"name": type(policy).__name__}
        metadata = {**self._extra, "policy": described,
                    "uses_privileged": bool(getattr(policy, "uses_privileged", False)),
                    "supports_reset": True, "slim_protocol": PROTOCOL_VERSION}
        return policy, msgpack_numpy.packb(metadata)

    async def _handle(self, ws: ServerConnection) -> None:
        try:
            await _unless_closed(ws, self._turn.acquire())
        except _ClientGone:
            return
        if ws.state is not State.OPEN:
            # The client gave up while it waited (its close and our turn can land in the same loop pass):
            # build no policy for a connection that is gone.
            self._turn.release()
            return
        policy = None
        try:
            logger.info("serving %s", ws.remote_address)
            policy, metadata = await _unless_closed(ws, asyncio.wrap_future(self._worker.submit(self._open_policy)))
            await ws.send(metadata)
            session = _Session(policy)
            while True:
                frame = await ws.recv()
                reply = await _unless_closed(ws, asyncio.wrap_future(self._worker.submit(session.handle, frame)))
                await ws.send(reply)
        except (ConnectionClosed, _ClientGone):
            logger.info("client %s left", ws.remote_address)
        except Exception:
            logger.exception("policy failed; sending the traceback to %s", ws.remote_address)
            try:
                await ws.send(traceback.format_exc())
                await ws.close(CloseCode.INTERNAL_ERROR, "policy server error; traceback in the previous frame")
            except ConnectionClosed:
                pass
        finally:
            self._turn.release()
            if policy is not None and self._factory is not None and callable(getattr(policy, "close", None)):
                # On the policy thread, after anything still running there; failures are logged, not raised.
                self._worker.submit(policy.close).add_done_callback(_log_close_failure)

    async def run(self, stop: asyncio.Event, on_ready: Callable[[int], None] | None = None,
                  grace_s: float = 10.0) -> None:
        """Serve until ``stop`` is set; ``on_ready(port)`` once listening (the real port when port=0)."""
        self._turn = asyncio.Lock()
        self._worker = _PolicyThread()
        server = await serve(self._handle, self.host, self.port, compression=None, max_size=None,
                             process_request=_health_check)
        try:
            self.port = server.sockets[0].getsockname()[1]
            if on_ready is not None:
                on_ready(self.port)
            await stop.wait()
        finally:
            server.close()  # open connections get 1001 "going away"
            try:
                await asyncio.wait_for(server.wait_closed(), grace_s)
            except asyncio.TimeoutError:
                logger.warning("connections still open after %.0f s; stopping anyway", grace_s)
            self._worker.stop(grace_s)


def serve_policy(policy: PolicySource, host: str = "127.0.0.1", port: int = 8000, *,
                 metadata: dict[str, Any] | None = None, on_ready: Callable[[int], None] | None = None) -> None:
    """Serve in the foreground until SIGINT/SIGTERM, then close connections and return."""
    if not _is_loopback(host):
        logger.warning("binding %s: anyone who can reach it can drive this policy (the protocol has no auth)", host)
    server = PolicyServer(policy, host, port, metadata=metadata)

    async def main() -> None:
        stop = asyncio.Event()
        if threading.current_thread() is threading.main_thread():
            loop = asyncio.get_running_loop()
            for sig in (signal.SIGINT, signal.SIGTERM):
                loop.add_signal_handler(sig, stop.set)
        await server.run(stop, on_ready)

    asyncio.run(main())


def start_server_in_thread(policy: PolicySource, host: str = "127.0.0.1", port: int = 0, *,
                           metadata: dict[str, Any] | None = None,
                           startup_timeout_s: float = 10.0) -> tuple[int, Callable[[], None]]:
    """Serve in a daemon thread (for tests and notebooks). Returns (port, stop); stop() is idempotent."""
    server = PolicyServer(policy, host, port, metadata=metadata)
    ready = threading.Event()
    state: dict[str, Any] = {}

    async def main() -> None:
        state["loop"], state["stop"] = asyncio.get_running_loop(), asyncio.Event()
        await server.run(state["stop"], on_ready=lambda _port: ready.set())

    def target() -> None:
        try:
            asyncio.run(main())
        except BaseException as exc:  # e.g. address in use: hand it to the caller waiting below
            state["error"] = exc
            ready.set()

    thread = threading.Thread(target=target, name=f"slim-policy-server-{port}", daemon=True)
    thread.start()
    if not ready.wait(startup_timeout_s):
        raise RuntimeError(f"policy server did not start within {startup_timeout_s:g} s")
    if "error" in state:
        raise state["error"]

    def stop() -> None:
        if thread.is_alive():
            state["loop"].call_soon_threadsafe(state["stop"].set)
            thread.join(startup_timeout_s)

    return server.port, stop


def _is_loopback(host: str) -> bool:
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return host == "localhost"


# ----------------------------------------------------------------------------- CLI: slim-envs serve-policy

def _add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("spec", help="policy spec, as for `slim-envs eval --policy` (expert, random, slim:CKPT, ...)")
    parser.add_argument("--port", type=int, default=8000, help="TCP port (0 picks a free one; default 8000)")
    parser.add_argument("--host", default="127.0.0.1",
                        help="address to bind (default 127.0.0.1; other addresses expose an unauthenticated policy)")


def _serve_command(args: argparse.Namespace) -> int:
    from slim_envs.policies.spec import PolicySpecError, load_policy  # here: specs pull in optional families

    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    try:
        policy = load_policy(args.spec)
    except PolicySpecError as exc:
        print(f"slim-envs serve-policy: {exc}", file=sys.stderr)
        return 2
    try:
        # This line is the CLI's output (scripts and tests read the port from it), not a log record.
        serve_policy(policy, args.host, args.port, on_ready=lambda port: print(
            f"serving {args.spec} at ws://{args.host}:{port} (health check: http://{args.host}:{port}/healthz)",
            flush=True))
    finally:
        if callable(getattr(policy, "close", None)):
            policy.close()
    return 0


def add_serve_policy_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``serve-policy`` on an argparse subparsers object; dispatch with ``args.func(args)``."""
    parser = subparsers.add_parser("serve-policy", help="serve a policy over websocket (openpi protocol)",
                                   description=__doc__.split("\n\n")[0])
    _add_arguments(parser)
    parser.set_defaults(func=_serve_command)
    return parser


def serve_main(argv: list[str] | None = None) -> int:
    """Standalone entry: ``serve_main(["random", "--port", "8000"])``."""
    parser = argparse.ArgumentParser(prog="slim-envs serve-policy", description=__doc__.split("\n\n")[0])
    _add_arguments(parser)
    return _serve_command(parser.parse_args(argv))
