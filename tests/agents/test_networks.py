import pytest
import torch

from lilac.agents.networks import scale_gradient


@pytest.mark.parametrize("scale", [1.0, 0.25, 0.0])
def test_scale_gradient_is_identity_forward_and_scales_backward(scale):
    x = torch.randn(5, 3, requires_grad=True)
    y = scale_gradient(x, scale)
    torch.testing.assert_close(y, x)
    if scale == 0.0:
        # Nothing to propagate: the producer of x is not even visited.
        assert not y.requires_grad
        return
    (y * torch.arange(3.0)).sum().backward()
    torch.testing.assert_close(x.grad, scale * torch.arange(3.0).expand(5, 3))


def test_tanh_gaussian_log_prob_is_the_squashed_and_scaled_density():
    from torch.distributions import AffineTransform, Normal, TanhTransform, TransformedDistribution

    from lilac.agents.networks import TanhGaussianActor

    torch.manual_seed(0)
    low, high = torch.tensor([-1.0, 0.0, -3.0]), torch.tensor([1.0, 2.0, 5.0])
    actor = TanhGaussianActor(4, 3, [16], low, high)
    obs = 3.0 * torch.randn(64, 4)
    torch.manual_seed(1)
    action, log_prob = actor(obs)
    # The same noise, through torch.distributions' own transforms.
    torch.manual_seed(1)
    mean, log_std = actor.net(obs).chunk(2, dim=-1)
    std = log_std.clamp(-20.0, 2.0).exp()
    pre_tanh = mean + std * torch.randn_like(mean)
    squashed = TransformedDistribution(
        Normal(mean, std), [TanhTransform(), AffineTransform(actor.action_bias, actor.action_scale)])
    torch.testing.assert_close(action, torch.tanh(pre_tanh) * actor.action_scale + actor.action_bias)
    # Compared away from the box's edges, where the reference's inverse of tanh loses precision.
    inside = pre_tanh.abs().max(-1).values < 3.0
    assert inside.sum() > 32
    torch.testing.assert_close(log_prob[inside], squashed.log_prob(action).sum(-1)[inside],
                               rtol=1e-4, atol=1e-4)
    assert ((action >= low) & (action <= high)).all()
    deterministic, _ = actor(obs, deterministic=True)
    torch.testing.assert_close(deterministic, torch.tanh(mean) * actor.action_scale + actor.action_bias)
