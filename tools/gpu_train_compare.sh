#!/usr/bin/env bash
# SASD (epsilon 0.05) against SD on one GPU with the same seed and env-step budget.
# SASD runs for a wall-clock budget (SIGINT saves a checkpoint); SD then runs exactly as many iterations.
# Usage: bash tools/gpu_train_compare.sh OUT_DIR [SECONDS] [NUM_ENVS]
set -uo pipefail
out=${1:?output directory}; secs=${2:-200}; n=${3:-4096}
mkdir -p "$out"
common=(env.num_envs="$n" device=cuda seed=0 train.save_interval=1000000)
start=$(date +%s)
timeout -s INT "$secs" python -m safe_skills train +experiment=sasd_eps005 "${common[@]}" \
  train.max_iterations=100000 hydra.run.dir="$out/sasd" > "$out/sasd.log" 2>&1
echo "sasd wall $(( $(date +%s) - start )) s" | tee -a "$out/summary.txt"
k=$(python -c "import torch,sys; print(torch.load(sys.argv[1], weights_only=True)['iter'])" "$out/sasd/checkpoints/latest.pt")
echo "sasd iterations $k" | tee -a "$out/summary.txt"
start=$(date +%s)
timeout -s INT $(( secs + 120 )) python -m safe_skills train +experiment=sd "${common[@]}" \
  train.max_iterations="$k" hydra.run.dir="$out/sd" > "$out/sd.log" 2>&1
echo "sd wall $(( $(date +%s) - start )) s" | tee -a "$out/summary.txt"
