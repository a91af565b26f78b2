#!/usr/bin/env bash
# The AMBIDEX evidence of "SASD that works", from one command on a 2-core CPU machine: SASD with epsilon 0.01,
# 0.05 and 0.2 and SD (the same skill discovery without the safety term), same seed, trained two at a time
# (one core each), then `safe-skills eval` of each final checkpoint (two at a time), one comparison table, and
# the training curves.
#
#   bash tools/cpu_compare.sh OUT_DIR [ITERATIONS=140] [NUM_ENVS=128] [SEED=0] [EXTRA HYDRA OVERRIDES ...]
#
# CPU_COMPARE_RUNS picks the experiments (default "sasd_eps001 sasd_eps005 sasd_eps020 sd"), e.g.
# CPU_COMPARE_RUNS="sasd_eps005 sd" bash tools/cpu_compare.sh OUT 140 128 1 for a second seed of the main pair.
#
# OUT_DIR/<run>/ holds each training run (TensorBoard events, checkpoints, eval/), OUT_DIR/compare.md the
# table, OUT_DIR/training_curves.png and OUT_DIR/constraints.png the curves. About 55 minutes at the
# defaults on 2 cores (2026-12-15).
set -euo pipefail
out=${1:?usage: bash tools/cpu_compare.sh OUT_DIR [ITERATIONS] [NUM_ENVS] [SEED] [OVERRIDES...]}
iterations=${2:-140}; num_envs=${3:-128}; seed=${4:-0}; shift $(( $# < 4 ? $# : 4 ))
here="$(cd "$(dirname "$0")/.." && pwd)"
mkdir -p "$out"
export OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 PYTHONUNBUFFERED=1

train() {  # train RUN EXPERIMENT [OVERRIDES...]
  local run=$1 experiment=$2; shift 2
  safe-skills train +experiment="$experiment" env.num_envs="$num_envs" device=cpu seed="$seed" \
    train.max_iterations="$iterations" train.save_interval=1000000 hydra.run.dir="$out/$run" "$@" \
    > "$out/$run.train.log" 2>&1
}
evaluate() {  # evaluate RUN
  safe-skills eval checkpoint="$out/$1/checkpoints/latest.pt" env.num_envs=64 device=cpu seed="$seed" \
    hydra.run.dir="$out/$1/eval" > "$out/$1.eval.log" 2>&1
}
t0=$(date +%s)
stamp() { echo "[cpu_compare] $(( $(date +%s) - t0 )) s: $*"; }
read -r -a runs <<< "${CPU_COMPARE_RUNS:-sasd_eps001 sasd_eps005 sasd_eps020 sd}"
overrides=("$@")
stamp "training ${runs[*]} (${iterations} iterations, ${num_envs} worlds, seed ${seed}), two at a time"
for (( i = 0; i < ${#runs[@]}; i += 2 )); do
  pair=("${runs[@]:i:2}")
  for run in "${pair[@]}"; do (train "$run" "$run" ${overrides[@]+"${overrides[@]}"}) & done
  wait; stamp "trained ${pair[*]}"
done
for (( i = 0; i < ${#runs[@]}; i += 2 )); do
  pair=("${runs[@]:i:2}")
  for run in "${pair[@]}"; do (evaluate "$run") & done
  wait; stamp "evaluated ${pair[*]}"
done
python - "$out" "${runs[@]}" <<'PY'
import json, sys
from pathlib import Path
from safe_skills.evaluation.comparison import write_comparison
out = Path(sys.argv[1])
write_comparison([json.loads((out / run / "eval" / "eval.json").read_text()) for run in sys.argv[2:]], out)
PY
curves=()
for run in "${runs[@]}"; do curves+=(--run "$run=$out/$run"); done
python "$here/tools/plot_training_curves.py" "${curves[@]}" --tag Safety/safety_rate --tag SASD/discovery_reward \
  --tag SASD/lambda --tag SASD/mean_q_safe --smooth 10 --out "$out/training_curves.png" --summary "$out/training_summary.json"
python "$here/tools/plot_training_curves.py" "${curves[@]}" --tag Safety/violation_rate/joint_position \
  --tag Safety/violation_rate/joint_velocity --tag Safety/violation_rate/contact_force \
  --tag Safety/violation_rate/hand_speed --tag Safety/violation_rate/workspace --smooth 10 --out "$out/constraints.png"
stamp "done: $out/compare.md, $out/training_curves.png, $out/constraints.png"
