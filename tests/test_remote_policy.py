"""The websocket policy protocol: codec, our client and server, failures, and interop with openpi's side.

All sockets are on 127.0.0.1. openpi's own package (openpi-client) is used when it is importable; it is
not a test dependency because openpi-client 0.1.2 requires numpy<2 (this project pins numpy 2.4.6).
Without it, the openpi side is played by tests/helpers/openpi_style.py, written from openpi's protocol.
"""
from __future__ import annotations

import argparse
import contextlib
import http.client
import json
import os
import re
import select
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import msgpack
import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:  # `pytest`, unlike `python -m pytest`, does not put the repo root on sys.path
    sys.path.insert(0, str(REPO))

from slim_envs.policies import RandomPolicy, msgpack_numpy
from slim_envs.policies.remote import RemotePolicy, RemotePolicyError, RemotePolicyTimeout
from slim_envs.policies.server import add_serve_policy_parser, start_server_in_thread
from tests.helpers.openpi_style import ReferenceOpenpiClient, reference_codec, start_openpi_style_server
from tests.helpers.policies import CHUNK, CountingFactory, EchoPolicy, HangingPolicy, PrivilegedEchoPolicy

try:
    from openpi_client import msgpack_numpy as openpi_msgpack_numpy
    from openpi_client import websocket_client_policy as openpi_client_policy
except ImportError:
    openpi_msgpack_numpy = openpi_client_policy = None
needs_openpi_client = pytest.mark.skipif(
    openpi_client_policy is None,
    reason="openpi-client is not installed: 0.1.2 (the latest) requires numpy<2, which conflicts with the "
           "pinned numpy==2.4.6; `pip install --no-deps openpi-client` to run this interop test")
OPENPI_CODECS = [pytest.param(reference_codec, id="reference-codec"),
                 pytest.param(openpi_msgpack_numpy, id="openpi-client-codec", marks=needs_openpi_client)]


def make_obs(instruction="put the carrot in the bowl", seed=0):
    rng = np.random.default_rng(seed)
    return {
        "workspace_rgb": rng.integers(0, 256, (224, 224, 3), dtype=np.uint8),
        "wrist_rgb": rng.integers(0, 256, (224, 224, 3), dtype=np.uint8)[::-1],  # a non-contiguous view
        "proprio": rng.standard_normal(17).astype(np.float32),
        "instruction": instruction,
        "privileged": {"carrot_pose": rng.standard_normal(7)},
    }


def assert_bit_exact(expected: np.ndarray, actual: np.ndarray):
    assert actual.dtype == expected.dtype and actual.shape == expected.shape
    assert np.ascontiguousarray(expected).tobytes() == actual.tobytes()


@contextlib.contextmanager
def served(policy, **options):
    port, stop = start_server_in_thread(policy, **options)
    try:
        yield f"ws://127.0.0.1:{port}", port
    finally:
        stop()


@contextlib.contextmanager
def remote(uri, **options):
    client = RemotePolicy(uri, **options)
    try:
        yield client
    finally:
        client.close()


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


# ----------------------------------------------------------------------------- codec

@pytest.mark.parametrize("value", [
    np.arange(224 * 224 * 3, dtype=np.uint8).reshape(224, 224, 3),
    np.array([1 / 3, np.nan, -np.inf, 1e-40, -0.0], dtype=np.float32),
    np.arange(24, dtype=np.int16).reshape(2, 3, 4)[:, ::-1],  # non-contiguous
    np.asfortranarray(np.arange(6, dtype=np.float64).reshape(2, 3)),
    np.array([True, False]),
    np.array(2.5),
    np.array(["asdf", "qw"]),
    np.arange(3, dtype=">i4"),
])
def test_codec_round_trips_arrays_bit_exact(value):
    out = msgpack_numpy.unpackb(msgpack_numpy.packb({"x": value}))["x"]
    assert_bit_exact(value, out)
    out[...] = out  # decoded arrays are writable (policies may write into their inputs)


def test_codec_round_trips_scalars_and_nesting():
    value = {"a": [np.int64(3), np.bool_(True), np.float32(0.1)], "b": {"c": "text", "d": b"raw", "e": None}}
    out = msgpack_numpy.unpackb(msgpack_numpy.packb(value))
    assert type(out["a"][0]) is np.int64 and out["a"][0] == 3
    assert type(out["a"][1]) is np.bool_ and out["a"][1]
    assert type(out["a"][2]) is np.float32 and out["a"][2] == np.float32(0.1)
    assert out["b"] == value["b"]


