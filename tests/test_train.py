"""The lifelong loop: outputs, determinism, exact resume, refusals."""

import dataclasses
import errno
import json
import os

import pytest
import torch

import lilac.io
from lilac.checkpoint import CHECKPOINT_NAME, read_checkpoint, write_checkpoint
from lilac.presets import resolve_config
from lilac.runconfig import RunError, config_fingerprint
from lilac.train import NonFiniteLossError, Trainer, train
from tests.runs import point_reach_spec, rows, tiny_overrides

SMALL = {"hidden": [16, 16], "random_steps": 50, "learning_starts": 50, "batch_size": 16}
SMALL_LILAC = {**SMALL, "latent_dim": 3, "encoder_hidden": [16], "decoder_hidden": [16], "prior_hidden": 8,
               "episode_windows": 2, "window_length": 2, "prior_burn_in": 1, "beta1": "step:50:0:1",
               "beta2": "ramp:50:0:1e-3:1"}


def small_spec(tmp_path, algo="lilac", name="run", **kwargs):
    overrides = kwargs.pop("overrides", SMALL_LILAC if algo == "lilac" else SMALL)
    return point_reach_spec(tmp_path, algo, name, overrides, **kwargs)


def stopped_run(tmp_path, algo):
    """The rows of an uninterrupted run, and the spec of the same run stopped after 5 episodes (set to
    run to the end when resumed)."""
    whole = rows(train(small_spec(tmp_path, algo, "whole")))
    spec = small_spec(tmp_path, algo, "stopped", stop_after_episodes=5)
    train(spec)
    spec.stop_after_episodes = None
    return whole, spec


def test_outputs(tmp_path):
    folder = train(small_spec(tmp_path, tensorboard=True))
    config = json.loads((folder / "config.json").read_text())
    assert config["hyperparameters"]["latent_dim"] == 3 and config["seed"] == 3
    assert config["versions"]["torch"]
    table = rows(folder)
    assert len(table) == 12
    assert {"episode", "env_steps", "return", "task_goal_0", "prior_mean_0"} <= set(table[0])
    # What tells a LILAC run's latents leaving the region they were trained on, and its inputs' units moving.
    diagnostics = ("prior_norm", "posterior_norm", "prior_posterior_distance", "observation_spread",
                   "transition_spread", "target_spread")
    assert all(float(table[-1][name]) >= 0 for name in diagnostics)
    assert [int(r["episode"]) for r in table] == list(range(1, 13))
    assert int(table[-1]["env_steps"]) == 300
    assert (folder / CHECKPOINT_NAME).exists()
    assert any((folder / "tb").iterdir())


@pytest.mark.parametrize("algo", ["lilac", "sac"])
def test_same_seed_same_rows(tmp_path, algo):
    first = rows(train(small_spec(tmp_path, algo, "a")))
    second = rows(train(small_spec(tmp_path, algo, "b")))
    assert first == second
    other = rows(train(small_spec(tmp_path, algo, "c", seed=4)))
    assert other != first


@pytest.mark.parametrize("algo", ["lilac", "sac", "oracle"])
def test_resume_reproduces_uninterrupted_run(tmp_path, algo):
    whole = rows(train(small_spec(tmp_path, algo, "whole")))
    # Stop after 5 episodes (a checkpoint at the boundary), append a stray row as a crash mid-episode
    # would leave none; resume and finish.
    spec = small_spec(tmp_path, algo, "split", stop_after_episodes=5)
    train(spec)
    assert len(rows(spec.out)) == 5
    spec.stop_after_episodes = 3
    train(spec, resume=True)
    assert len(rows(spec.out)) == 8
    spec.stop_after_episodes = None
    train(spec, resume=True)
    assert rows(spec.out) == whole


def test_a_lilac_on_acted_latents_resumes_exactly(tmp_path):
    # The replay's latents are not checkpointed: the resumed run recomputes them from the same weights,
    # scales and episodes, to the same rows.
    acted = {**SMALL_LILAC, "train_latent": "acted", "freeze_scales": True, "model_every": 3,
             "posterior_fraction": 0.5}
    whole = rows(train(small_spec(tmp_path, name="whole", overrides=acted)))
    spec = small_spec(tmp_path, name="split", overrides=acted, stop_after_episodes=5)
    train(spec)
    spec.stop_after_episodes = None
    train(spec, resume=True)
    assert rows(spec.out) == whole
    assert whole != rows(train(small_spec(tmp_path, name="mean")))


