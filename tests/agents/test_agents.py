import copy
from types import SimpleNamespace

import gymnasium as gym
import numpy as np
import pytest
import torch

from lilac.agents.distributions import DiagGaussian, product
from lilac.agents.lilac import (
    EncodedEpisodes,
    EpisodeEncoder,
    LatentPrior,
    LILACAgent,
    LILACConfig,
    RLEpisodes,
    Windows,
    portable_softmax,
    transition_rows,
)
from lilac.agents.sac import SACAgent, SACConfig, SoftActorCritic
from lilac.presets import algorithm


@pytest.mark.parametrize("pool", ["mean", "attention"])
@pytest.mark.parametrize("pool_hidden", [[], [16]], ids=["linear-head", "mlp-head"])
def test_encoder_takes_any_length_and_ignores_padding(pool_hidden, pool):
    torch.manual_seed(0)
    encoder = EpisodeEncoder(6, [16, 16], 4, pool_hidden, pool)
    assert len([m for m in encoder.head.modules() if isinstance(m, torch.nn.Linear)]) == len(pool_hidden) + 1
    short = torch.randn(1, 5, 6)
    padded = torch.cat([short, torch.randn(1, 9, 6) * 100.0], dim=1)
    mask = torch.cat([torch.ones(1, 5), torch.zeros(1, 9)], dim=1)
    alone = encoder(short, torch.ones(1, 5))
    in_batch = encoder(padded, mask)
    torch.testing.assert_close(alone.mean, in_batch.mean)
    torch.testing.assert_close(alone.log_std, in_batch.log_std)
    one_step = encoder(torch.randn(3, 1, 6), torch.ones(3, 1))
    assert one_step.mean.shape == (3, 4)
    # The order of transitions does not matter: a task is fixed within an episode.
    shuffled = encoder(short[:, torch.randperm(5)], torch.ones(1, 5))
    torch.testing.assert_close(alone.mean, shuffled.mean)


def _space(dim):
    return gym.spaces.Box(-1.0, 1.0, shape=(dim,), dtype=np.float32)


def test_terminal_cuts_bootstrap_truncation_does_not():
    torch.manual_seed(0)
    model = SoftActorCritic(3, _space(2), SACConfig(hidden=[8]))
    obs, action = torch.randn(4, 3), torch.rand(4, 2) * 2 - 1
    reward, next_obs = torch.randn(4), torch.randn(4, 3)

    def critic_target(terminated):
        # With the critic's loss 0.5 * sum_k mean (Q_k - y)^2, dL/dQ_k = (Q_k - y) / batch recovers y.
        torch.manual_seed(1)
        q = model.critic(obs, action).detach()
        torch.manual_seed(1)
        losses = model.losses(obs, action, reward, next_obs, terminated)
        grads = torch.autograd.grad(losses["critic_loss"], list(model.critic.parameters()), retain_graph=True)
        assert grads[0].abs().sum() > 0
        return q, losses

    _, cut = critic_target(torch.ones(4))
    _, kept = critic_target(torch.zeros(4))
    q = model.critic(obs, action).detach()
    # Recover the targets from the loss values: all-terminal targets equal the rewards.
    expected_cut = 0.5 * (q - reward.unsqueeze(0)).pow(2).mean(1).sum()
    torch.testing.assert_close(cut["critic_loss"], expected_cut)
    assert not torch.isclose(kept["critic_loss"], expected_cut)


def test_agent_stores_termination_not_truncation():
    agent = SACAgent(_space(3), _space(2), SACConfig(hidden=[8], random_steps=0, learning_starts=10_000), 0)
    agent.begin_episode(np.zeros(3), {})
    for t in range(5):
        agent.record(np.zeros(3), np.zeros(2), 1.0, np.zeros(3), terminated=False, truncated=(t == 4),
                     info={})
    agent.end_episode(1)
    agent.begin_episode(np.zeros(3), {})
    for t in range(3):
        agent.record(np.zeros(3), np.zeros(2), 1.0, np.zeros(3), terminated=(t == 2), truncated=False,
                     info={})
    agent.end_episode(2)
    assert agent.replay.data["terminated"][:8].tolist() == [0, 0, 0, 0, 0, 0, 0, 1]