def test_codec_writes_openpis_wire_format():
    raw = msgpack.unpackb(msgpack_numpy.packb({"a": CHUNK, "s": np.int32(7)}))
    assert raw["a"] == {b"__ndarray__": True, b"data": CHUNK.tobytes(), b"dtype": "<f4", b"shape": [2, 7]}
    assert raw["s"] == {b"__npgeneric__": True, b"data": 7, b"dtype": "<i4"}


def test_codec_reads_openpis_wire_format():
    image = np.arange(12, dtype=np.uint8).reshape(2, 2, 3)
    out = msgpack_numpy.unpackb(reference_codec.packb({"img": image, "n": np.float32(1.5)}))
    assert_bit_exact(image, out["img"])
    assert type(out["n"]) is np.float32 and out["n"] == 1.5


def test_codec_never_needs_pickle():
    with pytest.raises(TypeError, match="object.*without pickle"):
        msgpack_numpy.packb(np.array([{"a": 1}], dtype=object))
    forged = msgpack.packb({b"__ndarray__": True, b"data": b"\0" * 8, b"dtype": "|O", b"shape": [1]})
    with pytest.raises(TypeError, match="object.*without pickle"):
        msgpack_numpy.unpackb(forged)
    short = msgpack.packb({b"__ndarray__": True, b"data": b"\0" * 7, b"dtype": "<f4", b"shape": [2]})
    with pytest.raises(ValueError, match="needs 8 bytes, got 7"):
        msgpack_numpy.unpackb(short)
    with pytest.raises(TypeError, match="cannot pack set"):
        msgpack_numpy.packb({"x": {1, 2}})


# ----------------------------------------------------------------------------- our client + our server

def test_round_trip_arrays_instruction_and_metadata():
    policy = EchoPolicy()
    obs = make_obs()
    with served(policy, metadata={"action_horizon": 2}) as (uri, _), remote(uri) as client:
        assert client._ws is None  # lazy: nothing happens before first use
        client.reset("put the carrot in the bowl")
        chunk = client.act(obs)
        meta = client.metadata()
    assert_bit_exact(CHUNK, chunk)
    seen = policy.observations[0]
    assert set(seen) == {"workspace_rgb", "wrist_rgb", "proprio", "instruction"}  # privileged dropped
    for key in ("workspace_rgb", "wrist_rgb", "proprio"):
        assert_bit_exact(obs[key], seen[key])
    assert seen["instruction"] == "put the carrot in the bowl"
    assert policy.resets == ["put the carrot in the bowl"]  # the explicit reset, no implicit second one
    assert meta["uses_privileged"] is False and meta["uri"] == uri
    assert meta["server"]["policy"]["name"] == "echo"
    assert meta["server"]["action_horizon"] == 2 and meta["server"]["supports_reset"] is True
    json.dumps(meta)  # results.json records it


def test_episode_seed_reaches_a_served_random_policy():
    local = RandomPolicy(seed=2)
    local.reset("x", seed=77)
    expected = local.act({})
    with served(RandomPolicy(seed=2)) as (uri, _), remote(uri) as client:
        client.reset("x", seed=5)
        client.act(make_obs())  # an unrelated episode first: must not shift the next one
        client.reset("x", seed=77)
        assert_bit_exact(expected, client.act(make_obs()))


def test_privileged_state_is_sent_only_to_policies_that_declare_it():
    policy = PrivilegedEchoPolicy()
    obs = make_obs()
    with served(policy) as (uri, _), remote(uri) as client:
        assert client.uses_privileged is True
        client.reset("x")
        client.act(obs)
    assert_bit_exact(obs["privileged"]["carrot_pose"], policy.observations[0]["privileged"]["carrot_pose"])


def test_instruction_from_reset_is_sent_when_the_observation_lacks_one():
    policy = EchoPolicy()
    obs = make_obs()
    del obs["instruction"]
    with served(policy) as (uri, _), remote(uri) as client:
        client.reset("wipe the board")
        client.act(obs)
    assert policy.observations[0]["instruction"] == "wipe the board"


def test_server_traceback_reaches_the_client_and_the_next_episode_reconnects():
    policy = EchoPolicy()
    with served(policy) as (uri, _), remote(uri) as client:
        client.reset("explode")
        with pytest.raises(RemotePolicyError) as info:
            client.act(make_obs("explode"))
        assert "Traceback (most recent call last)" in str(info.value)
        assert "ValueError: boom: the policy exploded on purpose" in str(info.value)
        with pytest.raises(RemotePolicyError, match="lost earlier in this episode.*call reset"):
            client.act(make_obs())
        client.reset("carrot")
        assert_bit_exact(CHUNK, client.act(make_obs("carrot")))


