"""Ablation: LILAC whose actor and critic always read z = 0, everything else unchanged.

The encoder, decoder and prior still train (J_dec, J_KL), the SAC batch comes from where the
configuration says, and the policy acts in the same loop; only the latent the RL parts read is
replaced by zeros, in training and in acting. If this run learns like SAC while LILAC does not, what
fails is the latent as an input, not the rest of LILAC's update.

Takes ``lilac train``'s arguments (``--preset paper``: the configuration of docs/experiments.md's ablation):

    python benchmarks/ablate_zero_latent.py train lilac/SawyerReach-v0 --algo lilac --preset paper --seed 0 \\
        --total-steps 20000 --random-steps 2000 --learning-starts 2000 --threads 1 --out DIR
"""

from __future__ import annotations

import sys

import torch

from lilac.agents import lilac
from lilac.cli import main


def zero_posterior_latents(episodes):
    return torch.zeros_like(episodes.z), torch.ones(episodes.z.shape[0])


def zero_window_prior_latents(self, windows):
    return zero_posterior_latents(windows.episodes)


def zero_acting_latent(self, belief):
    return torch.zeros_like(belief.mean)


if __name__ == "__main__":
    # Every latent J_Q and J_pi can read, whichever the configuration picks when the agent is built.
    lilac.LILACAgent.posterior_samples = staticmethod(zero_posterior_latents)
    lilac.LILACAgent.posterior_means = staticmethod(zero_posterior_latents)
    lilac.LILACAgent.window_prior_latents = zero_window_prior_latents
    lilac.LILACAgent._latent_from = zero_acting_latent
    sys.exit(main())