@pytest.mark.parametrize("standardize", [False, True])
def test_sac_actor_and_critic_read_raw_or_standardised_observations(standardize):
    config = SACConfig(hidden=[8], random_steps=0, learning_starts=0, batch_size=16,
                       standardize_obs=standardize)
    agent = SACAgent(_space(3), _space(2), config, 0)
    rng = np.random.default_rng(0)
    # Centimetres around a far point, in two episodes.
    lived = 5.0 + 0.01 * rng.normal(size=(12, 3)).astype(np.float32)
    for episode, rows in enumerate((lived[:6], lived[6:]), start=1):
        agent.begin_episode(rows[0], {})
        for obs in rows:
            agent.record(obs, agent.act(obs), 0.0, obs, False, False, {})
        agent.end_episode(episode)
    # Up to the pseudo-sample the statistics start from.
    torch.testing.assert_close(agent.obs_scale.mean, torch.as_tensor(lived.mean(0)), rtol=1e-4, atol=0.0)
    seen = []
    agent.model.actor.register_forward_hook(lambda module, args, out: seen.append(args[0].clone()))
    obs = lived[0]
    agent.act(obs)
    expected = (torch.as_tensor(obs) - agent.obs_scale.mean) / agent.obs_scale.std if standardize \
        else torch.as_tensor(obs)
    torch.testing.assert_close(seen[0][0], expected)
    agent.update()
    # The update's actor inputs (current and next observations): standardised, they spread about 1 around 0.
    assert (seen[-1].abs().mean() < 3.0) == standardize
    # The statistics are part of the agent's state.
    restored = SACAgent(_space(3), _space(2), config, 0)
    restored.load_state_dict(agent.state_dict())
    torch.testing.assert_close(restored.obs_scale.std, agent.obs_scale.std)


def test_lilac_acts_with_prior_carried_one_step_per_episode():
    config = LILACConfig(hidden=[16], latent_dim=3, encoder_hidden=[8], decoder_hidden=[8], prior_hidden=8,
                         random_steps=0, learning_starts=0, window_length=2, episode_windows=2, batch_size=8)
    agent = LILACAgent(_space(3), _space(2), config, 0)
    priors = []
    for episode in range(1, 6):
        agent.begin_episode(np.zeros(3), {})
        priors.append(agent.episode_prior.mean.clone())
        for _ in range(4):
            action = agent.act(np.zeros(3, np.float32))
            agent.record(np.zeros(3), action, 0.0, np.zeros(3), False, False, {})
        metrics = agent.end_episode(episode)
        assert agent.replay.num_episodes == episode
    assert metrics and all(np.isfinite(v) for v in metrics.values())
    assert agent.gradient_steps > 0
    # The LSTM state moved each episode: successive priors differ.
    assert not torch.allclose(priors[0], priors[1])


def test_attention_pool_weighs_transitions_by_their_scores():
    torch.manual_seed(0)
    encoder = EpisodeEncoder(6, [16], 4, [], "attention")
    transitions = torch.randn(2, 7, 6)
    mask = torch.tensor([[1.0] * 7, [1.0] * 3 + [0.0] * 4])
    features = encoder.transition_features(transitions)
    weights = torch.softmax(encoder.transition_scores(features).masked_fill(mask == 0, float("-inf")), dim=1)
    expected = encoder.from_pooled_features((weights.unsqueeze(-1) * features).sum(1))
    torch.testing.assert_close(encoder(transitions, mask).mean, expected.mean)
    # Not the mean: the learned scores differ between transitions.
    mean_pool = encoder.from_pooled_features(features[0].mean(0, keepdim=True))
    assert not torch.allclose(encoder(transitions[:1], mask[:1]).mean, mean_pool.mean)
    with torch.no_grad():      # an all-padding row pools to zero features rather than NaN
        assert torch.isfinite(encoder(transitions[:1], torch.zeros(1, 7)).mean).all()


def test_the_portable_kernels_compute_the_same_softmax_and_lstm():
    scores = torch.randn(5, 150) * 30.0
    torch.testing.assert_close(portable_softmax(scores, dim=1), torch.softmax(scores, dim=1))
    torch.manual_seed(0)
    portable = LatentPrior(4, 16, portable=True)
    fused = copy.deepcopy(portable)
    fused.portable = False
    previous = torch.randn(3, 5, 4)
    state = portable.initial_state(3)
    enabled = torch.backends.mkldnn.enabled
    torch.testing.assert_close(portable(previous, state)[0].mean, fused(previous, state)[0].mean)
    # The switch holds inside the prior only: the caller's oneDNN setting is as it was.
    assert torch.backends.mkldnn.enabled == enabled


