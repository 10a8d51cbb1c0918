"""The time convention and the shared integrators (Euler, midpoint)."""
import pytest
import torch

from slim_policy.flow import euler_integrate, integrate, interpolate, midpoint_integrate, sample_tau, target_velocity


def test_convention_endpoints():
    g = torch.Generator().manual_seed(0)
    a, eps = torch.randn(3, 8, 7, generator=g), torch.randn(3, 8, 7, generator=g)
    assert torch.equal(interpolate(a, eps, torch.ones(3)), a)        # tau = 1 is clean data
    assert torch.equal(interpolate(a, eps, torch.zeros(3)), eps)     # tau = 0 is noise
    # V* is the derivative of the path: finite difference along tau.
    t, h = torch.full((3,), 0.3), 1e-3
    fd = (interpolate(a, eps, t + h) - interpolate(a, eps, t)) / h
    torch.testing.assert_close(fd, target_velocity(a, eps), atol=1e-3, rtol=1e-3)


def test_euler_constant_velocity_is_exact():
    x0 = torch.tensor([[1.0, -2.0, 0.5]])
    v = torch.tensor([[0.25, 4.0, -1.0]])
    calls = []

    def velocity(x, tau):
        calls.append(tau.clone())
        return v.expand_as(x)

    out = euler_integrate(velocity, x0, num_steps=4)
    torch.testing.assert_close(out, x0 + v, rtol=0, atol=1e-7)       # x(1) = x0 + v exactly
    assert [c.item() for c in calls] == [0.0, 0.25, 0.5, 0.75]        # dt = 0.25, from the noise end


def test_euler_follows_the_straight_path_to_the_data():
    g = torch.Generator().manual_seed(1)
    a, eps = torch.randn(2, 8, 7, generator=g), torch.randn(2, 8, 7, generator=g)
    out = euler_integrate(lambda x, tau: target_velocity(a, eps), eps, num_steps=4)
    torch.testing.assert_close(out, a, rtol=0, atol=1e-6)


def test_midpoint_is_exact_where_euler_is_not_and_never_asks_tau_1():
    """A velocity linear in tau (x(1) = x0 + c) is integrated exactly by the midpoint rule; Euler's left
    sums fall short by c / (2 * steps). The midpoint rule calls the velocity at tau and tau + dt/2."""
    x0, c = torch.tensor([[1.0, -2.0]]), torch.tensor([[3.0, 0.5]])
    calls = []

    def velocity(x, tau):
        calls.append(round(tau[0].item(), 6))
        return 2 * tau.view(-1, 1) * c

    torch.testing.assert_close(midpoint_integrate(velocity, x0, 4), x0 + c, rtol=0, atol=1e-6)
    assert calls == [0.0, 0.125, 0.25, 0.375, 0.5, 0.625, 0.75, 0.875]
    torch.testing.assert_close(euler_integrate(velocity, x0, 4), x0 + 0.75 * c, rtol=0, atol=1e-6)


def test_midpoint_error_falls_as_dt_squared():
    """dx/dtau = x from x0 = 1 ends at e: halving dt divides Euler's error by ~2 and the midpoint's by ~4."""
    x0 = torch.ones(1, 1, dtype=torch.float64)

    def error(method, steps):
        return abs(integrate(lambda x, tau: x, x0, steps, method).item() - torch.e)

    assert 1.9 < error("euler", 10) / error("euler", 20) < 2.1
    assert 3.8 < error("midpoint", 10) / error("midpoint", 20) < 4.2
    assert error("midpoint", 5) < error("euler", 10) / 5             # same 10 velocity calls, 8x closer


def test_unknown_integrator_and_bad_steps_are_refused():
    with pytest.raises(ValueError, match="unknown flow integrator 'rk4'; valid: euler, midpoint"):
        integrate(lambda x, tau: x, torch.ones(1, 1), 4, "rk4")
    for method in ("euler", "midpoint"):
        with pytest.raises(ValueError, match="num_steps must be >= 1"):
            integrate(lambda x, tau: x, torch.ones(1, 1), 0, method)


def test_tau_samplers_are_seeded_and_in_range():
    for sampler in ("uniform", "beta"):
        t1 = sample_tau(4096, sampler, torch.Generator().manual_seed(3))
        t2 = sample_tau(4096, sampler, torch.Generator().manual_seed(3))
        assert torch.equal(t1, t2) and t1.min() >= 0 and t1.max() <= 1
    beta = sample_tau(20000, "beta", torch.Generator().manual_seed(4))
    # s ~ Beta(1.5, 1) has mean 0.6, so tau = 1 - s leans to the noisy end (mean ~0.4).
    assert abs(beta.mean().item() - 0.4) < 0.02
    assert abs(sample_tau(20000, "uniform", torch.Generator().manual_seed(4)).mean().item() - 0.5) < 0.02
