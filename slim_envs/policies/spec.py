"""Turn a command-line policy spec into a Policy.

Forms, tried in this order:

    expert                  slim_envs.experts.ExpertPolicy (the scripted expert)
    random                  slim_envs.policies.builtin.RandomPolicy
    noop                    slim_envs.policies.builtin.NoopPolicy
                            (the names of NAMED_POLICIES; each module is imported only when asked for)
    ws://HOST:PORT          RemotePolicy (wss:// too): a policy served by `slim-envs serve-policy` or openpi
    PREFIX:TEXT             PREFIX registered in the entry-point group "slim_envs.policies";
                            its factory is called as factory(TEXT, **ctx)   e.g. slim:runs/ckpt.safetensors
    package.module:factory  imports package.module and calls factory(**ctx); no argument travels in the
                            spec itself (a factory that needs one belongs behind an entry-point prefix)

``ctx`` is context the caller offers (``seed``, ``horizon``, ``timeout_s``, ...). Each factory gets only
the keywords its signature declares (all of them if it takes ``**kwargs``), so a runner can offer the same
context to every spec without knowing which factory wants what.
"""
from __future__ import annotations

import importlib
import importlib.metadata
import inspect
import re
from typing import Any, Callable

from slim_envs.extras import MissingExtra
from slim_envs.policies.base import Policy

ENTRY_POINT_GROUP = "slim_envs.policies"
#: the policies a bare name builds, registered as "module:factory" like the entry points of the group above
NAMED_POLICIES = {
    "expert": "slim_envs.experts:ExpertPolicy",
    "random": "slim_envs.policies.builtin:RandomPolicy",
    "noop": "slim_envs.policies.builtin:NoopPolicy",
}
_MODULE_FACTORY = re.compile(r"^[A-Za-z_][\w]*(\.[A-Za-z_][\w]*)*:[A-Za-z_][\w]*$")


class PolicySpecError(ValueError):
    """A policy spec that names no policy, or whose policy could not be built."""


def registered_prefixes() -> dict[str, importlib.metadata.EntryPoint]:
    """Spec prefixes other installed packages registered, by name."""
    return {ep.name: ep for ep in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP)}


def valid_forms() -> str:
    """Human-readable list of the accepted spec forms, with the prefixes registered right now."""
    prefixes = ", ".join(sorted(registered_prefixes())) or "none installed"
    return "\n".join([
        "  expert                  the scripted expert (reads privileged state)",
        "  random                  uniform random action chunks",
        "  noop                    hold still, gripper open",
        "  ws://HOST:PORT          a policy served over websocket (slim-envs serve-policy, or an openpi server)",
        "  package.module:factory  import package.module and call factory()",
        f"  PREFIX:TEXT             a registered prefix (entry-point group {ENTRY_POINT_GROUP!r}): {prefixes}",
    ])


def _call_with_ctx(factory: Callable[..., Any], args: tuple, ctx: dict[str, Any]) -> Any:
    """Call ``factory(*args, **ctx)`` passing only the keywords it declares."""
    try:
        params = inspect.signature(factory).parameters.values()
    except (TypeError, ValueError):  # builtins/C callables without a signature: offer no context
        return factory(*args)
    if any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params):
        return factory(*args, **ctx)
    by_name = (inspect.Parameter.KEYWORD_ONLY, inspect.Parameter.POSITIONAL_OR_KEYWORD)
    names = {p.name for p in params if p.kind in by_name}
    return factory(*args, **{k: v for k, v in ctx.items() if k in names})


def _checked(policy: Any, spec: str) -> Policy:
    if not (callable(getattr(policy, "reset", None)) and callable(getattr(policy, "act", None))):
        raise PolicySpecError(f"policy spec {spec!r} produced {type(policy).__name__}, which has no reset()/act(); "
                              f"a factory must return a policy")
    return policy


def _named(spec: str, ctx: dict[str, Any]) -> Policy:
    """The policy a bare name of NAMED_POLICIES builds; its module is imported only now (the experts pull
    in MuJoCo), by name like an entry point, so this package does not import the experts' package."""
    target = NAMED_POLICIES[spec]
    module_name, attr = target.split(":")
    try:
        factory = getattr(importlib.import_module(module_name), attr)
    except (ImportError, AttributeError) as exc:
        raise PolicySpecError(f"the {spec!r} policy is registered as {target!r}, which could not be loaded: "
                              f"{type(exc).__name__}: {exc}") from exc
    return _call_with_ctx(factory, (), ctx)


def _module_factory(spec: str, ctx: dict[str, Any]) -> Policy:
    module_name, attr = spec.split(":")
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise PolicySpecError(f"policy spec {spec!r}: {module_name!r} is not a registered prefix and could not be "
                              f"imported as a module ({exc}). Valid forms:\n{valid_forms()}") from exc
    factory = getattr(module, attr, None)
    if not callable(factory):
        raise PolicySpecError(f"policy spec {spec!r}: module {module_name!r} has no callable {attr!r}")
    return _call_with_ctx(factory, (), ctx)


def load_policy(spec: str, **ctx: Any) -> Policy:
    """Build the policy a spec names (see the module docstring for the forms and how ``ctx`` is passed)."""
    spec = spec.strip()
    if spec in NAMED_POLICIES:
        return _checked(_named(spec, ctx), spec)
    if spec.startswith(("ws://", "wss://")):
        from slim_envs.policies.remote import RemotePolicy   # local: websockets is optional
        return _call_with_ctx(RemotePolicy, (spec,), ctx)
    prefix, sep, text = spec.partition(":")
    if sep:
        entry = registered_prefixes().get(prefix)
        if entry is not None:
            try:
                factory = entry.load()
            except MissingExtra as exc:   # its own sentence names the extra to install
                raise PolicySpecError(f"policy prefix {prefix!r}: {exc}") from exc
            except Exception as exc:
                raise PolicySpecError(f"policy prefix {prefix!r} is registered as {entry.value!r}, which failed to "
                                      f"load: {type(exc).__name__}: {exc}") from exc
            return _checked(_call_with_ctx(factory, (text,), ctx), spec)
        if _MODULE_FACTORY.match(spec):
            return _checked(_module_factory(spec, ctx), spec)
    raise PolicySpecError(f"unknown policy spec {spec!r}. Valid forms:\n{valid_forms()}")
