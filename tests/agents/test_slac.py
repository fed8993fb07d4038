"""SLAC: the ELBO's KL terms, the prior's inputs, sequence windows, acting histories, the loop."""

import gymnasium as gym
import numpy as np
import pytest
import torch
from torch.distributions import Normal
from torch.distributions import kl_divergence as torch_kl

from lilac.agents.replay import EpisodeReplay
from lilac.agents.slac import LatentModel, SequenceSampler, SLACAgent, SLACConfig
from lilac.presets import resolve_config
from lilac.train import Trainer, train
from tests.runs import point_reach_spec, rows

TINY = dict(z1_dim=3, z2_dim=2, encoder_hidden=[8], decoder_hidden=[8], hidden=[8])
SMALL_SLAC = {"hidden": [16, 16], "random_steps": 50, "learning_starts": 50, "batch_size": 16,
              "model_batch_size": 8, "z1_dim": 4, "z2_dim": 2, "encoder_hidden": [16], "decoder_hidden": [16],
              "sequence_length": 4, "pretrain_steps": 20, "updates_per_step": 0.25}


def _space(dim):
    return gym.spaces.Box(-1.0, 1.0, shape=(dim,), dtype=np.float32)


def _sequence(batch=4, steps=3, obs_dim=2, action_dim=1):
    torch.manual_seed(0)
    return torch.randn(batch, steps + 1, obs_dim), torch.randn(batch, steps, action_dim)


def _constant_output(net, mean, std):
    """Make a ConditionalGaussian output N(mean, std^2) whatever its input."""
    last = net.net[-1]
    with torch.no_grad():
        last.weight.zero_()
        last.bias.copy_(torch.cat([torch.tensor(mean), torch.log(torch.tensor(std))]))


def _normal(dist):
    return Normal(dist.mean, dist.log_std.exp())


def test_kl_terms_match_closed_form_on_a_hand_made_model():
    model = LatentModel(2, 1, SLACConfig(**TINY))
    obs, action = _sequence()
    q_first, q_next, p_next = ([0.5, -1.0, 2.0], [0.3, 0.2, 1.5]), ([0.0, 1.0, -0.5], [1.0, 0.5, 0.8]), \
        ([0.2, 0.0, 0.0], [2.0, 0.25, 1.0])
    _constant_output(model.first_posterior_z1, *q_first)
    _constant_output(model.posterior_z1, *q_next)
    _constant_output(model.prior_z1, *p_next)
    kl = model.kl(model.filter(obs, action), action)
    assert kl.shape == (4, 4)
    first = torch_kl(Normal(torch.tensor(q_first[0]), torch.tensor(q_first[1])), Normal(0.0, 1.0)).sum()
    later = torch_kl(Normal(torch.tensor(q_next[0]), torch.tensor(q_next[1])),
                     Normal(torch.tensor(p_next[0]), torch.tensor(p_next[1]))).sum()
    torch.testing.assert_close(kl[:, 0], first.expand(4))
    torch.testing.assert_close(kl[:, 1:], later.expand(4, 3))


def test_kl_terms_match_closed_form_with_random_weights():
    model = LatentModel(2, 1, SLACConfig(**TINY))
    obs, action = _sequence()
    posterior = model.filter(obs, action)
    kl = model.kl(posterior, action)
    q = _normal(posterior.z1_dist)
    prior = _normal(model.prior_z1(posterior.z2[:, :-1], action))
    expected_first = torch_kl(Normal(q.loc[:, 0], q.scale[:, 0]), Normal(0.0, 1.0)).sum(-1)
    expected_later = torch_kl(Normal(q.loc[:, 1:], q.scale[:, 1:]), prior).sum(-1)
    torch.testing.assert_close(kl[:, 0], expected_first)
    torch.testing.assert_close(kl[:, 1:], expected_later)


