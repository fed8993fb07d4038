"""benchmarks/rate.py end to end on a tiny budget: one run per rate, each with its rate, and the figure."""

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_rate_benchmark_runs_each_rate_and_summarises(tmp_path):
    out = tmp_path / "out"
    subprocess.run([sys.executable, str(ROOT / "benchmarks" / "rate.py"), "--rates", "0", "0.5",
                    "--algos", "sac", "--seeds", "0", "--total-steps", "50",
                    "--env-kwargs", '{"episode_steps": 25}',
                    "--set", "hidden=[8]", "batch_size=8", "random_steps=25", "learning_starts=25",
                    "--jobs", "2", "--runs-dir", str(tmp_path / "runs"), "--out", str(out)],
                   check=True, capture_output=True, cwd=ROOT)
    report = json.loads((out / "summary.json").read_text())
    assert list(report["by_rate"]) == ["0", "0.5"]
    for rate in (0.0, 0.5):
        config = json.loads((tmp_path / "runs" / f"rate-{rate:g}" / "sac-s0" / "config.json").read_text())
        assert config["env_kwargs"] == {"episode_steps": 25, "rate": rate}
        assert (out / f"rate-{rate:g}" / "learning_curves.png").exists()
    assert (out / "final_return_by_rate.png").stat().st_size > 1000


def test_rate_in_env_kwargs_is_refused(tmp_path):
    result = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "rate.py"), "--total-steps", "50",
                             "--env-kwargs", '{"rate": 0.2}', "--out", str(tmp_path)],
                            capture_output=True, text=True, cwd=ROOT)
    assert result.returncode == 2 and "--rates" in result.stderr
