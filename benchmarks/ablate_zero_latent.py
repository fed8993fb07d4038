"""Ablation: LILAC whose actor and critic always read z = 0, everything else unchanged.

The encoder, decoder and prior still train (J_dec, J_KL), the SAC batch still comes from the
sampled windows' context transitions, and the policy acts in the same loop; only the latent the
RL parts read is replaced by zeros, in training and in acting. If this run learns like SAC while
LILAC does not, what fails is the latent as an input, not the rest of LILAC's update.

Takes ``lilac train``'s arguments:

    python benchmarks/ablate_zero_latent.py train lilac/SawyerReach-v0 --algo lilac --seed 0 \\
        --total-steps 20000 --random-steps 2000 --learning-starts 2000 --threads 1 --out DIR
"""

from __future__ import annotations

import sys

import torch

from lilac.agents import lilac
from lilac.cli import main


def zero_rl_latents(self, posterior, z, start, windows, span):
    return torch.zeros_like(z), torch.ones(windows * span)


def zero_acting_latent(self, belief):
    return torch.zeros_like(belief.mean)


if __name__ == "__main__":
    lilac.LILACAgent.rl_latents = zero_rl_latents
    lilac.LILACAgent._latent_from = zero_acting_latent
    sys.exit(main())