def test_fixed_decoder_spread_scores_observations_at_that_spread():
    obs, action = _sequence()
    learned = LatentModel(2, 1, SLACConfig(**TINY, decoder_std=0.0))
    fixed = LatentModel(2, 1, SLACConfig(**TINY, decoder_std=0.05))
    # The fixed decoder computes a mean only; the learned one a mean and a log-std.
    assert fixed.decoder.net[-1].out_features == 2 and learned.decoder.net[-1].out_features == 4
    z = fixed.filter(obs, action).latent
    decoded = fixed.decoder(z)
    torch.testing.assert_close(decoded.log_std, torch.full_like(decoded.mean, np.log(0.05)))
    expected = Normal(decoded.mean, 0.05).log_prob(obs).sum(-1)
    torch.testing.assert_close(decoded.log_prob(obs), expected)
    with pytest.raises(ValueError, match="decoder_std"):
        SLACConfig(decoder_std=-0.1)


def test_prior_at_next_step_is_fed_the_posterior_sample():
    model = LatentModel(2, 1, SLACConfig(**TINY))
    obs, action = _sequence()
    seen = {"posterior": []}

    def record_posterior(module, inputs, output):
        seen["posterior"].append(inputs)

    def record_prior(module, inputs, output):
        seen["prior"] = inputs

    model.posterior_z1.register_forward_hook(record_posterior)
    model.prior_z1.register_forward_hook(record_prior)
    posterior = model.filter(obs, action)
    base = model.kl(posterior, action)
    # The dynamics get the posterior's own z2 samples and the actions, and so does q(z1_{t+1} | x, z2_t, a_t).
    torch.testing.assert_close(seen["prior"][0], posterior.z2[:, :-1])
    torch.testing.assert_close(seen["prior"][1], action)
    for t, inputs in enumerate(seen["posterior"]):
        torch.testing.assert_close(inputs[1], posterior.z2[:, t])
    # Moving the posterior sample at step 1 moves the KL at step 2 only, through the prior's input.
    posterior.z2 = posterior.z2.clone()
    posterior.z2[:, 1] += 1.0
    moved = model.kl(posterior, action)
    assert not torch.allclose(moved[:, 2], base[:, 2])
    torch.testing.assert_close(moved[:, [0, 1, 3]], base[:, [0, 1, 3]])


def _labelled_episode(number, length):
    """obs = (episode, step + 1), so that zero padding and episode membership are visible."""
    steps = np.arange(length, dtype=np.float32)
    return {"obs": np.stack([np.full(length, number), steps + 1], 1),
            "action": np.stack([np.full(length, number), -(steps + 1)], 1),
            "reward": number * 100 + steps, "next_obs": np.stack([np.full(length, number), steps + 2], 1),
            "terminated": (steps == length - 1) * float(number % 2)}


def test_sequences_stay_inside_episodes_and_mask_short_ones():
    K = 4
    replay = EpisodeReplay(25, 2, 2)
    sampler = SequenceSampler(replay, K)
    lengths = {1: 3, 2: 12, 3: 5, 4: 1, 5: 9, 6: 2}
    for number, length in lengths.items():          # the ring wraps and evicts episodes 1-2
        replay.add_episode(number, _labelled_episode(number, length))
        sampler.refresh()
    assert replay.episode_numbers(list(range(replay.num_episodes))) == [3, 4, 5, 6]
    batch = sampler.sample(2000, torch.Generator().manual_seed(0))
    drawn = set()
    for i in range(2000):
        episode = int(batch.obs[i, 0, 0])
        length = lengths[episode]
        valid_steps, valid_obs = int(batch.step_mask[i].sum()), int(batch.obs_mask[i].sum())
        assert valid_steps == min(K, length) and valid_obs == valid_steps + 1
        assert batch.step_mask[i, :valid_steps].all() and not batch.step_mask[i, valid_steps:].any()
        obs = batch.obs[i, :valid_obs]
        assert (obs[:, 0] == episode).all()                              # one episode only
        first = int(obs[0, 1]) - 1
        assert obs[:, 1].tolist() == list(range(first + 1, first + valid_obs + 1))  # consecutive steps
        assert (batch.action[i, :valid_steps, 0] == episode).all()
        step = first + int(batch.position[i])
        assert int(batch.position[i]) < valid_steps
        drawn.add((episode, step))
        assert float(batch.reward[i, batch.position[i]]) == episode * 100 + step
        assert float(batch.terminated[i]) == float(step == length - 1 and episode % 2)
        # The actor's history: K observations and K - 1 actions ending at the step, zeros before the start.
        history_obs = batch.history[i, :2 * K].reshape(K, 2)
        expected = [s + 1 if s >= 0 else 0 for s in range(step - K + 1, step + 1)]
        assert history_obs[:, 1].tolist() == expected
        assert (history_obs[:, 0] == torch.tensor([episode if e else 0 for e in expected])).all()
        history_actions = batch.history[i, 2 * K:].reshape(K - 1, 2)
        assert history_actions[:, 1].tolist() == [-e for e in expected[:-1]]
        next_obs = batch.next_history[i, :2 * K].reshape(K, 2)
        assert next_obs[:, 1].tolist() == [s + 1 if s >= 0 else 0 for s in range(step - K + 2, step + 2)]
    assert drawn == {(e, s) for e in (3, 4, 5, 6) for s in range(lengths[e])}


