#!/usr/bin/env bash
# The main job (`make run`): LILAC beside SAC on PointReach, one core each, then their learning curves
# and a look at the trained LILAC on the goals that come next.
# Re-running resumes the runs where they stopped.
set -euo pipefail
BIN=${BIN:-.venv/bin}
ENV_ID=${DEMO_ENV:-lilac/PointReach-v0}
STEPS=${DEMO_STEPS:-20000}
# A folder of its own per configuration: a resume refuses a run folder made with other settings.
DIR=${DEMO_DIR:-runs/demo/pointreach-25-recommended}
# Sized to finish in a few minutes on two cores: 25-step episodes (800 goals in the lifetime), 2x64
# networks instead of the paper's 3x256, the first updates after 1,000 steps, both methods on
# standardised observations, LILAC otherwise the recommended one (the configuration of the returns
# check in tests/test_learning.py; README, Quick start).
SETTINGS=(--env-kwargs '{"episode_steps": 25}' --hidden '[64,64]' --batch-size 128 --random-steps 1000
          --learning-starts 1000 --standardize-obs true)

train() {
  local algo=$1; shift
  local out="$DIR/$algo" resume=()
  [ -f "$out/config.json" ] && resume=(--resume)
  "$BIN/lilac" train "$ENV_ID" --algo "$algo" --seed 0 --total-steps "$STEPS" --out "$out" --threads 1 \
    "${SETTINGS[@]}" "${resume[@]}" "$@"
}

train sac --no-progress &
sac=$!
train lilac
wait "$sac"
"$BIN/lilac" plot "$DIR" -o "$DIR/learning_curves.png"
# The trained LILAC on the goals that come next, its policy's mean actions, learning nothing.
"$BIN/lilac" evaluate "$DIR/lilac" --episodes 10 --out "$DIR/lilac-evaluation.csv" --video "$DIR/lilac-evaluation.gif" \
  --video-episodes 3

echo
echo "make run wrote, under $DIR:"
echo "  learning_curves.png                 LILAC and SAC, return per episode against environment steps"
echo "  lilac/episodes.csv, sac/episodes.csv one row per episode of each run (config.json beside it)"
echo "  lilac-evaluation.csv, .gif          the trained LILAC on the 10 goals that come next (the GIF: 3 of them)"
"$BIN/python" - "$DIR" <<'PY'
import sys
from pathlib import Path

from lilac.report import read_run

for algo in ("lilac", "sac"):
    run = read_run(Path(sys.argv[1]) / algo)
    print(f"  {algo:5s} final return {run.final_return:7.2f} (mean of the last 10% of its {len(run.returns)} episodes)")
PY