@pytest.mark.parametrize("pool", ["mean", "attention"])
def test_within_episode_filter_fuses_the_prior_with_the_partial_episode(pool):
    config = LILACConfig(hidden=[16], latent_dim=3, encoder_hidden=[8], decoder_hidden=[8], prior_hidden=8,
                         random_steps=0, filter_within_episode=True, filter_every=2, encoder_pool=pool)
    agent = LILACAgent(_space(3), _space(2), config, 0)
    agent.begin_episode(np.zeros(3), {})
    prior = agent.episode_prior
    torch.testing.assert_close(agent.z_act, prior.mean)
    rng = np.random.default_rng(0)
    for step in range(1, 6):
        agent.record(rng.normal(size=3), rng.normal(size=2), float(rng.normal()), rng.normal(size=3),
                     False, False, {})
        seen = step - step % 2               # the latent moves every filter_every transitions
        if seen:
            arrays = {k: torch.as_tensor(v[:seen]) for k, v in agent.recorder.arrays().items()}
            rows, _ = transition_rows(arrays["obs"], arrays["action"], arrays["reward"], arrays["next_obs"])
            with torch.no_grad():
                partial = agent.encoder(agent.scales.transition(rows).unsqueeze(0), torch.ones(1, seen))
            torch.testing.assert_close(agent.z_act, product(prior, partial).mean)
        else:
            torch.testing.assert_close(agent.z_act, prior.mean)


def test_lilac_waits_for_burn_in_and_window_before_updating():
    config = LILACConfig(hidden=[16], latent_dim=3, encoder_hidden=[8], decoder_hidden=[8], prior_hidden=8,
                         random_steps=0, learning_starts=0, window_length=2, episode_windows=2, batch_size=8,
                         prior_burn_in=3)
    agent = LILACAgent(_space(3), _space(2), config, 0)
    for episode in range(1, 8):
        agent.begin_episode(np.zeros(3), {})
        for _ in range(4):
            agent.record(np.zeros(3), agent.act(np.zeros(3, np.float32)), 0.0, np.zeros(3), False, False, {})
        metrics = agent.end_episode(episode)
        # burn-in 3 + window 2 + the episode before = 6 stored episodes before the first update
        assert bool(metrics) == (episode >= 6), episode
    assert np.isfinite(metrics["kl"])