def test_actor_history_is_the_same_when_acting_and_training():
    config = SLACConfig(**TINY, sequence_length=3, random_steps=0, learning_starts=10_000)
    agent = SLACAgent(_space(2), _space(2), config, 0)
    inputs = []

    def record_input(module, args, output):
        inputs.append(args[0][0].clone())

    agent.sac.actor.register_forward_hook(record_input)
    for number in (1, 2):
        agent.begin_episode(np.zeros(2), {})
        inputs.clear()
        episode = _labelled_episode(number, 5)
        for t in range(5):
            agent.act(episode["obs"][t])
            agent.record(episode["obs"][t], episode["action"][t], episode["reward"][t],
                         episode["next_obs"][t], False, t == 4, {})
        agent.end_episode(number)
    # The second episode's first input forgot the first episode: only its own first observation.
    torch.testing.assert_close(inputs[0], torch.tensor([0, 0, 0, 0, 2, 1, 0, 0, 0, 0.0]))
    batch = agent.sampler.sample(200, torch.Generator().manual_seed(0))
    for i in range(200):
        if batch.history[i, 4] == 2:
            step = int(batch.history[i, 5]) - 1
            torch.testing.assert_close(batch.history[i], inputs[step])
            if step + 1 < 5:
                torch.testing.assert_close(batch.next_history[i], inputs[step + 1])


def test_shortened_actor_history_reads_the_newest_observations_only():
    config = SLACConfig(**TINY, sequence_length=4, actor_history=2, random_steps=0, learning_starts=10_000)
    agent = SLACAgent(_space(2), _space(1), config, 0)
    assert agent.sac.actor.net[0].in_features == 2 * 2 + 1
    agent.begin_episode(np.zeros(2), {})
    episode = _labelled_episode(1, 6)
    for t in range(6):
        agent.act(episode["obs"][t])
        agent.record(episode["obs"][t], episode["action"][t, :1], episode["reward"][t],
                     episode["next_obs"][t], False, t == 5, {})
    agent.end_episode(1)
    batch = agent.sampler.sample(50, torch.Generator().manual_seed(0))
    assert batch.obs.shape[1] == 4 + 1                  # the model's windows keep their K
    for i in range(50):
        step = int(batch.history[i, 3]) - 1             # the newest observation's step label
        previous = episode["obs"][step - 1] if step > 0 else np.zeros(2)
        torch.testing.assert_close(batch.history[i, :2], torch.as_tensor(previous, dtype=torch.float32))
    current_only = SLACAgent(_space(2), _space(1), SLACConfig(**TINY, actor_history=1), 0)
    assert current_only.sac.actor.net[0].in_features == 2
    with pytest.raises(ValueError, match="actor_history"):
        SLACConfig(sequence_length=4, actor_history=5)