def test_resume_keeps_the_runs_own_settings(tmp_path):
    whole, spec = stopped_run(tmp_path, "lilac")
    spec.overrides, spec.env_kwargs = {}, {}
    train(spec, resume=True)
    assert rows(spec.out) == whole


def test_resume_as_another_algorithm_or_seed_names_the_runs_own(tmp_path):
    spec = small_spec(tmp_path, "sac", total_steps=50)
    train(spec)
    for algo, seed in (("lilac", 3), ("sac", 4)):
        other = small_spec(tmp_path, algo, total_steps=100, overrides={}, seed=seed)
        with pytest.raises(RunError, match="holds the run of sac on lilac/PointReach-v0 with seed 3"):
            train(other, resume=True)


def test_resume_merges_the_environment_arguments_it_is_given(tmp_path):
    spec = small_spec(tmp_path, "sac", total_steps=50, env_kwargs={"episode_steps": 25, "rate": 0.3})
    train(spec)
    spec.total_steps, spec.env_kwargs = 100, {"rate": 0.3}
    train(spec, resume=True)
    spec.total_steps, spec.env_kwargs = 150, {"rate": 0.4}
    with pytest.raises(RunError, match="rate"):
        train(spec, resume=True)


def test_resume_rewinds_rows_written_after_the_checkpoint(tmp_path):
    whole, spec = stopped_run(tmp_path, "sac")
    with open(spec.out / "episodes.csv", "a") as handle:
        handle.write("6,150,-1.0,25,6,0,0,0.2,1.0\n")      # a row the crash left after the checkpoint
    train(spec, resume=True)
    assert rows(spec.out) == whole


def test_existing_run_needs_resume(tmp_path):
    spec = small_spec(tmp_path, "sac", total_steps=50)
    train(spec)
    with pytest.raises(RunError, match="--resume"):
        train(spec)


@pytest.mark.parametrize("damage,message", [("cut", "corrupt or truncated"),
                                            ("flip", "do not match their digest")])
