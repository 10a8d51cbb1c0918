"""The time convention and the shared Euler integrator."""
import torch

from slim_policy.flow import euler_integrate, interpolate, sample_tau, target_velocity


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


def test_tau_samplers_are_seeded_and_in_range():
    for sampler in ("uniform", "beta"):
        t1 = sample_tau(4096, sampler, torch.Generator().manual_seed(3))
        t2 = sample_tau(4096, sampler, torch.Generator().manual_seed(3))
        assert torch.equal(t1, t2) and t1.min() >= 0 and t1.max() <= 1
    beta = sample_tau(20000, "beta", torch.Generator().manual_seed(4))
    # s ~ Beta(1.5, 1) has mean 0.6, so tau = 1 - s leans to the noisy end (mean ~0.4).
    assert abs(beta.mean().item() - 0.4) < 0.02
    assert abs(sample_tau(20000, "uniform", torch.Generator().manual_seed(4)).mean().item() - 0.5) < 0.02