def test_pretrains_once_then_updates_model_and_sac_together():
    config = SLACConfig(**TINY, sequence_length=3, random_steps=0, learning_starts=8, batch_size=8,
                        model_batch_size=4, pretrain_steps=5)
    agent = SLACAgent(_space(2), _space(2), config, 0)
    prior_before = [p.clone() for p in agent.model.prior_z1.parameters()]
    logs = []
    for number in (1, 2, 3):
        agent.begin_episode(np.zeros(2), {})
        for _ in range(6):
            obs = np.random.default_rng(number).normal(size=2)
            agent.record(obs, agent.act(obs), 0.5, obs + 0.1, False, False, {})
        logs.append(agent.end_episode(number))
    assert logs[0] == {}
    assert {"pretrain_model_loss", "critic_loss", "model_loss", "kl", "alpha"} <= set(logs[1])
    assert "pretrain_model_loss" not in logs[2] and agent.pretrained
    assert agent.gradient_steps == 4 + 6
    assert all(np.isfinite(v) for log in logs for v in log.values())
    assert not all(torch.equal(a, b) for a, b in zip(prior_before, agent.model.prior_z1.parameters()))


def test_filter_on_means_is_noiseless_and_conditions_on_its_means():
    model = LatentModel(2, 1, SLACConfig(**TINY))
    obs, action = _sequence()
    torch.manual_seed(1)
    first = model.filter(obs, action, sample=False)
    torch.manual_seed(2)
    second = model.filter(obs, action, sample=False)
    assert torch.equal(first.latent, second.latent)
    assert torch.equal(first.z1, first.z1_dist.mean)
    # Each step's z2 is the dynamics' mean given the previous step's means.
    z2_next = model.z2(first.z1[:, 1], first.z2[:, 0], action[:, 0]).mean
    assert torch.allclose(first.z2[:, 1], z2_next)
    sampled = model.filter(obs, action)
    assert not torch.equal(sampled.z1, sampled.z1_dist.mean)
    with pytest.raises(ValueError, match="critic_latent"):
        SLACConfig(critic_latent="mode")


def test_model_updates_every_n_gradient_steps_while_sac_updates_every_step():
    config = SLACConfig(**TINY, sequence_length=3, random_steps=0, learning_starts=8, batch_size=8,
                        model_batch_size=4, pretrain_steps=2, model_update_every=3, updates_per_step=0)
    agent = SLACAgent(_space(2), _space(2), config, 0)
    for number in (1, 2):
        agent.begin_episode(np.zeros(2), {})
        for _ in range(6):
            obs = np.random.default_rng(number).normal(size=2)
            agent.record(obs, agent.act(obs), 0.5, obs + 0.1, False, False, {})
        agent.end_episode(number)
    agent.pretrain()
    model_changed, actor_changed = [], []
    for _ in range(6):
        model_before = [p.clone() for p in agent.model.parameters()]
        actor_before = [p.clone() for p in agent.sac.actor.parameters()]
        steps_before = agent.gradient_steps
        losses = agent.update()
        assert torch.isfinite(losses["model_loss"])
        model_changed.append((steps_before % 3 == 0,
                              not all(torch.equal(a, b)
                                      for a, b in zip(model_before, agent.model.parameters()))))
        actor_changed.append(not all(torch.equal(a, b)
                                     for a, b in zip(actor_before, agent.sac.actor.parameters())))
    assert all(due == changed for due, changed in model_changed)
    assert sum(due for due, _ in model_changed) == 2
    assert all(actor_changed)
    with pytest.raises(ValueError, match="model_update_every"):
        SLACConfig(model_update_every=0)


