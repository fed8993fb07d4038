"""benchmarks/task_changes.py: returns split by whether the task changed from the episode before."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"
sys.path.append(str(BENCHMARKS))

import task_changes  # noqa: E402


def _run(folder: Path, goals: list[float], returns: list[float]) -> None:
    folder.mkdir(parents=True)
    lines = ["episode,env_steps,return,task_index,task_goal_0,task_goal_1"]
    lines += [f"{i + 1},{10 * (i + 1)},{r},{i + 1},{g},0.2" for i, (g, r) in enumerate(zip(goals, returns))]
    (folder / "episodes.csv").write_text("\n".join(lines) + "\n")


def test_returns_are_split_by_a_change_of_task(tmp_path):
    # 20 episodes, the last 10 scored: the goal jumps at episodes 12, 15 and 19 (1-based).
    goals = [0.1] * 11 + [-0.1] * 3 + [0.1] * 4 + [-0.1] * 2
    returns = [-9.0 if i in (11, 14, 18) else -1.0 - 0.1 * i for i in range(20)]
    _run(tmp_path / "res" / "runs" / "lilac-s0", goals, returns)
    split = task_changes.returns_by_change(tmp_path / "res" / "runs" / "lilac-s0" / "episodes.csv", 0.5)
    assert split["changed_episodes"] == 3 and split["stayed_episodes"] == 7
    assert split["changed"] == pytest.approx(-9.0)
    stayed = [-1.0 - 0.1 * i for i in range(10, 20) if i not in (11, 14, 18)]
    assert split["stayed"] == pytest.approx(sum(stayed) / len(stayed))


def test_a_schedule_that_never_stays_is_refused(tmp_path):
    _run(tmp_path / "runs" / "sac-s0", [0.01 * i for i in range(20)], [-1.0] * 20)
    with pytest.raises(ValueError, match="changed 10, stayed 0"):
        task_changes.returns_by_change(tmp_path / "runs" / "sac-s0" / "episodes.csv", 0.5)


def test_the_command_writes_one_row_per_folder_and_algorithm(tmp_path):
    goals = [0.1, 0.1, -0.1, -0.1] * 5
    for algo, seed, offset in (("lilac", 0, 0.0), ("lilac", 1, 1.0), ("sac", 0, 2.0)):
        _run(tmp_path / "res" / "runs" / f"{algo}-s{seed}", goals, [-offset - (g > 0) for g in goals])
    out = tmp_path / "split"
    subprocess.run([sys.executable, str(BENCHMARKS / "task_changes.py"), str(tmp_path / "res"),
                    "--final-fraction", "1", "--out", str(out)], check=True, capture_output=True)
    rows = {row["algo"]: row for row in json.loads(out.with_suffix(".json").read_text())["rows"]}
    assert rows["lilac"]["seeds"] == [0, 1] and rows["sac"]["seeds"] == [0]
    # Episodes 2..20 are scored (the first has no episode before it): the goal changes at the 9
    # episodes 3, 5, ..., 19, 5 of them onto -0.1 (return -offset) and 4 onto 0.1 (-offset - 1); it
    # stays at the other 10, half at each goal.
    assert rows["sac"]["per_seed"][0] == {"changed": pytest.approx(-2 - 4 / 9), "stayed": pytest.approx(-2.5),
                                          "changed_episodes": 9, "stayed_episodes": 10}
    assert rows["lilac"]["changed"] == {"mean": pytest.approx(-0.5 - 4 / 9), "std": pytest.approx(0.5)}
    assert rows["lilac"]["stayed"]["mean"] == pytest.approx(-1.0)
    assert "| res | sac | 1 | -2.444 ± 0.000 | -2.500 ± 0.000 |" in out.with_suffix(".md").read_text()