@pytest.mark.parametrize("decode_context", [False, True], ids=["sac-batch", "context"])
def test_decoder_loss_covers_the_transitions_it_names(decode_context):
    config = LILACConfig(hidden=[16], latent_dim=3, encoder_hidden=[8], decoder_hidden=[8], prior_hidden=8,
                         decode_context=decode_context)
    agent = LILACAgent(_space(3), _space(2), config, 0)
    torch.manual_seed(0)
    transitions, targets = torch.randn(2, 5, 3 + 2 + 1 + 3), torch.randn(2, 5, 4)
    mask = torch.tensor([[1.0] * 5, [1.0] * 3 + [0.0] * 2])
    z = torch.randn(2, 3)
    pick = torch.tensor([0, 6, 7])
    batch = SimpleNamespace(mask=mask)
    rl = RLEpisodes(EncodedEpisodes(batch, transitions, targets, posterior=None, z=z), latents=z,
                    eligible=torch.ones(2))

    def nll(episode, step):
        return agent.decoder.negative_log_likelihood(
            agent.scales.decoder_input(transitions[episode, step]), z[episode],
            agent.scales.target(targets[episode, step]))

    if decode_context:
        # Every valid context transition with its own episode's z; the padding counts for nothing.
        expected = torch.stack([nll(e, t) for e in range(2) for t in range(5) if mask[e, t]]).mean()
    else:
        expected = torch.stack([nll(int(p) // 5, int(p) % 5) for p in pick]).mean()
    step = {"row": pick, "episode": pick // 5}
    torch.testing.assert_close(agent.decoder_loss(rl, step), expected)


#: A small LILAC that only acts (no update before 10,000 steps) unless a test calls update().
ACTING_LILAC = dict(hidden=[16], latent_dim=3, encoder_hidden=[8], decoder_hidden=[8], prior_hidden=8,
                    random_steps=0, learning_starts=10_000, episode_windows=2)


def _lived_agent(episodes: int, steps: int, observe, reward=lambda rng: 0.0, **config) -> LILACAgent:
    """A LILAC agent that has played and stored ``episodes`` episodes of ``steps`` steps, observing
    ``observe(episode, step, rng)`` (and that observation again as the next one)."""
    agent = LILACAgent(_space(3), _space(2), LILACConfig(**{**ACTING_LILAC, **config}), 0)
    rng = np.random.default_rng(0)
    for episode in range(1, episodes + 1):
        agent.begin_episode(np.zeros(3), {})
        for step in range(steps):
            obs = observe(episode, step, rng)
            agent.record(obs, agent.act(obs), reward(rng), obs, False, False, {})
        agent.end_episode(episode)
    return agent


@pytest.mark.parametrize("train_latent", ["sample", "mean", "prior"])
def test_rl_latent_is_the_posterior_sample_or_its_mean(train_latent):
    agent = _lived_agent(4, 4, lambda episode, step, rng: rng.normal(size=3), lambda rng: float(rng.normal()),
                         window_length=2, batch_size=8, train_latent=train_latent, rl_episodes=0)
    latents = []
    for noise_seed in (1, 2):
        # The same agent, windows and transitions; only the reparameterisation noise differs.
        twin = copy.deepcopy(agent)
        twin.sac.actor_losses = (lambda obs, *a, losses=twin.sac.actor_losses, **k:
                                 latents.append(obs[:, 3:].clone()) or losses(obs, *a, **k))
        torch.manual_seed(noise_seed)
        twin.update()
    assert torch.allclose(latents[0], latents[1]) == (train_latent != "sample")
    with pytest.raises(ValueError, match="train_latent"):
        LILACConfig(train_latent="mode")
    # The prior's mean is what J_Q and J_pi train on only when it is what the policy acted with.
    for acting in ({"act_latent": "sample"}, {"filter_within_episode": True}):
        with pytest.raises(ValueError, match="train_latent='prior' trains on the prior mean"):
            LILACConfig(train_latent="prior", rl_episodes=0, **acting)


@pytest.mark.parametrize("config_cls,field", [(LILACConfig, "prior_burn_in"), (LILACConfig, "context_steps"),
                                              (SACConfig, "batch_size")])
def test_a_count_given_as_a_float_is_refused(config_cls, field):
    with pytest.raises(ValueError, match=f"{field} must be a whole number, got 1.0"):
        config_cls(**{field: 1.0})
    with pytest.raises(ValueError, match=f"{field} must be a whole number, got True"):
        config_cls(**{field: True})


@pytest.mark.parametrize("rl_episodes", [0, 16])
def test_rl_batch_comes_from_the_windows_or_from_uniformly_drawn_episodes(rl_episodes):
    # The episode's number in every observation.
    agent = _lived_agent(30, 4, lambda episode, step, rng: np.array([episode, step, 0.0]),
                         window_length=2, batch_size=64, rl_episodes=rl_episodes)
    seen = []
    losses = agent.sac.actor_losses
    agent.sac.actor_losses = lambda obs, *a, **k: seen.append(obs[:, 0].clone()) or losses(obs, *a, **k)
    agent.update()
    episodes = set(seen[0].tolist())
    # Two windows of three consecutive episodes hold at most six; 16 uniform draws from 30 reach more.
    assert (len(episodes) <= 6) == (rl_episodes == 0), episodes
    with pytest.raises(ValueError, match="rl_episodes"):
        LILACConfig(rl_episodes=-1)
    with pytest.raises(ValueError, match="rl_episodes"):
        LILACConfig(rl_episodes=8, train_latent="prior")


@pytest.mark.parametrize("standardize", [False, True])
def test_actor_and_critic_read_raw_or_standardised_observations(standardize):
    # Centimetres around a far point.
    agent = _lived_agent(3, 6, lambda episode, step, rng: 5.0 + 0.01 * rng.normal(size=3),
                         window_length=1, batch_size=8, standardize_obs=standardize)
    seen = []
    agent.sac.actor.register_forward_hook(lambda module, args, out: seen.append(args[0][0, :3].clone()))
    obs = np.full(3, 5.01, np.float32)
    agent.act(obs)
    stats = agent.scales.transitions
    expected = ((torch.as_tensor(obs) - stats.mean[:3]) / stats.std[:3] if standardize
                else torch.as_tensor(obs))
    torch.testing.assert_close(seen[0], expected)
    losses = agent.sac.actor_losses
    critic_inputs = []
    agent.sac.actor_losses = lambda obs, *a, **k: (critic_inputs.append(obs[:, :3].clone())
                                                   or losses(obs, *a, **k))
    agent.update()
    # Standardised, the stored centimetre-scale observations spread about 1 around 0.
    assert (critic_inputs[0].abs().mean() < 3.0) == standardize


def test_prior_rl_latent_is_the_prediction_from_the_previous_posterior_means():
    config = LILACConfig(hidden=[16], latent_dim=3, encoder_hidden=[8], decoder_hidden=[8], prior_hidden=8,
                         train_latent="prior", prior_burn_in=1, rl_episodes=0)
    agent = LILACAgent(_space(3), _space(2), config, 0)
    windows, span = 2, 4
    torch.manual_seed(0)
    posterior = DiagGaussian(torch.randn(windows * span, 3), torch.randn(windows * span, 3) * 0.1)
    start = (torch.randn(1, windows, 8), torch.randn(1, windows, 8))
    sampled = Windows(EncodedEpisodes(None, None, None, posterior, posterior.rsample()), windows, span,
                      burn_in=1)
    sampled.start = start
    latents, eligible = agent.window_latents(sampled)
    means = posterior.mean.reshape(windows, span, 3)
    for w in range(windows):
        state = (start[0][:, w:w + 1], start[1][:, w:w + 1])
        for j in range(1, span):
            # One LSTM step at a time, as when acting, fed the previous episode's posterior mean.
            prediction, state = agent.prior(means[w, j - 1].reshape(1, 1, 3), state)
            torch.testing.assert_close(latents[w * span + j], prediction.mean[0, 0])
    # Neither the window's first episode nor the burn-in one is drawn for J_Q.
    assert eligible.tolist() == [0, 0, 1, 1] * windows


def test_metric_accumulator_means_each_metric_over_the_steps():
    from lilac.agents.base import MetricAccumulator

    metrics = MetricAccumulator()
    assert metrics.means() == {}
    loss = torch.tensor(2.0, requires_grad=True)
    for step in range(4):
        metrics.add({"loss": loss * step, "alpha": torch.tensor(0.5 + step)})
    assert metrics.means() == pytest.approx({"loss": 3.0, "alpha": 2.0})
    # A metric that only some steps report is the mean over those.
    metrics.add({"alpha": torch.tensor(1.0), "model": torch.tensor(4.0)})
    metrics.add({"alpha": torch.tensor(1.0), "model": torch.tensor(6.0)})
    assert metrics.means() == pytest.approx({"loss": 3.0, "alpha": 10.0 / 6, "model": 5.0})


#: Configurations small enough that every algorithm updates within three 6-step episodes.
TINY = {"sac": dict(hidden=[8], random_steps=0, learning_starts=0, batch_size=4),
        "lilac": dict(hidden=[8], latent_dim=2, encoder_hidden=[4], decoder_hidden=[4], prior_hidden=4,
                      random_steps=0, learning_starts=0, window_length=1, episode_windows=1, batch_size=4),
        "slac": dict(hidden=[8], z1_dim=2, z2_dim=2, encoder_hidden=[4], decoder_hidden=[4], random_steps=0,
                     learning_starts=0, sequence_length=2, model_batch_size=2, batch_size=4,
                     pretrain_steps=2),
        "ppo": dict(hidden=[8], n_steps=6, batch_size=3, n_epochs=1)}


@pytest.mark.parametrize("algo", sorted(TINY))
def test_one_dimensional_observation_and_action_spaces(algo):
    spec = algorithm(algo)
    agent = spec.agent(_space(1), _space(1), spec.config(**TINY[algo]), 0)
    rng = np.random.default_rng(0)
    learned = []
    for episode in range(1, 4):
        obs = rng.normal(size=1).astype(np.float32)
        agent.begin_episode(obs, {})
        for step in range(6):
            action = agent.act(obs)
            assert action.shape == (1,)
            next_obs = rng.normal(size=1).astype(np.float32)
            agent.record(obs, action, float(rng.normal()), next_obs, False, step == 5, {})
            obs = next_obs
        learned.append(agent.end_episode(episode))
    assert learned[-1] and all(np.isfinite(v) for v in learned[-1].values()), learned


def test_acted_latents_are_the_prior_the_policy_acts_with_under_the_current_model():
    agent = _lived_agent(5, 4, lambda episode, step, rng: rng.normal(size=3), lambda rng: float(rng.normal()),
                         window_length=2, batch_size=16, train_latent="acted")
    latents = agent.replayed_latents()
    assert latents.posterior.shape == (5, 3) and latents.prior.mean.shape == (6, 3)
    # Each stored episode's posterior mean is its whole episode's, as acting encodes it.
    for position in range(5):
        batch = agent.replay.gather_episodes([position])
        transitions, _ = transition_rows(batch.obs[0], batch.action[0], batch.reward[0], batch.next_obs[0])
        alone = agent.encoder(agent.scales.transition(transitions).unsqueeze(0), torch.ones(1, 4)).mean[0]
        torch.testing.assert_close(latents.posterior[position], alone)
    # The prior re-run from z = 0 over the posterior means, one step per episode.
    state, previous = agent.prior.initial_state(), torch.zeros(1, 1, 3)
    for position in range(6):
        torch.testing.assert_close(latents.states[0][position], state[0][0, 0])
        prediction, state = agent.prior(previous, state)
        torch.testing.assert_close(latents.prior.mean[position], prediction.mean[0, 0])
        previous = latents.posterior[position:position + 1].unsqueeze(0) if position < 5 else None
    # The coming episode acts with the last prediction; an update's J_Q and J_pi read each transition's own.
    agent.begin_episode(np.zeros(3), {})
    torch.testing.assert_close(agent.z_act[0], latents.prior.mean[-1])
    agent.update_latents = latents
    step = agent.acted_batch()
    torch.testing.assert_close(step["z"], latents.prior.mean[step["episode"]])
    with pytest.raises(ValueError, match="train_latent='acted' trains on the prior mean"):
        LILACConfig(train_latent="acted", act_latent="sample")
    # A mix: each transition reads its episode's posterior mean or its prior mean.
    agent.config.posterior_fraction = 0.5
    step = agent.acted_batch()
    hindsight = torch.isclose(step["z"], latents.posterior[step["episode"]]).all(-1)
    predicted = torch.isclose(step["z"], latents.prior.mean[step["episode"]]).all(-1)
    assert (hindsight | predicted).all() and 0 < hindsight.sum() < len(hindsight)
    for bad in ({"posterior_fraction": 0.5}, {"model_every": 2}):
        with pytest.raises(ValueError, match="needs train_latent='acted'"):
            LILACConfig(**bad)


def test_acted_latents_are_recomputed_when_the_model_changes_and_carried_in_evaluation():
    agent = _lived_agent(4, 4, lambda episode, step, rng: rng.normal(size=3), lambda rng: float(rng.normal()),
                         window_length=2, batch_size=16, train_latent="acted")
    first = agent.replayed_latents()
    assert agent.replayed_latents() is first
    agent.update_latents = first
    agent.update()
    second = agent.replayed_latents()
    assert second is not first and not torch.allclose(second.prior.mean, first.prior.mean)
    # An evaluation changes nothing in the model: each episode carries the prior one step, as training did.
    agent.begin_episode(np.zeros(3), {})
    acted = agent.z_act.clone()
    for _ in range(4):
        agent.observe(np.ones(3), np.zeros(2), 1.0, np.ones(3), False, False, {})
    agent.end_evaluation_episode()
    agent.begin_episode(np.zeros(3), {})
    assert not torch.allclose(agent.z_act, acted)
    assert agent.replayed_latents() is second


def test_frozen_scales_keep_what_the_random_phase_made_of_them():
    for freeze in (False, True):
        agent = _lived_agent(6, 4, lambda episode, step, rng: episode * rng.normal(size=3),
                             freeze_scales=freeze, learning_starts=10, random_steps=10)
        # Episodes 1 to 3 began before step 10; the spread grows with the episode number after them.
        expected = 12 if freeze else 24
        assert round(agent.scales.transitions.stats.count) == expected


def test_a_replay_batch_names_the_episode_of_each_transition():
    agent = _lived_agent(6, 5, lambda episode, step, rng: np.array([episode, step, 0.0]), batch_size=64)
    step = agent.replay.sample_transitions(64, agent.generator, with_episodes=True)
    numbers = agent.replay.episode_numbers(step["episode"].tolist())
    assert step["obs"][:, 0].tolist() == [float(n) for n in numbers]