def test_model_reads_observations_in_the_units_of_the_pretraining_data():
    config = SLACConfig(**TINY, sequence_length=3, random_steps=0, learning_starts=8, batch_size=8,
                        model_batch_size=4, pretrain_steps=1)
    agent = SLACAgent(_space(2), _space(2), config, 0)
    rng = np.random.default_rng(0)
    for number in (1, 2):
        agent.begin_episode(np.zeros(2), {})
        for _ in range(6):
            # Centimetre-scale positions around an offset, and one constant dimension.
            obs = np.array([5.0 + 0.01 * rng.normal(), 3.0])
            agent.record(obs, agent.act(obs), 0.5, obs, False, False, {})
        agent.end_episode(number)
    stored = agent.replay.stored("obs")
    assert stored.shape == (12, 2)
    torch.testing.assert_close(agent.model.obs_mean, stored.mean(0))
    torch.testing.assert_close(agent.model.obs_std, stored.std(0, unbiased=False).clamp(min=1e-3))
    # The same weights filtering raw observations in these units, or standardised ones in unit units.
    obs, action = torch.randn(4, 4, 2) * agent.model.obs_std + agent.model.obs_mean, torch.randn(4, 3, 2)
    unit = LatentModel(2, 2, config)
    unit.load_state_dict({**agent.model.state_dict(), "obs_mean": torch.zeros(2), "obs_std": torch.ones(2)})
    torch.manual_seed(1)
    scaled = agent.model.filter(obs, action)
    torch.manual_seed(1)
    plain = unit.filter((obs - agent.model.obs_mean) / agent.model.obs_std, action)
    torch.testing.assert_close(scaled.latent, plain.latent)
    raw = SLACAgent(_space(2), _space(2),
                    SLACConfig(**{**config.__dict__, "standardize_obs": False}), 0)
    raw.replay, raw.sampler.replay = agent.replay, agent.replay
    raw.sampler.refresh()
    raw.pretrain()
    assert torch.equal(raw.model.obs_mean, torch.zeros(2)) and torch.equal(raw.model.obs_std, torch.ones(2))


def test_presets_give_appendix_b_sizes():
    sawyer = resolve_config("lilac/SawyerReach-v0", "slac")
    assert (sawyer.z1_dim, sawyer.z2_dim, sawyer.hidden) == (16, 8, [256] * 3)
    assert sawyer.encoder_hidden == sawyer.decoder_hidden == [64, 64]
    cheetah = resolve_config("lilac/HalfCheetahVel-v0", "slac")
    assert (cheetah.z1_dim, cheetah.z2_dim, cheetah.hidden) == (64, 32, [256, 256])
    assert cheetah.encoder_hidden == cheetah.decoder_hidden == [512]
    assert resolve_config("lilac/MinitaurMass-v0", "slac").encoder_hidden == [512, 512]
    assert resolve_config("lilac/OpenWorld-v0", "slac").z1_dim == 16
    with pytest.raises(ValueError, match="sequence_length"):
        SLACConfig(sequence_length=0)


# -- through the training loop ------------------------------------------------------------------

def small_spec(tmp_path, name, **kwargs):
    return point_reach_spec(tmp_path, "slac", name, SMALL_SLAC, total_steps=250, **kwargs)


def test_smoke_and_same_seed_same_rows(tmp_path):
    trainer = Trainer.start(small_spec(tmp_path, "a"))
    trainer.run()
    first = rows(trainer.out)
    assert len(first) == 10 and int(first[-1]["env_steps"]) == 250
    assert trainer.agent.pretrained and trainer.agent.gradient_steps == 50
    assert all(np.isfinite(float(r["return"])) for r in first)
    assert rows(train(small_spec(tmp_path, "b"))) == first
    assert rows(train(small_spec(tmp_path, "c", seed=4))) != first


def test_resume_reproduces_uninterrupted_run(tmp_path):
    whole = rows(train(small_spec(tmp_path, "whole")))
    # The first stop falls before learning starts, the second after pretraining.
    spec = small_spec(tmp_path, "split", stop_after_episodes=1)
    train(spec)
    spec.stop_after_episodes = 4
    train(spec, resume=True)
    assert len(rows(spec.out)) == 5
    spec.stop_after_episodes = None
    train(spec, resume=True)
    assert rows(spec.out) == whole
