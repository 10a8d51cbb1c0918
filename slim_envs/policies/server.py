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

Connections are served one at a time (a GPU model is one resource and a policy has per-episode state),
but a connection takes its turn only with its first request: every client gets the metadata at once
(built from the policy once, then kept), and one that then stays silent for ``idle_timeout_s`` (default
120 s, ``--idle-timeout``) is closed with 1001 without ever holding the turn, so silent clients, however
many, cost a real one nothing. A client that goes silent while holding the turn is closed after the same
idle timeout so that the next one is served. Messages over
``MAX_MESSAGE_BYTES`` (16 MiB, see remote.py) are refused with close code 1009 on either side. Every policy call runs on one dedicated
thread: the event loop stays free for health checks, keepalive and shutdown, and policies that care about
their thread (GL contexts, CUDA streams) always see the same one.
"""
from __future__ import annotations

import argparse
import asyncio
import concurrent.futures
import http
import ipaddress
import logging
import queue
import signal
import socket
import sys
import threading
import time
import traceback
from typing import Any, Awaitable, Callable

from websockets.asyncio.server import Request, Response, ServerConnection, serve
from websockets.exceptions import ConnectionClosed
from websockets.protocol import State
from websockets.frames import CloseCode

from slim_envs.cli_args import port as port_number
from slim_envs.cli_args import timeout_seconds
from slim_envs.policies import msgpack_numpy
from slim_envs.policies.base import ContractPolicy, Policy, adapt, validate_chunk
from slim_envs.policies.remote import MAX_MESSAGE_BYTES, RESET_KEY

logger = logging.getLogger(__name__)

PROTOCOL_VERSION = 1
# How long a connected client may stay silent before its connection is closed and the next client served.
# Between two requests a client only steps its simulator (a chunk: milliseconds to a few seconds).
IDLE_TIMEOUT_S = 120.0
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

    def __init__(self, policy: ContractPolicy) -> None:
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
            self.policy.reset(instruction, seed=None if seed is None else int(seed))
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
                 metadata: dict[str, Any] | None = None, idle_timeout_s: float | None = IDLE_TIMEOUT_S) -> None:
        self.idle_timeout_s = idle_timeout_s
        # A class is a factory too, although it has an ``act`` attribute.
        is_instance = not isinstance(policy, type) and callable(getattr(policy, "act", None))
        self._shared = policy if is_instance else None
        self._factory = None if self._shared is not None else policy
        if self._shared is None and not callable(policy):
            raise TypeError(f"serve a Policy or a callable returning one, not {type(policy).__name__}")
        self.host, self.port = host, port
        self._extra = dict(metadata or {})
        self._metadata: bytes | None = None

    def _open_policy(self) -> ContractPolicy:
        return adapt(self._shared if self._shared is not None else self._factory(), "served policy")

    def _describe(self) -> tuple[bytes, ContractPolicy | None]:
        """The metadata message, built once from the policy and then kept; with a factory, the first call
        also returns the policy it built, for the connection that asked (None otherwise)."""
        if self._metadata is not None:
            return self._metadata, None
        policy = self._open_policy()
        try:
            metadata = {**self._extra, "policy": policy.metadata(), "uses_privileged": policy.uses_privileged,
                        "supports_reset": True, "slim_protocol": PROTOCOL_VERSION}
        except BaseException:
            if self._factory is not None:
                policy.close()
            raise
        self._metadata = msgpack_numpy.packb(metadata)
        return self._metadata, policy if self._factory is not None else None

    async def _next_frame(self, ws: ServerConnection) -> bytes | str | None:
        """The client's next message, or None once it was silent for the idle timeout (then closed)."""
        try:
            return await asyncio.wait_for(ws.recv(), self.idle_timeout_s)
        except asyncio.TimeoutError:
            logger.info("client %s idle for %g s; closing its connection", ws.remote_address, self.idle_timeout_s)
            await ws.close(CloseCode.GOING_AWAY, f"idle for {self.idle_timeout_s:g} s")
            return None

    async def _handle(self, ws: ServerConnection) -> None:
        policy, has_turn = None, False
        try:
            metadata, policy = await _unless_closed(ws, asyncio.wrap_future(self._worker.submit(self._describe)))
            await ws.send(metadata)
            # Silent until now: it waits for its first message without the turn, so it keeps no one waiting.
            frame = await self._next_frame(ws)
            if frame is None:
                return
            await _unless_closed(ws, self._turn.acquire())
            has_turn = True
            if ws.state is not State.OPEN:
                # The client gave up while it waited (its close and our turn can land in the same loop pass):
                # build no policy for a connection that is gone.
                return
            logger.info("serving %s", ws.remote_address)
            if policy is None:
                policy = await _unless_closed(ws, asyncio.wrap_future(self._worker.submit(self._open_policy)))
            session = _Session(policy)
            while frame is not None:
                reply = await _unless_closed(ws, asyncio.wrap_future(self._worker.submit(session.handle, frame)))
                await ws.send(reply)
                # One client at a time: one that went quiet would hold every other client off for ever.
                frame = await self._next_frame(ws)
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
            if has_turn:
                self._turn.release()
            if policy is not None and self._factory is not None:
                # On the policy thread, after anything still running there; failures are logged, not raised.
                self._worker.submit(policy.close).add_done_callback(_log_close_failure)

    async def run(self, stop: asyncio.Event, on_ready: Callable[[int], None] | None = None,
                  grace_s: float = 10.0) -> None:
        """Serve until ``stop`` is set; ``on_ready(port)`` once listening (the real port when port=0)."""
        self._turn = asyncio.Lock()
        self._worker = _PolicyThread()
        server = await serve(self._handle, self.host, self.port, compression=None, max_size=MAX_MESSAGE_BYTES,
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
                 metadata: dict[str, Any] | None = None, on_ready: Callable[[int], None] | None = None,
                 idle_timeout_s: float | None = IDLE_TIMEOUT_S) -> None:
    """Serve in the foreground until SIGINT/SIGTERM, then close connections and return."""
    if not _is_loopback(host):
        logger.warning("binding %s: anyone who can reach it can drive this policy (the protocol has no auth)", host)
    server = PolicyServer(policy, host, port, metadata=metadata, idle_timeout_s=idle_timeout_s)

    async def main() -> None:
        stop = asyncio.Event()
        if threading.current_thread() is threading.main_thread():
            loop = asyncio.get_running_loop()
            for sig in (signal.SIGINT, signal.SIGTERM):
                loop.add_signal_handler(sig, stop.set)
        await server.run(stop, on_ready)

    asyncio.run(main())


