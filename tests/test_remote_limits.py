"""Remote policies: a size cap on every message both ways, an idle timeout that frees the one-at-a-time
server, and a client that drops a connection once the protocol has gone out of step."""
from __future__ import annotations

import time

import numpy as np
import pytest

from slim_envs.policies.remote import MAX_MESSAGE_BYTES, RemotePolicy, RemotePolicyError
from tests.helpers.openpi_style import start_openpi_style_server
from tests.helpers.policies import CHUNK, EchoPolicy
from tests.test_remote_policy import make_obs, remote, served


def test_the_cap_leaves_room_for_an_observation_with_two_views():
    views = 2 * 224 * 224 * 3
    assert MAX_MESSAGE_BYTES > 20 * views   # room for much larger views or more cameras
    with served(EchoPolicy()) as (uri, _), remote(uri) as client:
        client.reset("put the carrot in the bowl")
        np.testing.assert_array_equal(client.act(make_obs()), CHUNK)


def test_the_server_refuses_a_message_over_the_cap_and_keeps_serving():
    with served(EchoPolicy()) as (uri, _):
        with remote(uri) as client:
            client.reset("x")
            huge = dict(make_obs(), blob=np.zeros(MAX_MESSAGE_BYTES + 1, np.uint8))
            with pytest.raises(RemotePolicyError, match="1009"):
                client.act(huge)
            with pytest.raises(RemotePolicyError, match="lost earlier"):   # the connection is marked broken
                client.act(make_obs())
        with remote(uri) as other:   # the server itself goes on
            other.reset("x")
            np.testing.assert_array_equal(other.act(make_obs()), CHUNK)


def test_the_client_refuses_a_message_over_the_cap():
    blob = "x" * (MAX_MESSAGE_BYTES + 1)   # a server whose metadata alone is over the cap
    port, stop = start_openpi_style_server(lambda obs: {"actions": CHUNK}, metadata={"blob": blob})
    try:
        client = RemotePolicy(f"ws://127.0.0.1:{port}", timeout_s=10)
        with pytest.raises(RemotePolicyError, match="sent metadata, but its message was larger than the 16 MiB limit"):
            client.reset("x")
        client.close()
    finally:
        stop()


def test_an_idle_client_is_dropped_so_the_next_one_is_served():
    with served(EchoPolicy(), idle_timeout_s=0.5) as (uri, _):
        with remote(uri) as idle, remote(uri, timeout_s=10) as waiting:
            idle.reset("x")                 # connected, then silent
            start = time.monotonic()
            waiting.reset("y")              # waits for its turn until the idle one is dropped
            assert time.monotonic() - start < 5
            np.testing.assert_array_equal(waiting.act(make_obs("y")), CHUNK)
            with pytest.raises(RemotePolicyError):
                idle.act(make_obs())        # its connection was closed by the server
    with served(EchoPolicy(), idle_timeout_s=0.5) as (uri, _), remote(uri) as client:
        client.reset("x")
        time.sleep(1.0)
        client.reset("x")                   # an episode boundary reconnects
        np.testing.assert_array_equal(client.act(make_obs()), CHUNK)


def test_a_bad_reset_acknowledgement_marks_the_connection_broken():
    # A server that claims our reset message but answers it like an observation: out of step from then on.
    port, stop = start_openpi_style_server(lambda obs: {"actions": CHUNK}, metadata={"supports_reset": True})
    try:
        client = RemotePolicy(f"ws://127.0.0.1:{port}", timeout_s=10)
        with pytest.raises(RemotePolicyError, match="did not acknowledge reset"):
            client.reset("x")
        with pytest.raises(RemotePolicyError, match="lost earlier.*bad reset acknowledgement"):
            client.act(make_obs())
        client.close()
    finally:
        stop()
