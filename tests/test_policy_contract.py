"""The policy contract applied once (base.adapt) and the policy process (isolation.IsolatedPolicy)."""
from __future__ import annotations

import numpy as np
import pytest

from slim_envs.evaluation.episode import PolicyTimeout
from slim_envs.evaluation.isolation import IsolatedPolicy, PolicyProcessDied, PolicyRaised
from slim_envs.policies.base import PolicyMetadataError, adapt, check_metadata


class _Plain:
    def reset(self, instruction):
        self.got = (instruction,)

    def act(self, observation):
        return np.zeros((1, 7), np.float32)


class _Seeded(_Plain):
    def reset(self, instruction, seed=None):
        self.got = (instruction, seed)


class _Kwargs(_Plain):
    def reset(self, instruction, **options):
        self.got = (instruction, options)


def test_the_seed_reaches_only_a_reset_that_declares_it():
    plain, seeded, kwargs = adapt(_Plain()), adapt(_Seeded()), adapt(_Kwargs())
    for p in (plain, seeded, kwargs):
        p.reset("go", seed=7)
    assert plain.inner.got == ("go",) and seeded.inner.got == ("go", 7) and kwargs.inner.got == ("go", {"seed": 7})


def test_missing_optional_parts_get_their_documented_defaults():
    p = adapt(_Plain())
    p.close()   # nothing to release, no AttributeError
    assert p.metadata() == {"name": "_Plain"} and p.uses_privileged is False
    assert adapt(p) is p


def test_an_object_without_act_is_refused_naming_what_is_missing():
    with pytest.raises(TypeError, match=r"has no act\(\); a policy needs reset\(\) and act\(\)"):
        adapt(type("OnlyReset", (), {"reset": lambda self, i: None})())


@pytest.mark.parametrize("meta, words", [
    ([1, 2], "returned list; it must return a dict"),
    ({"x": {"y": [1, float("inf")]}}, "metadata['x']['y'][1] is inf"),
    ({1: "a"}, "the key 1 of type int"),
    ({"arr": np.zeros(2)}, "metadata['arr'] is a ndarray"),
])
def test_metadata_that_results_cannot_hold_is_refused(meta, words):
    with pytest.raises(PolicyMetadataError, match=words.replace("[", r"\[").replace("]", r"\]")):
        check_metadata(meta)


def test_an_isolated_hung_call_kills_its_process():
    policy = IsolatedPolicy("tests.helpers.bad_policies:hangs", timeout_s=0.5)
    policy.reset("x")
    with pytest.raises(PolicyTimeout, match="per-call timeout of 0.5 s; its process was killed"):
        policy.act({"instruction": "x"})
    assert not policy._proc.is_alive()
    with pytest.raises(PolicyProcessDied):
        policy.act({"instruction": "x"})
    policy.close()


def test_an_isolated_policy_returns_the_same_chunks_and_reports_its_errors():
    policy = IsolatedPolicy("tests.helpers.policies:make_echo", timeout_s=10)
    try:
        policy.reset("go", seed=3)
        from tests.helpers.policies import CHUNK
        np.testing.assert_array_equal(policy.act({"instruction": "go", "privileged": {"pose": np.ones(3)}}), CHUNK)
        assert policy.metadata()["name"] == "made-by-factory"
        with pytest.raises(PolicyRaised, match="ValueError: boom"):
            policy.act({"instruction": "explode"})
    finally:
        policy.close()
    assert not policy._proc.is_alive()