def start_server_in_thread(policy: PolicySource, host: str = "127.0.0.1", port: int = 0, *,
                           metadata: dict[str, Any] | None = None, startup_timeout_s: float = 10.0,
                           idle_timeout_s: float | None = IDLE_TIMEOUT_S) -> tuple[int, Callable[[], None]]:
    """Serve in a daemon thread (for tests and notebooks). Returns (port, stop); stop() is idempotent."""
    server = PolicyServer(policy, host, port, metadata=metadata, idle_timeout_s=idle_timeout_s)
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
    parser.add_argument("--port", type=port_number, default=8000, help="TCP port (0 picks a free one; default 8000)")
    parser.add_argument("--idle-timeout", type=timeout_seconds, default=IDLE_TIMEOUT_S,
                        help=f"seconds a connected client may stay silent before it is dropped and the next "
                             f"one served (default {IDLE_TIMEOUT_S:g}; 0: never)")
    parser.add_argument("--host", default="127.0.0.1",
                        help="address to bind (default 127.0.0.1; other addresses expose an unauthenticated policy)")


def _serve_command(args: argparse.Namespace) -> int:
    from slim_envs.policies.spec import PolicySpecError, load_policy  # here: specs pull in optional families

    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    # Before the policy loads (a checkpoint can take a minute): a busy port is then a one-line error at once.
    problem = _port_problem(args.host, args.port)
    if problem:
        print(f"slim-envs serve-policy: error: {problem}", file=sys.stderr)
        return 2
    try:
        policy = adapt(load_policy(args.spec), f"policy spec {args.spec!r}")
    except (PolicySpecError, TypeError) as exc:
        print(f"slim-envs serve-policy: {exc}", file=sys.stderr)
        return 2
    try:
        # This line is the CLI's output (scripts and tests read the port from it), not a log record.
        serve_policy(policy, args.host, args.port, idle_timeout_s=args.idle_timeout or None,
                     on_ready=lambda port: print(f"serving {args.spec} at ws://{args.host}:{port} (health check: "
                                                 f"http://{args.host}:{port}/healthz)", flush=True))
    except OSError as exc:   # the port was taken between the check and the bind
        print(f"slim-envs serve-policy: error: cannot listen on {args.host}:{args.port}: {exc.strerror or exc}",
              file=sys.stderr)
        return 2
    finally:
        policy.close()
    return 0


def _port_problem(host: str, port: int) -> str | None:
    """Why ``host:port`` cannot be listened on (in use, not an address of this machine), or None."""
    if port == 0:
        return None
    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)
    except socket.gaierror as exc:
        return f"cannot resolve --host {host!r}: {exc.strerror}"
    family, _, _, _, address = infos[0]
    with socket.socket(family, socket.SOCK_STREAM) as sock:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)   # as the server binds: TIME_WAIT is no obstacle
        try:
            sock.bind(address)
        except OSError as exc:
            busy = " (another process is listening there; pick another --port)" if exc.errno == 98 else ""
            return f"cannot listen on {host}:{port}: {exc.strerror}{busy}"
    return None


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