def test_a_factory_that_fails_is_reported_before_the_episode():
    def broken_factory():
        raise RuntimeError("checkpoint not found: runs/missing.safetensors")

    with served(broken_factory) as (uri, _), remote(uri) as client:
        with pytest.raises(RemotePolicyError, match="(?s)setting up the policy.*checkpoint not found"):
            client.reset("x")


def test_server_validates_chunks_and_names_the_problem():
    with served(EchoPolicy()) as (uri, _), remote(uri) as client:
        client.reset("nan")
        with pytest.raises(RemotePolicyError, match="non-finite value nan at chunk step 0"):
            client.act(make_obs("nan"))


def test_client_times_out_on_a_hanging_policy():
    policy = HangingPolicy()
    with served(policy) as (uri, _), remote(uri, timeout_s=0.5) as client:
        client.reset("x")
        start = time.monotonic()
        with pytest.raises(RemotePolicyTimeout, match="did not reply within 0.5 s"):
            client.act(make_obs())
        elapsed = time.monotonic() - start
        assert 0.45 <= elapsed < 2.0
        policy.release.set()
        client.reset("x")  # the server is usable again once the stuck call returns
        assert_bit_exact(CHUNK, client.act(make_obs()))
    assert issubclass(RemotePolicyTimeout, TimeoutError)


def test_connect_retries_are_bounded():
    client = RemotePolicy(f"ws://127.0.0.1:{free_port()}", connect_timeout_s=0.5, retry_delay_s=0.1)
    start = time.monotonic()
    with pytest.raises(RemotePolicyError, match=r"could not connect .* within 0.5 s \(\d+ attempts\)"):
        client.reset("x")
    assert time.monotonic() - start < 2.0


def test_connections_are_served_one_at_a_time_each_with_its_own_policy():
    factory = CountingFactory()
    with served(factory) as (uri, _):
        first, second = RemotePolicy(uri), RemotePolicy(uri, timeout_s=0.3)
        first.reset("a")
        with pytest.raises(RemotePolicyTimeout, match="another one connected"):
            second.reset("b")  # waits for its turn, which does not come while `first` is connected
        first.close()
        second.reset("b")
        second.act(make_obs("b"))
        assert [p.metadata()["name"] for p in factory.built] == ["echo-0", "echo-1"]
        assert factory.built[1].resets == ["b"] and factory.built[0].observations == []
        second.close()
        deadline = time.monotonic() + 5
        while any(p.closed != 1 for p in factory.built) and time.monotonic() < deadline:
            time.sleep(0.02)
    assert [p.closed for p in factory.built] == [1, 1]  # each per-connection policy closed once


def test_healthz_answers_200_over_plain_http():
    with served(EchoPolicy()) as (_, port):
        conn = http.client.HTTPConnection("127.0.0.1", port, timeout=5)
        conn.request("GET", "/healthz")
        response = conn.getresponse()
        assert (response.status, response.read()) == (200, b"OK\n")
        conn.close()


# ----------------------------------------------------------------------------- server in another process

