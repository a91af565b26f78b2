#!/usr/bin/env bash
# The downstream half of the paper's claim at CPU scale (its Fig. 7 analog): one task learned by a high-level
# policy on SASD's skills and on SD's skills (neither policy has a safety term of its own), and by the flat
# SafeRL baseline (PPO-Lagrangian on the task reward), all for the same env-step budget and seed. The two HRL
# runs train side by side (one core each), then SafeRL; then one table and the curves.
#
#   bash tools/cpu_hrl_compare.sh OUT_DIR SASD_CHECKPOINT SD_CHECKPOINT [ENV_STEPS=288000] [NUM_ENVS=64] [TASK=orientation] [SEED=0]
#
# The checkpoints are `safe-skills train` ones, e.g. those of tools/cpu_compare.sh
# (OUT/sasd_eps005/checkpoints/latest.pt and OUT/sd/checkpoints/latest.pt). OUT_DIR/<run>/ holds each run,
# OUT_DIR/hrl_compare.md the table (tools/summarize_hrl_runs.py) and OUT_DIR/hrl_curves.png the curves
# (tools/plot_training_curves.py).
set -euo pipefail
out=${1:?usage: bash tools/cpu_hrl_compare.sh OUT_DIR SASD_CHECKPOINT SD_CHECKPOINT [ENV_STEPS] [NUM_ENVS] [TASK] [SEED]}
sasd=${2:?the SASD skills checkpoint}; sd=${3:?the SD skills checkpoint}
steps=${4:-288000}; num_envs=${5:-64}; task=${6:-orientation}; seed=${7:-0}
for f in "$sasd" "$sd"; do [[ -f $f ]] || { echo "cpu_hrl_compare: no checkpoint at $f" >&2; exit 2; }; done
here="$(cd "$(dirname "$0")/.." && pwd)"
mkdir -p "$out"
export OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 PYTHONUNBUFFERED=1
t0=$(date +%s)
stamp() { echo "[cpu_hrl_compare] $(( $(date +%s) - t0 )) s: $*"; }
common=(task="$task" env.num_envs="$num_envs" device=cpu seed="$seed" train.max_env_steps="$steps")

stamp "HRL on SASD's and on SD's skills, ${steps} env steps each, ${num_envs} worlds, task ${task}"
safe-skills hrl skills="$sasd" "${common[@]}" hydra.run.dir="$out/hrl_sasd" > "$out/hrl_sasd.log" 2>&1 &
safe-skills hrl skills="$sd" "${common[@]}" hydra.run.dir="$out/hrl_sd" > "$out/hrl_sd.log" 2>&1 &
wait
stamp "SafeRL (flat, the task reward under the same constraint), ${steps} env steps"
OMP_NUM_THREADS=2 safe-skills hrl algo=saferl "${common[@]}" hydra.run.dir="$out/saferl" > "$out/saferl.log" 2>&1
stamp "summary"
runs=("HRL on SASD skills=$out/hrl_sasd" "HRL on SD skills=$out/hrl_sd" "SafeRL (flat)=$out/saferl")
python "$here/tools/summarize_hrl_runs.py" "$out" "${runs[@]}"
curves=()
for run in "${runs[@]}"; do curves+=(--run "$run"); done
python "$here/tools/plot_training_curves.py" "${curves[@]}" --tag Safety/safety_rate --tag Task/success_rate \
  --tag Task/mean_reward_per_step --out "$out/hrl_curves.png"
stamp "done"
