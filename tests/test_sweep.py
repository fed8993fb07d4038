"""`lilac sweep`: cells trained as ordinary runs, skipped when done, resumed when interrupted, failures kept
apart, and the same rows from the local pool and from Ray."""

import json
import os
import signal
import subprocess
import sys
import time

import pytest

from lilac.cli import main
from lilac.experiments import parse_experiment
from lilac.runconfig import RunSpec
from lilac.sweep import SweepError, SweepOptions, steps_logged, sweep
from lilac.train import train
from tests.runs import rows, tiny_overrides


def inline(table):
    """A TOML inline table of scalars and lists (JSON's spelling of those is TOML's)."""
    return "{" + ", ".join(f"{k} = {json.dumps(v)}" for k, v in table.items()) + "}"


def write_grid(tmp_path, methods=("sac", "lilac"), seeds=(0, 1), steps=200, extra=""):
    text = [f"seeds = {list(seeds)}", "[environments.reach]", 'id = "lilac/PointReach-v0"',
            "kwargs = { episode_steps = 25 }", f"steps = {{ quick = {steps} }}"]
    for algo in methods:
        text += [f"[methods.{algo}]", f'algo = "{algo}"', f"overrides = {inline(tiny_overrides(algo))}"]
    path = tmp_path / "grid.toml"
    path.write_text("\n".join(text) + "\n" + extra)
    return path


def grid(tmp_path, **kwargs):
    import tomllib

    path = write_grid(tmp_path, **kwargs)
    return parse_experiment(tomllib.loads(path.read_text()), path)


def by_hand(tmp_path, algo, seed, steps=200, name="hand"):
    out = tmp_path / name / f"{algo}-s{seed}"
    train(RunSpec(env_id="lilac/PointReach-v0", algo=algo, seed=seed, total_steps=steps, out=out,
                  env_kwargs={"episode_steps": 25}, overrides=tiny_overrides(algo), progress=False))
    return out


def test_a_sweep_trains_each_cell_as_the_same_run_as_by_hand(tmp_path):
    experiment = grid(tmp_path, methods=("sac",), seeds=(0, 1))
    states = sweep(experiment, SweepOptions(out=tmp_path / "grid", jobs=2))
    assert states == {"reach/sac/s0": "done", "reach/sac/s1": "done"}
    for seed in (0, 1):
        assert rows(tmp_path / "grid/reach/sac" / f"s{seed}") == rows(by_hand(tmp_path, "sac", seed))
    record = json.loads((tmp_path / "grid/sweep.json").read_text())
    cell = record["cells"]["reach/sac/s0"]
    assert cell["state"] == "done" and cell["steps"] == 200 and cell["wall_time_s"] > 0
    assert cell["command"].startswith("lilac train lilac/PointReach-v0 --algo sac --seed 0")


def test_done_cells_are_skipped_even_without_a_checkpoint(tmp_path, capsys):
    experiment = grid(tmp_path, methods=("sac",), seeds=(0,))
    sweep(experiment, SweepOptions(out=tmp_path / "grid", jobs=1))
    folder = tmp_path / "grid/reach/sac/s0"
    (folder / "checkpoint.pt").unlink()  # as a committed cell: config.json and episodes.csv alone
    before = (folder / "episodes.csv").read_bytes()
    assert sweep(experiment, SweepOptions(out=tmp_path / "grid", jobs=1)) == {"reach/sac/s0": "done"}
    assert (folder / "episodes.csv").read_bytes() == before and not (folder / "checkpoint.pt").exists()
    record = json.loads((tmp_path / "grid/sweep.json").read_text())["cells"]["reach/sac/s0"]
    assert record["state"] == "done" and record["command"].startswith("lilac train lilac/PointReach-v0")
    assert main(["sweep", str(write_grid(tmp_path, methods=("sac",), seeds=(0,))),
                 "--out", str(tmp_path / "grid"), "--dry-run"]) == 0
    assert "reach/sac/s0 [done]" in capsys.readouterr().out


