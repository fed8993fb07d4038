"""The README's Python examples run as written (the training example on a shorter budget)."""

import json
import re
from pathlib import Path

from lilac.report import format_interval

ROOT = Path(__file__).resolve().parents[1]


def python_blocks():
    return re.findall(r"```python\n(.*?)```", (ROOT / "README.md").read_text(), re.DOTALL)


def test_the_first_steps_example_runs():
    block = next(b for b in python_blocks() if "gym.make(\"lilac/SawyerReach-v0\"" in b)
    namespace = {}
    exec(block, namespace)  # noqa: S102  (the README's own code)
    assert namespace["info"]["task_index"] == 1


def test_the_wrapper_example_trains_and_resumes(tmp_path, monkeypatch):
    block = next(b for b in python_blocks() if "DPMDPWrapper" in b)
    assert "total_steps=20_000" in block
    monkeypatch.chdir(tmp_path)
    namespace = {"__name__": "readme_example"}
    exec(block.replace("total_steps=20_000", "total_steps=400"), namespace)  # noqa: S102
    run = tmp_path / "runs/pendulum-gravity"
    assert len((run / "episodes.csv").read_text().splitlines()) == 1 + 2
    spec = namespace["RunSpec"](env_id=namespace["pendulum"], algo="lilac", total_steps=600, out=run)
    namespace["train"](spec, resume=True)
    assert len((run / "episodes.csv").read_text().splitlines()) == 1 + 3


FIGURE4_REPORT = ROOT / "results/figure4-quick/report/report.json"
DOMAINS = {"Sawyer Reaching": "SawyerReaching", "HalfCheetahVel": "HalfCheetahVel",
           "HalfCheetahWindVel": "HalfCheetahWindVel", "MinitaurMass": "MinitaurMass",
           "Open World": "OpenWorld"}


def readme_table(opening: str) -> tuple[list[str], list[list[str]]]:
    """The README's table whose header starts with `opening`: its header and its rows, footnote marks
    stripped."""
    text = (ROOT / "README.md").read_text()
    start = text.index(opening)
    lines = []
    for line in text[start:].splitlines():
        if not line.startswith("|"):
            break
        lines.append([re.sub(r"[¹²³⁴⁵]", "", c).strip() for c in line.strip("|").split("|")])
    return lines[0], lines[2:]


def as_number_text(cell: str) -> str:
    return cell.replace("−", "-")


METHODS = {"LILAC": "lilac", "SAC": "sac", "oracle": "oracle", "SLAC": "slac", "PPO": "ppo"}


def reported_cell(column: str, entry: dict) -> str | None:
    """What `lilac report` wrote for one environment under a README column: a method's IQM and
    interval ("—" while the method has no finished run there), or the probability that LILAC improves on
    SAC; None for any other column."""
    if column in METHODS:
        m = entry["methods"].get(METHODS[column])
        return "—" if m is None else format_interval(m["iqm"], *m["ci"])
    if column.startswith("P(LILAC run > SAC run)"):
        p = entry["improvement"]["lilac"]["sac"]
        return format_interval(p["point"], p["low"], p["high"])
    return None


def test_the_figure4_table_is_the_committed_report():
    """Every number of the README's Figure 4 table is what `lilac report` wrote for that folder."""
    report = json.loads(FIGURE4_REPORT.read_text())["environments"]
    header, rows = readme_table("| domain | LILAC |")
    assert {r[0] for r in rows} == set(DOMAINS)
    for row in rows:
        entry = report[DOMAINS[row[0]]]
        for column, cell in zip(header, row):
            expected = reported_cell(column, entry)
            if expected is not None:
                assert as_number_text(cell) == expected, (row[0], column)
            elif column == "score":
                score = entry["normalised_score"]["lilac"]
                expected = "none" if score is None else format_interval(score["point"], *score["ci"])
                assert as_number_text(cell).startswith(expected), (row[0], column)


FIGURE5_REPORT = ROOT / "results/figure5-quick/report/report.json"


def test_the_figure5_table_is_the_committed_report():
    """Every number of the README's Figure 5 table is what `lilac report` wrote for the rate sweep."""
    report = json.loads(FIGURE5_REPORT.read_text())
    environment_of_rate = {f"{rate:g}": name for name, rate in report["rates"].items()}
    header, rows = readme_table("| rate (radians per episode) |")
    assert {r[0] for r in rows} == set(environment_of_rate)
    for row in rows:
        entry = report["environments"][environment_of_rate[row[0]]]
        for column, cell in zip(header[1:], row[1:]):
            assert as_number_text(cell) == reported_cell(column, entry), (row[0], column)


def test_the_trained_agent_example_plays_lilac_evaluates_returns(tmp_path, capsys):
    from lilac.evaluate import EvaluationSpec, evaluate
    from lilac.migrations import migrate
    from lilac.runconfig import RunSpec
    from lilac.train import train

    # The committed `make run` LILAC, retrained from its config.json on a shorter budget (no checkpoint is
    # committed).
    config = json.loads((ROOT / "results/make-run/lilac/config.json").read_text())
    run = train(RunSpec(env_id=config["env_id"], algo=config["algo"], seed=config["seed"], total_steps=1500,
                        out=tmp_path / "lilac", env_kwargs=config["env_kwargs"],
                        overrides=migrate(config)["hyperparameters"], progress=False,
                        tensorboard=False))
    block = next(b for b in python_blocks() if "lilac.load(" in b)
    assert '"runs/demo/pointreach-25-recommended/lilac"' in block
    capsys.readouterr()
    exec(block.replace('"runs/demo/pointreach-25-recommended/lilac"', repr(str(run))), {})  # noqa: S102
    printed = capsys.readouterr().out.splitlines()
    expected = evaluate(EvaluationSpec(run, episodes=5))
    assert printed == [f"episode {row['episode']}: return {row['return']:.2f}" for row in expected]
