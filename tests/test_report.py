"""`lilac report`: rliable's statistics of final returns, the normalised score, improvement probabilities,
and the Figure 4 and Figure 5 layouts, on run folders whose returns are known."""

import csv
import json

import numpy as np
import pytest

from lilac.agents.config import to_dict
from lilac.cli import main
from lilac.presets import resolve_config
from lilac.report import ReportError, iqm_interval, normalised_score, read_runs, write_report


def fake_run(folder, algo, seed, returns, env_id="lilac/PointReach-v0", env_kwargs=None, steps_per_episode=25,
             total_steps=None, overrides=None):
    """A run folder as `lilac train` leaves it, with the given episode returns."""
    folder.mkdir(parents=True)
    total = total_steps or steps_per_episode * len(returns)
    config = {"env_id": env_id, "env_kwargs": env_kwargs or {}, "algo": algo, "seed": seed,
              "total_steps": total, "hyperparameters": to_dict(resolve_config(env_id, algo, overrides or {}))}
    (folder / "config.json").write_text(json.dumps(config))
    with open(folder / "episodes.csv", "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["episode", "env_steps", "return", "length", "task_index", "wall_time_s"])
        for k, value in enumerate(returns, start=1):
            writer.writerow([k, k * steps_per_episode, repr(float(value)), steps_per_episode, k, 0.1 * k])


def grid(root, finals):
    """A sweep-shaped folder: 20 episodes per run rising to the given final returns."""
    for method, values in finals.items():
        for seed, value in enumerate(values):
            fake_run(root / "Reach" / method / f"s{seed}", method, seed, np.linspace(value - 5, value, 20))


def test_scores_and_probabilities_follow_the_final_returns(tmp_path):
    grid(tmp_path / "g", {"lilac": [-1.0, -2.0, -3.0], "sac": [-10.0, -11.0, -12.0],
                          "oracle": [0.0, 0.0, 0.0]})
    write_report(tmp_path / "g", tmp_path / "r", reps=500)
    report = json.loads((tmp_path / "r/report.json").read_text())
    env = report["environments"]["Reach"]
    # The final return is the mean of the last 10% of episodes (2 of 20): linspace's last two points.
    last_two = np.mean(np.linspace(-6, -1, 20)[-2:])
    assert env["methods"]["lilac"]["final_returns"][0] == pytest.approx(last_two)
    lilac, sac = (np.array(env["methods"][m]["final_returns"]) for m in ("lilac", "sac"))
    assert env["methods"]["lilac"]["iqm"] == pytest.approx(lilac.mean())  # three runs: nothing is trimmed
    score = env["normalised_score"]["lilac"]
    oracle = np.array(env["methods"]["oracle"]["final_returns"])
    assert score["point"] == pytest.approx((lilac.mean() - sac.mean()) / (oracle.mean() - sac.mean()))
    assert score["ci"][0] <= score["point"] <= score["ci"][1]
    assert env["improvement"]["lilac"]["sac"]["point"] == 1.0
    assert env["improvement"]["lilac"]["oracle"]["point"] == 0.0
    text = (tmp_path / "r/report.md").read_text()
    assert "| Reach |" in text and "score of lilac" in text
    assert "| Reach | lilac | lilac | 500 | 0, 1, 2 | defaults (its environment's Appendix B entry and the " \
           "recommended switches) |" in text
    assert "| Reach | sac | sac | 500 | 0, 1, 2 | defaults (its environment's Appendix B entry) |" in text
    for name in ("learning_curves.png", "learning_curves.svg"):
        assert (tmp_path / "r" / name).stat().st_size > 0
    curves = report["curves"]["Reach"]["lilac"]
    assert len(curves["iqm"]) == 40 and curves["iqm"][-1] == pytest.approx(lilac.mean(), abs=0.3)


def test_intervals_come_from_rliable_and_are_reproducible():
    scores = np.array([1.0, 2.0, 3.0, 4.0, 10.0])
    point, low, high = iqm_interval(scores, reps=1000)
    assert point == pytest.approx(3.0)  # the middle half of five runs (rliable trims a quarter each side)
    assert low < point < high
    assert iqm_interval(scores, reps=1000) == (point, low, high)
    assert normalised_score(np.ones(3), np.zeros(3), np.full(3, 2.0), reps=200)[0] == pytest.approx(0.5)
    assert normalised_score(np.ones(3), np.zeros(3), np.zeros(3), reps=200) is None  # no oracle gap: no scale


def test_a_long_budget_method_is_drawn_as_its_final_return(tmp_path):
    grid(tmp_path / "g", {"lilac": [-1.0, -2.0], "sac": [-3.0, -4.0]})
    for seed in (0, 1):
        fake_run(tmp_path / "g/Reach/ppo" / f"s{seed}", "ppo", seed, np.full(200, -7.0))
    write_report(tmp_path / "g", tmp_path / "r", reps=200)
    curves = json.loads((tmp_path / "r/report.json").read_text())["curves"]["Reach"]
    assert curves["ppo"] == {"final_only": True, "steps": 5000.0, "iqm": -7.0}
    assert curves["sac"]["final_only"] is False and curves["sac"]["steps"][-1] == 500.0


def test_a_rate_sweep_gets_the_figure5_layout(tmp_path):
    for rate in (0.0, 0.4, 0.8):
        for algo, level in (("lilac", -5.0), ("sac", -5.0 - 10 * rate)):
            for seed in (0, 1):
                fake_run(tmp_path / "g" / f"rate-{rate}" / algo / f"s{seed}", algo, seed, np.full(20, level),
                         env_id="lilac/SawyerReach-v0", env_kwargs={"rate": rate}, steps_per_episode=150)
    write_report(tmp_path / "g", tmp_path / "r", reps=200)
    report = json.loads((tmp_path / "r/report.json").read_text())
    assert report["rates"] == {"rate-0.0": 0.0, "rate-0.4": 0.4, "rate-0.8": 0.8}
    assert {"rate_of_change.png", "rate_of_change.svg"} <= set(report["figures"])
    assert report["environments"]["rate-0.8"]["methods"]["sac"]["iqm"] == pytest.approx(-13.0)


def test_benchmark_folders_are_grouped_by_method_and_environment(tmp_path):
    for algo in ("lilac", "sac"):
        fake_run(tmp_path / "runs" / f"{algo}-s0", algo, 0, np.arange(20.0), env_kwargs={"episode_steps": 25},
                 overrides={"standardize_obs": True})
    finished, unfinished = read_runs(tmp_path)
    assert {(r.environment, r.method) for r in finished} == {('PointReach {"episode_steps":25}', "lilac"),
                                                            ('PointReach {"episode_steps":25}', "sac")}
    write_report(tmp_path, tmp_path / "r", reps=200)
    assert "`standardize_obs=true`" in (tmp_path / "r/report.md").read_text()


def test_unfinished_runs_are_left_out_and_named(tmp_path):
    grid(tmp_path / "g", {"sac": [-3.0]})
    fake_run(tmp_path / "g/Reach/lilac/s0", "lilac", 0, np.zeros(4), total_steps=1000)
    write_report(tmp_path / "g", tmp_path / "r", reps=200)
    text = (tmp_path / "r/report.md").read_text()
    assert "Not counted, still short of their steps: Reach/lilac/s0." in text


def test_a_folder_with_no_finished_run_is_a_one_line_error(tmp_path, capsys):
    fake_run(tmp_path / "g/Reach/lilac/s0", "lilac", 0, np.zeros(4), total_steps=1000)
    with pytest.raises(ReportError,
                       match=r"no finished run under .* \(1 run\(s\) still short of their steps\)"):
        write_report(tmp_path / "g", tmp_path / "r")
    assert main(["report", str(tmp_path / "g")]) == 2
    assert capsys.readouterr().err.count("\n") == 1
    assert main(["report", str(tmp_path / "nothing")]) == 2
    assert "no such run folder" in capsys.readouterr().err
    assert not (tmp_path / "r").exists()


def test_runs_of_other_settings_under_one_label_are_refused_not_pooled(tmp_path):
    for scale, steps in (("quick", 25), ("paper", 50)):
        fake_run(tmp_path / scale / "Reach/lilac/s0", "lilac", 0, np.zeros(20), steps_per_episode=steps)
    with pytest.raises(ReportError, match="are both Reach/lilac but are configured differently"):
        write_report(tmp_path, tmp_path / "r", reps=200)
    write_report(tmp_path / "quick", tmp_path / "r", reps=200)  # each grid on its own


def test_lilac_trains_default_folder_names_the_method_by_its_algorithm(tmp_path):
    fake_run(tmp_path / "lilac_PointReach-v0-sac-s0", "sac", 0, np.zeros(20))
    finished, _ = read_runs(tmp_path)
    assert finished[0].method == "sac"


def test_a_run_that_learns_then_falls_shows_its_fall_and_its_episodes_below_random(tmp_path):
    # 4 random-phase episodes of 25 steps (random_steps 100) at -20, a climb to -2, then a fall to -30.
    returns = [-20.0] * 4 + list(np.linspace(-20, -2, 16)) + [-2.0] * 20 + [-30.0] * 10
    fake_run(tmp_path / "g" / "Reach" / "lilac" / "s0", "lilac", 0, returns, overrides={"random_steps": 100})
    fake_run(tmp_path / "g" / "Reach" / "lilac" / "s1", "lilac", 1, list(np.linspace(-20, -2, 50)),
             overrides={"random_steps": 100})
    run = {r.seed: r for r in read_runs(tmp_path / "g")[0]}
    assert run[0].fall == pytest.approx(28.0) and run[1].fall == 0.0
    # The ten -30 episodes, and none of the random phase's own.
    assert run[0].below_random_phase == 10 and run[1].below_random_phase == 0
    out = write_report(tmp_path / "g", tmp_path / "report", reps=200)
    report = json.loads((out / "report.json").read_text())
    falls = report["environments"]["Reach"]["methods"]["lilac"]["falls"]
    assert falls["fall_max"] == pytest.approx(28.0) and falls["below_random_phase"] == 10
    assert falls["episodes_after_random_phase"] == 92
    assert "| Reach | lilac | " in (out / "report.md").read_text()


def test_a_report_of_one_method_leaves_the_callers_matplotlib_as_it_was(tmp_path):
    import matplotlib

    backend = matplotlib.get_backend()
    for method in ("sac", "lilac"):
        grid(tmp_path / method, {method: [-10.0, -11.0, -12.0]})
        out = write_report(tmp_path / method, tmp_path / f"report-{method}", reps=200)
        assert matplotlib.get_backend() == backend
        assert (out / "learning_curves.png").stat().st_size > 0
        text = (out / "report.md").read_text()
        assert f"| Reach | {method} |" in text and "Probability that" not in text and "|  |" not in text
