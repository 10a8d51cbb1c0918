"""Policies: the contract (base), builtin baselines, spec parsing, and the websocket client/server.

The websocket modules are not imported here, so ``import slim_envs.policies`` stays light; use
``slim_envs.policies.remote.RemotePolicy`` and ``slim_envs.policies.server.serve_policy`` directly.
"""
from slim_envs.policies.base import Policy, PolicyError, validate_chunk
from slim_envs.policies.builtin import NoopPolicy, RandomPolicy
from slim_envs.policies.spec import PolicySpecError, load_policy, registered_prefixes

__all__ = ["NoopPolicy", "Policy", "PolicyError", "PolicySpecError", "RandomPolicy", "load_policy",
           "registered_prefixes", "validate_chunk"]
