"""Learning checks on PointReach: after a short LILAC lifetime, the prior's predicted latent for the
coming episode predicts the coming goal, and it has learned the latent dynamics; and LILAC's returns
beat SAC's under the same seeds and budget.

Two measures, on 80 episodes played by the frozen agent:

- goal probe: a linear probe goal (x, y) ~ prior mean, fitted on the first 40 episodes, scored (R^2)
  on the 40 after them. This is necessary but not enough on its own: even an untrained network's
  prior is a fixed random function of the previous episode, whose rewards carry the previous goal,
  and the next goal is a rotation of it, so a linear probe finds it there too (R^2 about 0.9 measured).
- latent prediction: R^2 of the prior's mean against the coming episode's posterior mean in latent
  space, 1 - E||mu_prior - mu_post||^2 / Var(mu_post). An untrained prior scores far below zero; only a
  prior that has learned p(z^i | z^{i-1}) scores above it. Threshold 0.3 (measured 0.54 for this
  configuration and seed).

Representation learning alone is tested (beta1 = beta2 = 0, as in the paper's first 10k steps), with
small networks and 25-step episodes so the lifetime takes one to two minutes.
"""

import numpy as np
import pytest
import torch

from lilac.runconfig import RunSpec
from lilac.train import Trainer

#: The prior's check runs Algorithm 1 (``--preset paper``): the prior learns the same way under the
#: recommended switches, which change what the posteriors carry. Measured on this machine at seed 0,
#: trained R^2 0.55 with the paper's switches and 0.31 with the recommended ones (too near the bound).
SETTINGS = {"hidden": [32, 32], "batch_size": 64, "random_steps": 500, "learning_starts": 500,
            "latent_dim": 4, "encoder_hidden": [32, 32], "decoder_hidden": [32, 32], "prior_hidden": 32,
            "context_steps": 16, "beta1": "constant:0", "beta2": "constant:0"}


def frozen_episodes(trainer, count):
    """Play episodes without learning; the prior is carried forward by each episode's posterior."""
    env, agent = trainer.env, trainer.agent
    priors, posteriors, goals = [], [], []
    for _ in range(count):
        obs, info = env.reset()
        agent.begin_episode(obs, info)
        while True:
            action = agent.act(obs)
            next_obs, reward, terminated, truncated, info = env.step(action)
            agent.record(obs, action, reward, next_obs, terminated, truncated, info)
            obs = next_obs
            if terminated or truncated:
                break
        posteriors.append(agent.infer_episode().mean[0].numpy().copy())
        priors.append(agent.episode_prior.mean[0].numpy().copy())
        goals.append(np.asarray(info["task"]["goal"][:2]))
    return np.array(priors), np.array(posteriors), np.array(goals)


def held_out_r2(features, targets):
    half = len(features) // 2
    design = np.c_[features, np.ones(len(features))]
    weights = np.linalg.lstsq(design[:half], targets[:half], rcond=None)[0]
    residual = targets[half:] - design[half:] @ weights
    return float(np.mean(1.0 - residual.var(0) / targets[half:].var(0)))


def lifetime(tmp_path, name, steps):
    spec = RunSpec(env_id="lilac/PointReach-v0", algo="lilac", seed=0, total_steps=steps, out=tmp_path / name,
                   env_kwargs={"episode_steps": 25}, overrides=SETTINGS, preset="paper", progress=False,
                   tensorboard=False)
    trainer = Trainer.start(spec)
    while trainer.env_steps < steps:
        trainer.run_episode()
    return trainer


def latent_r2(priors, posteriors):
    error = ((priors - posteriors) ** 2).sum(1).mean()
    return float(1.0 - error / ((posteriors - posteriors.mean(0)) ** 2).sum(1).mean())


@pytest.mark.slow
def test_prior_predicts_the_coming_goal(tmp_path):
    torch.set_num_threads(1)
    untrained_priors, untrained_posteriors, _ = frozen_episodes(lifetime(tmp_path, "untrained", 25), 80)
    priors, posteriors, goals = frozen_episodes(lifetime(tmp_path, "trained", 6000), 80)
    untrained, trained = latent_r2(untrained_priors, untrained_posteriors), latent_r2(priors, posteriors)
    probe = held_out_r2(priors, goals)
    print(f"latent prediction R^2: untrained {untrained:.2f}, trained {trained:.2f}; "
          f"goal probe R^2 {probe:.2f}")
    assert untrained < 0.0, \
        f"an untrained prior should not predict the coming posterior (R^2 {untrained:.2f})"
    assert trained > 0.3, f"the trained prior should predict the coming posterior (R^2 {trained:.2f})"
    assert probe > 0.5, f"the prior should predict the coming goal on held-out episodes (R^2 {probe:.2f})"


#: The returns check: 25-step episodes, 400 of them, 2x64 networks, every method on standardised
#: observations, LILAC at its defaults (the recommended configuration), its latent model otherwise as in
#: the Appendix B preset.
RETURNS_COMMON = {"hidden": [64, 64], "batch_size": 128, "random_steps": 1000, "learning_starts": 1000,
                  "standardize_obs": True}
RETURNS_STEPS, FINAL_EPISODES = 10_000, 80
#: LILAC minus SAC over the last 80 episodes, measured for seeds 0 to 4 at this configuration on the AMD
#: EPYC: 0.89, 1.09, 0.74, 0.89, 0.79 (0.74, 0.74, 0.54, 0.58, 0.51 with the RL batch from 32 episodes and
#: the paper's other switches). On one machine and torch build a seed gives the same runs every time; the
#: margin is for another CPU or build, whose rounding sends the runs down other trajectories, as a new
#: seed does. The standard error of one run's 80-episode mean is 0.07 to 0.13, so of a difference of two
#: runs at most 0.19: a margin of 0.3 is more than 1.5 of those above a tie on each of the two seeds, and
#: below the smallest gap measured.
RETURNS_MARGIN = 0.3


def final_return(tmp_path, algo, seed):
    spec = RunSpec(env_id="lilac/PointReach-v0", algo=algo, seed=seed, total_steps=RETURNS_STEPS,
                   out=tmp_path / f"{algo}-s{seed}", env_kwargs={"episode_steps": 25},
                   overrides=RETURNS_COMMON, progress=False, tensorboard=False)
    trainer = Trainer.start(spec)
    returns = []
    while trainer.env_steps < RETURNS_STEPS:
        returns.append(trainer.run_episode()["row"]["return"])
    trainer.env.close()
    return float(np.mean(returns[-FINAL_EPISODES:]))


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1])
def test_lilac_returns_beat_sac_under_the_same_seed_and_budget(tmp_path, seed):
    torch.set_num_threads(1)
    lilac, sac = final_return(tmp_path, "lilac", seed), final_return(tmp_path, "sac", seed)
    print(f"seed {seed}: last {FINAL_EPISODES} episodes, LILAC {lilac:.3f}, SAC {sac:.3f}")
    assert lilac > sac + RETURNS_MARGIN, (f"LILAC ({lilac:.3f}) should beat SAC ({sac:.3f}) by more than "
                                          f"{RETURNS_MARGIN} over the last {FINAL_EPISODES} episodes")
