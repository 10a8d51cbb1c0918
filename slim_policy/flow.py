"""Flow matching: the time convention, the training pair and the integrators (Euler, midpoint).

Time convention (the paper's; every other file defers to this one):
    tau = 0 is pure noise, tau = 1 is clean data.
    eps ~ N(0, I),   A~(tau) = (1 - tau) * eps + tau * A,   target velocity V* = dA~/dtau = A - eps.
Sampling integrates dA~/dtau = v(A~, tau) from tau = 0 (noise) to tau = 1 (an action chunk).
"""
from __future__ import annotations

from typing import Callable

import torch

Velocity = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]   # (x (B, ...), tau (B,)) -> v like x


def interpolate(actions: torch.Tensor, noise: torch.Tensor, tau: torch.Tensor) -> torch.Tensor:
    """A~ = (1 - tau) eps + tau A; actions/noise (B, H, A), tau (B,)."""
    t = tau.to(actions.dtype).view(-1, *([1] * (actions.dim() - 1)))   # (B, 1, 1)
    return (1 - t) * noise + t * actions


def target_velocity(actions: torch.Tensor, noise: torch.Tensor) -> torch.Tensor:
    """V* = A - eps (constant along the straight path, so it needs no tau)."""
    return actions - noise


def sample_tau(batch: int, sampler: str, generator: torch.Generator | None, device: torch.device | str = "cpu",
               beta_alpha: float = 1.5, beta_max: float = 0.999) -> torch.Tensor:
    """Training times tau (B,). "uniform": U(0, 1) as in the paper. "beta": the public code's recipe,
    s ~ Beta(alpha, 1) clamped to beta_max, tau = (beta_max - s) / beta_max, which leans to the noisy end.
    Beta(alpha, 1) has CDF s^alpha, so s = u^(1/alpha) samples it from the explicit generator."""
    u = torch.rand(batch, generator=generator, device=device)
    if sampler == "uniform":
        return u
    if sampler == "beta":
        s = u.pow(1.0 / beta_alpha).clamp(max=beta_max)
        return (beta_max - s) / beta_max
    raise ValueError(f"unknown tau sampler {sampler!r}")


def _check_steps(num_steps: int) -> float:
    if num_steps < 1:
        raise ValueError("num_steps must be >= 1")
    return 1.0 / num_steps


def _times(x: torch.Tensor, tau: float) -> torch.Tensor:
    return torch.full((x.shape[0],), tau, device=x.device, dtype=torch.float32)   # (B,)


def euler_integrate(velocity: Velocity, x0: torch.Tensor, num_steps: int) -> torch.Tensor:
    """Integrate dx/dtau = velocity(x, tau) from tau = 0 to 1 in num_steps equal Euler steps. Stateless:
    everything a step needs is in (x, tau), so cached and uncached velocity functions share this loop."""
    dt = _check_steps(num_steps)
    x = x0
    for step in range(num_steps):
        x = x + dt * velocity(x, _times(x, step * dt)).to(x.dtype)
    return x


def midpoint_integrate(velocity: Velocity, x0: torch.Tensor, num_steps: int) -> torch.Tensor:
    """The explicit midpoint rule: two velocity calls a step (at tau and tau + dt/2), second-order accurate,
    so its error falls as dt^2 where Euler's falls as dt. It never queries tau = 1, which training (tau in
    [0, 1)) does not cover, unlike Heun's rule."""
    dt = _check_steps(num_steps)
    x = x0
    for step in range(num_steps):
        tau = step * dt
        half = x + (0.5 * dt) * velocity(x, _times(x, tau)).to(x.dtype)
        x = x + dt * velocity(half, _times(x, tau + 0.5 * dt)).to(x.dtype)
    return x


# The ``slim:`` spec's ``integrator=`` option picks one by name.
INTEGRATORS = {"euler": euler_integrate, "midpoint": midpoint_integrate}


def integrate(velocity: Velocity, x0: torch.Tensor, num_steps: int, method: str = "euler") -> torch.Tensor:
    try:
        integrator = INTEGRATORS[method]
    except KeyError:
        raise ValueError(f"unknown flow integrator {method!r}; valid: {', '.join(INTEGRATORS)}") from None
    return integrator(velocity, x0, num_steps)