def test_damaged_checkpoint_is_refused(tmp_path, damage, message):
    spec = small_spec(tmp_path, "sac", total_steps=50)
    train(spec)
    checkpoint = spec.out / CHECKPOINT_NAME
    data = bytearray(checkpoint.read_bytes())
    if damage == "cut":
        del data[len(data) // 2:]
    else:
        data[len(data) // 3] ^= 0xFF      # inside the payload: the zip file alone would still load
    checkpoint.write_bytes(bytes(data))
    spec.total_steps = 100
    with pytest.raises(RunError, match=message):
        train(spec, resume=True)


def test_checkpoint_written_before_its_digest_resumes(tmp_path):
    whole, spec = stopped_run(tmp_path, "sac")
    state = read_checkpoint(spec.out / CHECKPOINT_NAME)
    del state["csv_sha256"]
    torch.save(state, spec.out / CHECKPOINT_NAME)      # the bare payload earlier versions wrote
    train(spec, resume=True)
    assert rows(spec.out) == whole


def test_checkpoint_without_the_state_a_run_needs_is_refused(tmp_path):
    spec = small_spec(tmp_path, "sac", total_steps=50)
    train(spec)
    state = read_checkpoint(spec.out / CHECKPOINT_NAME)
    del state["agent"]["model"]
    write_checkpoint(spec.out / CHECKPOINT_NAME, state)
    spec.total_steps = 100
    with pytest.raises(RunError, match="does not hold the state"):
        train(spec, resume=True)


@pytest.mark.parametrize("damage", ["cut", "edit"])
def test_log_that_lost_or_changed_rows_is_refused(tmp_path, damage):
    _, spec = stopped_run(tmp_path, "sac")
    log = spec.out / "episodes.csv"
    data = log.read_bytes()
    log.write_bytes(data[: len(data) // 2] if damage == "cut" else data.replace(b"-", b"+", 1))
    with pytest.raises(RunError, match="missing" if damage == "cut" else "digest"):
        train(spec, resume=True)


@pytest.mark.parametrize("env_id,env_kwargs,message", [
    ("lilac/PointReach-v0", {"episode_steps": 25, "colour": "red"}, "cannot make"),
    # A task the schedule gives but the simulator refuses (steps longer than the Open World's sensing).
    ("lilac/OpenWorld-v0",
     {"schedule": {"kind": "constant", "values": {"wind": [0, 0], "action_scale": 5.0}}},
     "refused its first task"),
])
def test_failed_start_leaves_no_run_behind(tmp_path, env_id, env_kwargs, message):
    spec = small_spec(tmp_path, "sac", env_id=env_id, env_kwargs=env_kwargs)
    with pytest.raises(RunError, match=message):
        train(spec)
    assert not (spec.out / "config.json").exists()
    spec.env_kwargs = {"episode_steps": 25} if env_id == "lilac/PointReach-v0" else {}
    spec.total_steps = 50
    train(spec)


def test_mismatched_resume_is_refused(tmp_path):
    spec = small_spec(tmp_path, "sac", total_steps=50)
    train(spec)
    spec.overrides = {**SMALL, "batch_size": 32}
    with pytest.raises(RunError, match="different .*batch_size: 16 -> 32"):
        train(spec, resume=True)


def test_run_older_than_a_hyperparameter_resumes_with_its_default(tmp_path):
    whole, spec = stopped_run(tmp_path, "lilac")
    # As a version without ``encoder_pool_hidden`` (and before ``config_version``) would have written it (its
    # default, [], is the old behaviour), with the checkpoint fingerprinted by that configuration.
    stored = json.loads((spec.out / "config.json").read_text())
    del stored["hyperparameters"]["encoder_pool_hidden"], stored["config_version"]
    (spec.out / "config.json").write_text(json.dumps(stored))
    checkpoint = read_checkpoint(spec.out / CHECKPOINT_NAME)
    checkpoint["fingerprint"] = config_fingerprint(stored)
    write_checkpoint(spec.out / CHECKPOINT_NAME, checkpoint)
    train(spec, resume=True)
    assert rows(spec.out) == whole
    spec.overrides = {**SMALL_LILAC, "encoder_pool_hidden": [8]}
    with pytest.raises(RunError, match=r"different .*encoder_pool_hidden: \[\] -> \[8\]"):
        train(spec, resume=True)


def test_non_finite_loss_stops_and_keeps_checkpoint(tmp_path):
    spec = small_spec(tmp_path, "sac", total_steps=200,
                      overrides={**SMALL, "lr_critic": 1e30, "lr_actor": 1e30}, checkpoint_interval_s=0.0)
    with pytest.raises(NonFiniteLossError, match="non-finite"):
        train(spec)
    assert (spec.out / CHECKPOINT_NAME).exists()


def test_non_finite_parameters_stop_before_a_checkpoint(tmp_path, monkeypatch):
    from lilac.agents.sac import SACAgent

    step = SACAgent.update

    def update_then_break_a_weight(agent):
        losses = step(agent)
        with torch.no_grad():
            next(agent.model.critic.parameters()).view(-1)[0] = float("inf")
        return losses

    spec = small_spec(tmp_path, "sac", checkpoint_interval_s=0.0)
    monkeypatch.setattr(SACAgent, "update", update_then_break_a_weight)
    with pytest.raises(NonFiniteLossError, match="network parameters"):
        train(spec)
    state = read_checkpoint(spec.out / CHECKPOINT_NAME)["agent"]["model"]
    assert all(torch.isfinite(t).all() for t in state.values())


def test_matmul_precision_holds_for_the_run_only(tmp_path, monkeypatch):
    from lilac.agents.networks import TanhGaussianActor

    seen = []
    original = TanhGaussianActor.forward

    def forward(self, *args, **kwargs):
        seen.append(torch.get_float32_matmul_precision())
        return original(self, *args, **kwargs)

    # The actor runs when acting and in every update.
    monkeypatch.setattr(TanhGaussianActor, "forward", forward)
    torch.set_float32_matmul_precision("high")
    try:
        folder = train(small_spec(tmp_path, "sac", overrides={**SMALL, "matmul_precision": "medium"}))
        assert len(seen) > 300 and set(seen) == {"medium"}
        assert torch.get_float32_matmul_precision() == "high"
    finally:
        torch.set_float32_matmul_precision("highest")
    assert json.loads((folder / "config.json").read_text())["hyperparameters"]["matmul_precision"] == "medium"
    for algo in ("lilac", "ppo"):
        with pytest.raises(ValueError, match="matmul_precision must be one of"):
            resolve_config("lilac/PointReach-v0", algo, {"matmul_precision": "low"})


@pytest.mark.parametrize("field,value,message", [
    ("env_id", "lilac/Nope-v0", "unknown environment"),
    ("algo", "dqn", "unknown algorithm"),
    ("total_steps", -5, "positive"),
])
def test_bad_spec(tmp_path, field, value, message):
    spec = small_spec(tmp_path, "sac")
    setattr(spec, field, value)
    with pytest.raises((RunError, ValueError), match=message):
        train(spec)


def test_a_full_disk_keeps_the_last_checkpoint_and_leaves_no_temporary_file(tmp_path, monkeypatch):
    """A checkpoint write that fails (ENOSPC) removes its temporary file, names the file, the bytes and the
    intact last checkpoint, and --resume after freeing space continues to the uninterrupted rows."""
    whole = point_reach_spec(tmp_path, "sac", "whole", tiny_overrides("sac"), total_steps=300)
    train(whole)
    spec = point_reach_spec(tmp_path, "sac", "full", tiny_overrides("sac"), total_steps=300,
                            checkpoint_interval_s=0)
    Trainer.start(dataclasses.replace(spec, stop_after_episodes=4)).run()
    real_fsync = lilac.io.os.fsync

    def disk_full(fd):
        real_fsync(fd)
        if os.readlink(f"/proc/self/fd/{fd}").endswith(
                f".checkpoint.pt.{os.getpid()}.tmp"):  # the log still syncs
            raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(lilac.io.os, "fsync", disk_full)
    with pytest.raises(RunError) as error:
        train(spec, resume=True)
    message = str(error.value)
    assert f"cannot write {spec.out / 'checkpoint.pt'}" in message and \
        "bytes): No space left on device" in message
    assert "the last checkpoint" in message and "is intact" in message
    assert not list(spec.out.glob(".checkpoint.pt*.tmp"))
    monkeypatch.setattr(lilac.io.os, "fsync", real_fsync)
    train(spec, resume=True)
    assert rows(spec.out) == rows(whole.out)


def test_the_device_is_chosen_recorded_and_not_part_of_the_run(tmp_path, capsys):
    """`--device auto` is the CPU here and gives the CPU's rows; `--device cuda` without a GPU is refused
    in one line; a resume may name another device than the run started on."""
    from lilac.checkpoint import on_device
    from lilac.cli import main

    plain = point_reach_spec(tmp_path, "sac", "plain", tiny_overrides("sac"))
    train(plain)
    auto = dataclasses.replace(plain, out=tmp_path / "auto", device="auto", stop_after_episodes=5)
    train(auto)
    train(dataclasses.replace(auto, device="cpu", stop_after_episodes=None), resume=True)
    assert rows(auto.out) == rows(plain.out)
    expected = "cuda" if torch.cuda.is_available() else "cpu"
    assert json.loads((auto.out / "config.json").read_text())["device"] == expected
    if not torch.cuda.is_available():
        assert main(["train", "lilac/PointReach-v0", "--device", "cuda", "--out", str(tmp_path / "gpu")]) == 2
        message = capsys.readouterr().err
        assert message.count("\n") == 1 and "sees no CUDA GPU" in message
        assert not (tmp_path / "gpu/config.json").exists()
    state = {"weights": torch.ones(2), "generator": torch.Generator().get_state(), "steps": [torch.zeros(1)]}
    moved = on_device(state, "cpu")
    assert moved["generator"].dtype == torch.uint8 and torch.equal(moved["weights"], state["weights"])
