"""Network building blocks shared by the agents."""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from torch import nn
from torch.nn import functional as F

#: Bounds of the SAC actor's log-std before the tanh squashing, as in Haarnoja et al.'s implementation.
ACTOR_LOG_STD_MIN, ACTOR_LOG_STD_MAX = -20.0, 2.0


def mlp(in_dim: int, hidden: Sequence[int], out_dim: int,
        activation: type[nn.Module] = nn.ReLU) -> nn.Sequential:
    """A fully connected network: ``len(hidden)`` hidden layers, then a linear output."""
    layers: list[nn.Module] = []
    for width in hidden:
        layers += [nn.Linear(in_dim, width), activation()]
        in_dim = width
    layers.append(nn.Linear(in_dim, out_dim))
    return nn.Sequential(*layers)


class EnsembleMLP(nn.Module):
    """``members`` independent MLPs evaluated together, one batched matmul per layer.

    The twin critics of SAC are two such members: evaluating them with ``baddbmm`` over stacked
    weights halves the number of operations, which is what an update's time goes to on a CPU.
    """

    def __init__(self, members: int, in_dim: int, hidden: Sequence[int], out_dim: int):
        super().__init__()
        sizes = [in_dim, *hidden, out_dim]
        self.weights = nn.ParameterList()
        self.biases = nn.ParameterList()
        for fan_in, fan_out in zip(sizes[:-1], sizes[1:]):
            # The initialisation nn.Linear uses (Kaiming-uniform with a = sqrt(5)), member by member.
            bound = 1.0 / math.sqrt(fan_in)
            self.weights.append(nn.Parameter(torch.empty(members, fan_in, fan_out).uniform_(-bound, bound)))
            self.biases.append(nn.Parameter(torch.empty(members, 1, fan_out).uniform_(-bound, bound)))
        self.members = members

    def forward(self, x: torch.Tensor, detach_params: bool = False) -> torch.Tensor:
        """``x``: (batch, in_dim) shared by all members -> (members, batch, out_dim).

        ``detach_params`` evaluates the members without letting gradients reach their weights,
        as the actor's loss needs: gradients still flow to ``x``.
        """
        h = x.unsqueeze(0).expand(self.members, *x.shape)
        last = len(self.weights) - 1
        for i, (w, b) in enumerate(zip(self.weights, self.biases)):
            if detach_params:
                w, b = w.detach(), b.detach()
            h = torch.baddbmm(b, h, w)
            if i < last:
                # In place: one fewer (members, batch, width) buffer to allocate and touch per layer.
                h = F.relu(h, inplace=True)
        return h


class TwinQ(nn.Module):
    """Two Q-functions Q_k(s, a) over an input that may include a latent task variable."""

    def __init__(self, obs_dim: int, action_dim: int, hidden: Sequence[int]):
        super().__init__()
        self.net = EnsembleMLP(2, obs_dim + action_dim, hidden, 1)

    def forward(self, obs: torch.Tensor, action: torch.Tensor, detach_params: bool = False) -> torch.Tensor:
        """-> (2, batch)."""
        return self.net(torch.cat([obs, action], dim=-1), detach_params).squeeze(-1)


class TanhGaussianActor(nn.Module):
    """pi(a | s): a Gaussian squashed by tanh into the action box [low, high]."""

    def __init__(self, obs_dim: int, action_dim: int, hidden: Sequence[int], action_low: torch.Tensor,
                 action_high: torch.Tensor):
        super().__init__()
        self.net = mlp(obs_dim, hidden, 2 * action_dim)
        self.register_buffer("action_scale", (action_high - action_low) / 2.0)
        self.register_buffer("action_bias", (action_high + action_low) / 2.0)
        # The log-density terms that depend on neither the state nor the noise, summed over actions:
        # the Gaussian's normaliser, the 2 log 2 of each tanh Jacobian (below) and the box's scale.
        # Derived from action_scale, so not saved with it.
        offset = ((0.5 * math.log(2 * math.pi) + 2.0 * math.log(2.0)) * action_dim
                  + torch.log(self.action_scale).sum())
        self.register_buffer("log_prob_offset", offset, persistent=False)

    def forward(self, obs: torch.Tensor, deterministic: bool = False) -> tuple[torch.Tensor, torch.Tensor]:
        """-> (action in the box, log pi(action | obs))."""
        mean, log_std = self.net(obs).chunk(2, dim=-1)
        log_std = log_std.clamp(ACTOR_LOG_STD_MIN, ACTOR_LOG_STD_MAX)
        noise = torch.zeros_like(mean) if deterministic else torch.randn_like(mean)
        pre_tanh = torch.addcmul(mean, log_std.exp(), noise)
        # log N(pre_tanh; mean, std) - log|d tanh/du|, with log|d tanh/du| = 2 (log 2 - u - softplus(-2u)),
        # which stays finite for large |u|; the constant terms are in log_prob_offset.
        per_action = 2.0 * (pre_tanh + F.softplus(-2.0 * pre_tanh)) - 0.5 * noise.square() - log_std
        log_prob = per_action.sum(-1) - self.log_prob_offset
        return torch.tanh(pre_tanh) * self.action_scale + self.action_bias, log_prob


def polyak_update(target: Sequence[torch.Tensor], source: Sequence[torch.Tensor], tau: float) -> None:
    """target <- (1 - tau) target + tau source, in one fused operation."""
    with torch.no_grad():
        torch._foreach_lerp_(list(target), list(source), tau)


def scale_gradient(x: torch.Tensor, scale: float) -> torch.Tensor:
    """The identity in the forward pass; multiplies the gradient flowing back through it by ``scale``."""
    if scale == 1.0:
        return x
    if scale == 0.0:
        # The same gradient (none) without the backward pass through whatever produced x.
        return x.detach()
    detached = x.detach()
    return detached + scale * (x - detached)
