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