def test_an_interrupted_cell_resumes_to_the_uninterrupted_rows(tmp_path):
    experiment = grid(tmp_path, methods=("lilac",), seeds=(0,))
    folder = tmp_path / "grid/reach/lilac/s0"
    cell = experiment.cells()[0]
    train(RunSpec(env_id=cell.env_id, algo=cell.algo, seed=0, total_steps=200, out=folder,
                  env_kwargs=dict(cell.env_kwargs), overrides=dict(cell.overrides), progress=False,
                  stop_after_episodes=3))
    assert 0 < steps_logged(folder) < 200
    assert sweep(experiment, SweepOptions(out=tmp_path / "grid", jobs=1)) == {"reach/lilac/s0": "done"}
    assert rows(folder) == rows(by_hand(tmp_path, "lilac", 0))


def test_a_failing_cell_is_recorded_and_the_others_go_on(tmp_path):
    experiment = grid(tmp_path, methods=("sac",), seeds=(0, 1))
    foreign = tmp_path / "grid/reach/sac/s1"
    foreign.mkdir(parents=True)
    (foreign / "config.json").write_text("{not json")
    states = sweep(experiment, SweepOptions(out=tmp_path / "grid", jobs=2))
    assert states == {"reach/sac/s0": "done", "reach/sac/s1": "failed"}
    record = json.loads((tmp_path / "grid/sweep.json").read_text())["cells"]
    assert "cannot read" in record["reach/sac/s1"]["error"]
    assert (foreign / "config.json").read_text() == "{not json"  # nothing of it overwritten
    assert steps_logged(tmp_path / "grid/reach/sac/s0") == 200


def test_a_folder_holding_another_run_is_refused_not_overwritten(tmp_path):
    experiment = grid(tmp_path, methods=("sac",), seeds=(0,))
    sweep(experiment, SweepOptions(out=tmp_path / "grid", jobs=1))
    changed = grid(tmp_path, methods=("sac",), seeds=(0,), extra="")
    changed.methods["sac"]["overrides"]["gamma"] = 0.9
    before = (tmp_path / "grid/reach/sac/s0/episodes.csv").read_bytes()
    assert sweep(changed, SweepOptions(out=tmp_path / "grid", jobs=1)) == {"reach/sac/s0": "failed"}
    error = json.loads((tmp_path / "grid/sweep.json").read_text())["cells"]["reach/sac/s0"]["error"]
    assert "gamma: 0.99 -> 0.9" in error
    assert (tmp_path / "grid/reach/sac/s0/episodes.csv").read_bytes() == before


def test_only_selects_cells_by_glob_and_refuses_a_glob_that_matches_none(tmp_path):
    experiment = grid(tmp_path, methods=("sac", "lilac"), seeds=(0, 1))
    states = sweep(experiment, SweepOptions(out=tmp_path / "grid", jobs=2, only=("*/sac/s1",)))
    assert states == {"reach/sac/s1": "done"}
    with pytest.raises(SweepError, match="matches no cell"):
        sweep(experiment, SweepOptions(out=tmp_path / "grid", only=("*/ppo/*",)))


def test_kill_9_of_the_sweep_leaves_every_cell_resumable(tmp_path):
    path = write_grid(tmp_path, methods=("sac",), seeds=(0,), steps=600)
    out = tmp_path / "grid"
    command = [sys.executable, "-m", "lilac.cli", "sweep", str(path), "--out", str(out), "--jobs", "1",
               "--checkpoint-interval", "0"]
    process = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    folder = out / "reach/sac/s0"
    deadline = time.monotonic() + 120
    while steps_logged(folder) < 250 and time.monotonic() < deadline:
        time.sleep(0.2)
    os.kill(process.pid, signal.SIGKILL)
    process.wait()
    assert 0 < steps_logged(folder) < 600
    time.sleep(1.0)  # the worker ends with its sweep
    assert subprocess.run(command, capture_output=True).returncode == 0
    assert rows(folder) == rows(by_hand(tmp_path, "sac", 0, steps=600))


