"""The one diagonal-Gaussian KL: PPO's penalty and COIN's CVAE term, against torch.distributions."""
from __future__ import annotations

import torch
from torch.distributions import Independent, Normal, kl_divergence

from coin_sumo.coin.networks import kl_to_standard_normal
from coin_sumo.methods.nets import diag_gaussian_kl


def reference(mu0, log_std0, mu1, log_std1):
    """torch's own closed form for two diagonal Gaussians (Independent over the last dim)."""
    return kl_divergence(Independent(Normal(mu0, log_std0.exp()), 1), Independent(Normal(mu1, log_std1.exp()), 1))


def test_two_diagonal_gaussians_match_torch_distributions():
    g = torch.Generator().manual_seed(0)
    mu0, mu1 = torch.randn(64, 5, generator=g, dtype=torch.float64) * 2, torch.randn(64, 5, generator=g,
                                                                                   dtype=torch.float64)
    ls0, ls1 = torch.randn(64, 5, generator=g, dtype=torch.float64), torch.randn(64, 5, generator=g,
                                                                                 dtype=torch.float64)
    got = diag_gaussian_kl(mu0, ls0, mu1, ls1)
    assert got.shape == (64,)
    torch.testing.assert_close(got, reference(mu0, ls0, mu1, ls1), rtol=1e-12, atol=1e-12)
    assert (got >= 0).all()
    torch.testing.assert_close(diag_gaussian_kl(mu0, ls0, mu0, ls0), torch.zeros(64, dtype=torch.float64))


def test_cvae_kl_is_the_shared_kl_against_the_standard_normal():
    g = torch.Generator().manual_seed(1)
    mu = torch.randn(8, 7, 20, generator=g) * 1.5
    logvar = (torch.randn(8, 7, 20, generator=g) * 2).clamp(-10.0, 4.0)  # the encoder's clamp
    got = kl_to_standard_normal(mu, logvar)
    zeros = torch.zeros_like(mu)
    torch.testing.assert_close(got, reference(mu, 0.5 * logvar, zeros, zeros), rtol=1e-5, atol=1e-5)
    before = 0.5 * (mu.pow(2) + logvar.exp() - 1.0 - logvar).sum(-1)  # the CVAE's own formula, as it was
    torch.testing.assert_close(got, before, rtol=1e-5, atol=1e-5)
    # gradients too: the ELBO's KL term trains the encoder
    m, lv = mu.clone().requires_grad_(), logvar.clone().requires_grad_()
    kl_to_standard_normal(m, lv).sum().backward()
    torch.testing.assert_close(m.grad, mu)  # d/dmu = mu
    torch.testing.assert_close(lv.grad, 0.5 * (logvar.exp() - 1.0), rtol=1e-5, atol=1e-5)  # d/dlogvar
