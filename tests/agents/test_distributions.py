import math

import pytest
import torch
from torch.distributions import Independent, Normal, TransformedDistribution
from torch.distributions import kl_divergence as torch_kl
from torch.distributions.transforms import AffineTransform, TanhTransform

from lilac.agents.distributions import DiagGaussian, WeightSchedule, kl_divergence, product
from lilac.agents.networks import TanhGaussianActor
from lilac.presets import PAPER_PRESETS


def test_kl_matches_closed_form():
    torch.manual_seed(0)
    q = DiagGaussian(torch.randn(5, 4), torch.randn(5, 4) * 0.5)
    p = DiagGaussian(torch.randn(5, 4), torch.randn(5, 4) * 0.5)
    expected = torch_kl(Independent(Normal(q.mean, q.log_std.exp()), 1),
                        Independent(Normal(p.mean, p.log_std.exp()), 1))
    torch.testing.assert_close(kl_divergence(q, p), expected)
    # One dimension by hand: KL(N(0,1) || N(1, 2^2)) = log 2 + (1 + 1) / 8 - 1/2.
    one = kl_divergence(DiagGaussian(torch.zeros(1), torch.zeros(1)),
                        DiagGaussian(torch.ones(1), torch.tensor([math.log(2.0)])))
    assert one.item() == pytest.approx(math.log(2.0) + 2.0 / 8.0 - 0.5)
    assert kl_divergence(q, q).abs().max().item() < 1e-6


def test_product_of_gaussians_is_precision_weighted():
    a = DiagGaussian(torch.tensor([0.0]), torch.tensor([0.0]))              # N(0, 1)
    b = DiagGaussian(torch.tensor([3.0]), torch.tensor([math.log(0.5)]))    # N(3, 0.25)
    fused = product(a, b)
    assert fused.mean.item() == pytest.approx(3.0 * 4.0 / 5.0)
    assert fused.log_std.exp().pow(2).item() == pytest.approx(1.0 / 5.0)


def test_tanh_gaussian_log_prob_matches_torch():
    torch.manual_seed(1)
    low, high = torch.tensor([-2.0, 0.0]), torch.tensor([2.0, 1.0])
    actor = TanhGaussianActor(3, 2, [16], low, high)
    obs = torch.randn(64, 3)
    torch.manual_seed(2)
    action, log_prob = actor(obs)
    mean, log_std = actor.net(obs).chunk(2, -1)
    dist = TransformedDistribution(Normal(mean, log_std.clamp(-20, 2).exp()),
                                   [TanhTransform(), AffineTransform((high + low) / 2, (high - low) / 2)])
    expected = dist.log_prob(action.clamp(low + 1e-4, high - 1e-4)).sum(-1)
    inside = ((action - low).abs() > 1e-3).all(-1) & ((high - action).abs() > 1e-3).all(-1)
    torch.testing.assert_close(log_prob[inside], expected[inside], rtol=1e-3, atol=1e-3)
    assert (action >= low).all() and (action <= high).all()


@pytest.mark.parametrize("env_id", sorted(PAPER_PRESETS))
def test_beta_schedules_follow_appendix(env_id):
    preset = PAPER_PRESETS[env_id]
    beta1, beta2 = WeightSchedule(preset["beta1"]), WeightSchedule(preset["beta2"])
    for it in [0, 1, 9_999, 10_000, 10_001, 49_999, 50_000, 60_000, 500_000, 1_010_000, 3_000_000]:
        expected1, expected2 = appendix_betas(env_id, it)
        assert beta1(it) == pytest.approx(expected1)
        assert beta2(it) == pytest.approx(expected2)


def appendix_betas(env_id, it):
    """Appendix B, written out."""
    if env_id in ("lilac/SawyerReach-v0", "lilac/PointReach-v0"):
        return (0.0 if it < 10000 else 1.0), (0.0 if it < 10000 else min(1e-6 * (it - 10000), 1.0))
    if "HalfCheetah" in env_id:
        return (0.0 if it < 50000 else 1.0), (0.0 if it < 10000 else min(1e-6 * (it - 10000), 1.0))
    if "Minitaur" in env_id:
        return (0.0 if it < 10000 else 1.0), (0.0 if it < 10000 else 1e-6)
    assert "OpenWorld" in env_id
    return 0.0, (1e-5 if it < 10000 else min(1e-5 * (it - 10000), 1.0))


@pytest.mark.parametrize("spec", ["linear:1", "step:1:2", "ramp:a:0:1:1", "constant:nan"])
def test_bad_weight_schedule(spec):
    with pytest.raises(ValueError, match="schedule"):
        WeightSchedule(spec)