@pytest.mark.parametrize("backend", ["local", "ray"])
def test_a_cell_another_process_trains_is_passed_over_then_waited_for(tmp_path, backend):
    """A sweep over a folder another sweep is training trains the free cells first, and takes up the held
    one when its holder lets go."""
    if backend == "ray":
        pytest.importorskip("ray")
    import fcntl
    import threading

    experiment = grid(tmp_path, methods=("sac",), seeds=(0, 1))
    out = tmp_path / "grid"
    held, free = out / "reach/sac/s0", out / "reach/sac/s1"
    held.mkdir(parents=True)
    states = {}
    with open(held / ".lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # as the worker of another sweep training the cell holds it
        thread = threading.Thread(
            target=lambda: states.update(sweep(experiment, SweepOptions(out=out, jobs=1, backend=backend))))
        thread.start()
        deadline = time.monotonic() + 120
        while steps_logged(free) < 200 and time.monotonic() < deadline:
            time.sleep(0.2)
        assert steps_logged(free) == 200 and not (held / "episodes.csv").exists()
        time.sleep(1.0)
        assert thread.is_alive()  # waiting for the held cell
    thread.join(timeout=120)
    assert states == {"reach/sac/s0": "done", "reach/sac/s1": "done"}
    assert rows(held) == rows(by_hand(tmp_path, "sac", 0))


def test_cli_errors_are_one_line(tmp_path, capsys):
    path = write_grid(tmp_path, methods=("sac",), seeds=(0,))
    bad = tmp_path / "bad.toml"
    bad.write_text(path.read_text().replace('algo = "sac"', 'algo = "dqn"'))
    assert main(["sweep", str(bad), "--out", str(tmp_path / "g")]) == 2
    message = capsys.readouterr().err
    assert message.count("\n") == 1 and "unknown algorithm 'dqn' in methods.sac.algo" in message
    assert not (tmp_path / "g").exists()
    assert main(["sweep", str(path), "--out", str(tmp_path / "g"), "--scale", "huge"]) == 2
    assert "unknown scale 'huge'" in capsys.readouterr().err
    for seeds in ("2-1", "0,x", "1,0-2", ""):
        assert main(["sweep", str(path), "--out", str(tmp_path / "g"), "--seeds", seeds]) == 2
        message = capsys.readouterr().err
        assert message.count("\n") == 1 and f"seeds {seeds!r}" in message
    assert not (tmp_path / "g").exists()


def test_seeds_replace_the_files_and_keep_the_committed_cells(tmp_path, capsys):
    path = write_grid(tmp_path, methods=("sac",), seeds=(0,))
    out = str(tmp_path / "grid")
    assert main(["sweep", str(path), "--out", out]) == 0
    assert main(["sweep", str(path), "--out", out, "--seeds", "0-1,3", "--dry-run"]) == 0
    printed = capsys.readouterr().out
    assert "reach/sac/s0 [done]" in printed and "reach/sac/s1 [new]" in printed
    assert "reach/sac/s3 [new]" in printed and "reach/sac/s2" not in printed
    assert main(["sweep", str(path), "--out", out, "--seeds", "3"]) == 0
    assert rows(tmp_path / "grid/reach/sac/s3") == rows(by_hand(tmp_path, "sac", 3))


def test_the_ray_backend_needs_ray_and_a_reachable_cluster(tmp_path, monkeypatch, capsys):
    experiment = grid(tmp_path, methods=("sac",), seeds=(0,))
    with pytest.raises(SweepError, match="must be an absolute path on a filesystem all nodes share"):
        sweep(experiment, SweepOptions(out=tmp_path.relative_to(tmp_path.anchor), backend="ray",
                                       ray_address="10.0.0.1:6379"))
    monkeypatch.setitem(sys.modules, "ray", None)  # as if Ray were not installed
    path = write_grid(tmp_path, methods=("sac",), seeds=(0,))
    assert main(["sweep", str(path), "--out", str(tmp_path / "g"), "--backend", "ray"]) == 2
    assert "pip install 'lilac[ray]'" in capsys.readouterr().err


def test_an_unreachable_ray_address_is_one_line(tmp_path, capsys):
    pytest.importorskip("ray")
    path = write_grid(tmp_path, methods=("sac",), seeds=(0,))
    code = main(["sweep", str(path), "--out", str(tmp_path / "g"), "--backend", "ray",
                 "--ray-address", "127.0.0.1:1"])
    message = capsys.readouterr().err
    assert code == 2 and "cannot reach the Ray cluster at '127.0.0.1:1': nothing answers there" in message
    assert message.strip().count("\n") == 0


@pytest.mark.slow
def test_ray_and_the_local_pool_write_the_same_rows(tmp_path):
    pytest.importorskip("ray")
    experiment = grid(tmp_path, methods=("sac", "lilac"), seeds=(0, 1))
    local = sweep(experiment, SweepOptions(out=tmp_path / "local", jobs=2))
    remote = sweep(experiment, SweepOptions(out=tmp_path / "ray", jobs=2, backend="ray"))
    assert local == remote and set(local.values()) == {"done"}
    for cell in experiment.cells():
        assert rows(cell.folder(tmp_path / "ray")) == rows(cell.folder(tmp_path / "local")), cell.key


def test_a_worker_that_dies_is_retried_and_the_other_cells_go_on(tmp_path):
    """The first worker to make custom/DieOnce-v0 is killed: the pool breaks, is made anew, and every cell
    ends done, the killed one resumed or started again."""
    marker = tmp_path / "killed-once"
    extra = ("[environments.dies]\nid = \"custom/DieOnce-v0\"\nimports = [\"tests.custom_envs\"]\n"
             f"kwargs = {{ marker = \"{marker}\" }}\nsteps = {{ quick = 200 }}\n")
    import tomllib

    path = write_grid(tmp_path, methods=("sac",), seeds=(0,), extra=extra)
    marker.touch()  # checking the file makes the environment once, here: not this process to kill
    experiment = parse_experiment(tomllib.loads(path.read_text()), path)
    marker.unlink()
    states = sweep(experiment, SweepOptions(out=tmp_path / "grid", jobs=2))
    assert states == {"reach/sac/s0": "done", "dies/sac/s0": "done"} and marker.exists()
    assert steps_logged(tmp_path / "grid/dies/sac/s0") == 200


def test_a_cell_of_another_budget_is_continued_or_refused_never_started_over(tmp_path):
    experiment = grid(tmp_path, methods=("sac",), seeds=(0, 1), steps=100)
    sweep(experiment, SweepOptions(out=tmp_path / "grid", jobs=2))
    (tmp_path / "grid/reach/sac/s1/checkpoint.pt").unlink()  # committed: its log alone
    committed = (tmp_path / "grid/reach/sac/s1/episodes.csv").read_bytes()
    longer = grid(tmp_path, methods=("sac",), seeds=(0, 1), steps=200)
    assert sweep(longer, SweepOptions(out=tmp_path / "grid", jobs=1)) == {"reach/sac/s0": "done",
                                                                        "reach/sac/s1": "failed"}
    hand = rows(by_hand(tmp_path, "sac", 0))
    assert rows(tmp_path / "grid/reach/sac/s0") == hand  # continued exactly
    error = json.loads((tmp_path / "grid/sweep.json").read_text())["cells"]["reach/sac/s1"]["error"]
    assert "a finished run of 100 steps and no checkpoint" in error and "its own --out" in error
    assert (tmp_path / "grid/reach/sac/s1/episodes.csv").read_bytes() == committed
    assert sweep(longer, SweepOptions(out=tmp_path / "grid", jobs=1))["reach/sac/s0"] == "done"
    assert sweep(experiment, SweepOptions(out=tmp_path / "grid", jobs=1))["reach/sac/s0"] == "failed"
    error = json.loads((tmp_path / "grid/sweep.json").read_text())["cells"]["reach/sac/s0"]["error"]
    assert "a run continued to 200 steps, not the 100 this scale asks" in error
    assert rows(tmp_path / "grid/reach/sac/s0") == hand


def test_the_last_logged_row_is_read_from_the_end_of_a_long_or_short_log(tmp_path):
    from lilac.sweep import last_logged

    folder = tmp_path / "cell"
    folder.mkdir()
    assert last_logged(folder) == (0, None)
    wide = ",".join(f"latent_{k}" for k in range(200))
    for count in (1, 3, 2000):
        lines = [f"episode,env_steps,{wide},wall_time_s"]
        lines += [f"{k},{25 * k},{','.join(['0.123456789'] * 200)},{0.5 * k}" for k in range(1, count + 1)]
        # A row cut by a crash mid-write is not read.
        (folder / "episodes.csv").write_text("\n".join(lines) + "\n" + "9999,99")
        assert last_logged(folder) == (25 * count, 0.5 * count)