@contextlib.contextmanager
def server_process(spec="tests.helpers.policies:make_echo", port=0):
    code = f"from slim_envs.policies.server import serve_main; serve_main([{spec!r}, '--port', '{port}'])"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [str(REPO), os.environ.get("PYTHONPATH")]))}
    proc = subprocess.Popen([sys.executable, "-c", code], cwd=REPO, env=env, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        ready, _, _ = select.select([proc.stdout], [], [], 30)
        line = proc.stdout.readline() if ready else ""
        match = re.search(r"at ws://127\.0\.0\.1:(\d+) ", line)
        if match is None:
            proc.kill()
            pytest.fail(f"server did not start: {line!r} {proc.stderr.read()}")
        yield proc, f"ws://127.0.0.1:{match.group(1)}"
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.wait(10)
        proc.stdout.close()
        proc.stderr.close()


def test_server_killed_mid_run_gives_a_clear_error_quickly():
    with server_process() as (proc, uri), remote(uri, connect_timeout_s=0.5) as client:
        client.reset("x")
        assert_bit_exact(CHUNK, client.act(make_obs()))
        proc.kill()
        proc.wait(10)
        start = time.monotonic()
        with pytest.raises(RemotePolicyError, match="closed mid-episode .*did the server stop or crash"):
            client.act(make_obs())
        assert time.monotonic() - start < 2.0
        with pytest.raises(RemotePolicyError, match="could not connect"):
            client.reset("next episode")


def test_sigterm_shuts_the_server_down_gracefully():
    with server_process() as (proc, uri), remote(uri) as client:
        client.reset("x")
        client.act(make_obs())
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(10) == 0
        with pytest.raises(RemotePolicyError, match=r"1001 \(going away\)"):  # sent by the closing server
            client.act(make_obs())


def test_a_server_restarted_between_episodes_is_reconnected_at_reset():
    with server_process() as (proc, uri), remote(uri) as client:
        client.reset("episode 1")
        client.act(make_obs())
        proc.kill()
        proc.wait(10)
        with server_process(port=int(uri.rsplit(":", 1)[1])):  # the same address again
            time.sleep(0.2)  # let the client notice the dead connection, as it would between episodes
            client.reset("episode 2")
            assert_bit_exact(CHUNK, client.act(make_obs("episode 2")))


def test_serve_policy_parser_hooks_into_a_cli():
    parser = argparse.ArgumentParser(prog="slim-envs")
    add_serve_policy_parser(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["serve-policy", "random", "--port", "8123"])
    assert (args.spec, args.port, args.host) == ("random", 8123, "127.0.0.1")
    assert callable(args.func)


# ----------------------------------------------------------------------------- interop with openpi's side

@pytest.mark.parametrize("codec", OPENPI_CODECS)
def test_our_client_scores_an_openpi_style_server(codec):
    seen = []

    def infer(obs):
        seen.append(obs)  # an openpi server has no reset: a reset message here would be a protocol bug
        if obs.get("instruction") == "explode":
            raise ValueError("openpi-side failure")
        return {"actions": CHUNK.astype(np.float64)}

    port, stop = start_openpi_style_server(infer, codec, metadata={"model": "pi0-test", "action_horizon": 2})
    obs = make_obs()
    try:
        with remote(f"ws://127.0.0.1:{port}") as client:
            client.reset("put the carrot in the bowl")
            chunk = client.act(obs)
            assert client.metadata()["server"] == {"model": "pi0-test", "action_horizon": 2}
            assert client.uses_privileged is False
            with pytest.raises(RemotePolicyError, match="ValueError: openpi-side failure"):
                client.act(make_obs("explode"))
    finally:
        stop()
    assert_bit_exact(CHUNK, chunk)
    assert len(seen) == 2 and "privileged" not in seen[0] and "__reset__" not in seen[0]
    assert seen[0]["instruction"] == "put the carrot in the bowl"
    for key in ("workspace_rgb", "wrist_rgb", "proprio"):
        assert_bit_exact(obs[key], seen[0][key])


class _OpenpiClient:
    """openpi's real WebsocketClientPolicy behind the same small interface as ReferenceOpenpiClient."""

    def __init__(self, uri):
        host, port = uri.removeprefix("ws://").split(":")
        self._client = openpi_client_policy.WebsocketClientPolicy(host=host, port=int(port))
        self.metadata = self._client.get_server_metadata()

    def infer(self, obs):
        return self._client.infer(obs)

    def close(self):
        self._client._ws.close()


@pytest.mark.filterwarnings("ignore::DeprecationWarning")  # openpi's client calls connect() the legacy way
@pytest.mark.parametrize("client_class", [
    pytest.param(ReferenceOpenpiClient, id="reference-client"),
    pytest.param(_OpenpiClient, id="openpi-client", marks=needs_openpi_client),
])
def test_an_openpi_client_drives_our_server(client_class):
    policy = EchoPolicy()
    obs = make_obs("stack the plates")
    with served(policy) as (uri, _):
        client = client_class(uri)
        try:
            assert client.metadata["policy"]["name"] == "echo" and client.metadata["supports_reset"] is True
            result = client.infer(obs)
            client.infer(obs)
            client.infer(make_obs("wipe the board"))
            with pytest.raises(RuntimeError, match="ValueError: boom"):
                client.infer(make_obs("explode"))
        finally:
            client.close()
    assert_bit_exact(CHUNK, result["actions"])
    assert result["server_timing"]["infer_ms"] >= 0.0
    for key in ("workspace_rgb", "wrist_rgb", "proprio"):
        assert_bit_exact(obs[key], policy.observations[0][key])
    # No reset messages from openpi: the server starts an episode at connect and on a new instruction.
    assert policy.resets == ["stack the plates", "wipe the board", "explode"]
