"""The package as a user installs it: a wheel built from this tree, installed (not editable) into a fresh
virtual environment, runs the grids it ships from any folder, plays a trained agent in the README's own
loop, and builds without a deprecation warning."""

import re
import site
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

#: The README's example, played from the wheel on a run the wheel trained, beside ``lilac evaluate``'s
#: returns.
PLAY_AND_EVALUATE = """
import sys
from lilac.evaluate import EvaluationSpec, evaluate
exec(sys.stdin.read())
for row in evaluate(EvaluationSpec("run", episodes=5)):
    print(f"evaluate {row['episode']}: return {row['return']:.2f}")
"""


def test_a_wheel_ships_the_grids_and_sweeps_one_by_name_from_another_folder(tmp_path):
    built = subprocess.run([sys.executable, "-m", "pip", "wheel", str(ROOT), "--no-deps",
                            "--no-build-isolation", "--wheel-dir", str(tmp_path / "dist")],
                           capture_output=True, text=True, timeout=300)
    assert built.returncode == 0, built.stderr
    assert "deprecat" not in (built.stdout + built.stderr).lower()
    [wheel] = (tmp_path / "dist").glob("lilac-*.whl")
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True, timeout=120)
    python = venv / "bin" / "python"
    purelib = subprocess.run([python, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                             capture_output=True, text=True, check=True).stdout.strip()
    # The wheel's own files, unpacked as pip installs them; its dependencies from this interpreter's
    # site-packages, added after it on the path (a path line in a .pth file): the wheel's lilac comes first.
    subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "--no-compile", "--target", purelib,
                    str(wheel)], check=True, capture_output=True, timeout=300)
    Path(purelib, "dependencies.pth").write_text("\n".join(site.getsitepackages()) + "\n")
    where = tmp_path / "elsewhere"
    where.mkdir()
    found = subprocess.run([python, "-c", "import lilac; print(lilac.__file__)"], cwd=where,
                           capture_output=True, text=True, check=True).stdout
    assert found.startswith(purelib)
    listed = subprocess.run([python, "-m", "lilac.cli", "sweep", "--list"], cwd=where, capture_output=True,
                            text=True, timeout=300)
    assert listed.returncode == 0, listed.stderr
    assert "figure4: Figure 4" in listed.stdout and "figure5: Figure 5" in listed.stdout
    dry = subprocess.run([python, "-m", "lilac.cli", "sweep", "figure4", "--out", "runs/fig4", "--dry-run"],
                         cwd=where, capture_output=True, text=True, timeout=300)
    assert dry.returncode == 0, dry.stderr
    assert dry.stdout.strip().splitlines()[-1] == "75 cells: 0 done, 0 to resume, 75 to start"
    trained = subprocess.run([python, "-m", "lilac.cli", "train", "lilac/PointReach-v0", "--algo", "lilac",
                              "--total-steps", "600", "--out", "run", "--no-progress"],
                             cwd=where, capture_output=True, text=True, timeout=300)
    assert trained.returncode == 0, trained.stderr
    readme = (ROOT / "README.md").read_text()
    example = next(block for block in re.findall(r"```python\n(.*?)```", readme, re.S)
                   if "lilac.load(" in block)
    played = subprocess.run([python, "-c", PLAY_AND_EVALUATE], cwd=where, capture_output=True, text=True,
                            input=example.replace('"runs/demo/pointreach-25-recommended/lilac"', '"run"'),
                            timeout=300)
    assert played.returncode == 0, played.stderr
    lines = played.stdout.splitlines()
    assert len(lines) == 10 and lines[:5] == [line.replace("evaluate", "episode") for line in lines[5:]]
