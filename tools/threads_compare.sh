#!/usr/bin/env bash
# Two CPU trainings side by side, each setup in turn: how fast each run goes with safe-skills' default threads
# (`threads=auto`: 1 torch thread per process on the CPU) against the same runs under OMP_NUM_THREADS=1 (what
# tools/cpu_compare.sh sets). Issue 21's acceptance: with the defaults each run reaches >= 80 % of the env
# steps/s it has under OMP_NUM_THREADS=1. Run it on an otherwise idle machine.
#
#   bash tools/threads_compare.sh OUT_DIR [ITERATIONS=30] [NUM_ENVS=32] [EXTRA HYDRA OVERRIDES ...]
#
# THREADS_COMPARE_SETUPS picks the setups, in order (default "default omp1"):
#   default  no thread variable in the environment: safe-skills' own choice (threads=auto)
#   omp1     OMP_NUM_THREADS=1 MKL_NUM_THREADS=1
#   torch    threads=<cores>: torch's own default of one thread per core (what safe-skills did before threads=auto)
# Each setup trains two AMBIDEX runs (SASD, epsilon 0.05, same seed) at once; env steps/s per run is read from
# its final "[train] done:" line (env steps of this run over the wall time of its iterations, set-up excluded;
# before 2026-12-24 over its collection and update time).
# OUT_DIR/<setup>_<a|b>/ holds each run and OUT_DIR/<setup>_<a|b>.log its console; OUT_DIR/threads_compare.md the table.
set -euo pipefail
out=${1:?usage: bash tools/threads_compare.sh OUT_DIR [ITERATIONS] [NUM_ENVS] [OVERRIDES...]}
iterations=${2:-30}; num_envs=${3:-32}; shift $(( $# < 3 ? $# : 3 ))
overrides=("$@")
read -r -a setups <<< "${THREADS_COMPARE_SETUPS:-default omp1}"
python=${PYTHON:-python}
cores=$(nproc)
mkdir -p "$out"
export PYTHONUNBUFFERED=1
t0=$(date +%s)
stamp() { echo "[threads_compare] $(( $(date +%s) - t0 )) s: $*"; }

train() {  # train SETUP RUN
  local setup=$1 run=$2 extra=()
  local -a environment=(env -u OMP_NUM_THREADS -u MKL_NUM_THREADS)
  case $setup in
    default) ;;
    omp1) environment+=(OMP_NUM_THREADS=1 MKL_NUM_THREADS=1) ;;
    torch) extra=(threads="$cores") ;;
    *) echo "threads_compare: unknown setup $setup (allowed: default omp1 torch)" >&2; return 2 ;;
  esac
  "${environment[@]}" "$python" -m safe_skills train +experiment=sasd_eps005 env.num_envs="$num_envs" device=cpu \
    seed=0 train.max_iterations="$iterations" train.save_interval=1000000 hydra.run.dir="$out/${setup}_$run" \
    ${extra[@]+"${extra[@]}"} ${overrides[@]+"${overrides[@]}"} > "$out/${setup}_$run.log" 2>&1
}

steps_per_second() {  # steps_per_second LOG: the number before " steps/s)" on the "[train] done:" line
  sed -n 's/^\[train\] done: .*, \([0-9,]*\) steps\/s).*/\1/p' "$1" | tr -d ','
}

stamp "${#setups[@]} setups (${setups[*]}), two runs each side by side, ${iterations} iterations of ${num_envs} worlds, ${cores} cores"
for setup in "${setups[@]}"; do
  pids=()
  for run in a b; do train "$setup" "$run" & pids+=($!); done
  for pid in "${pids[@]}"; do wait "$pid" || { echo "threads_compare: a $setup run failed (see $out/${setup}_*.log)" >&2; exit 1; }; done
  stamp "$setup: $(for run in a b; do printf '%s %s steps/s  ' "$run" "$(steps_per_second "$out/${setup}_$run.log")"; done)"
done

{
  echo "| setup | run a env steps/s | run b env steps/s | mean | vs omp1 |"
  echo "|---|---|---|---|---|"
  reference=""
  for setup in "${setups[@]}"; do
    if [[ $setup == omp1 ]]; then
      reference=$(( ($(steps_per_second "$out/omp1_a.log") + $(steps_per_second "$out/omp1_b.log")) / 2 ))
    fi
  done
  for setup in "${setups[@]}"; do
    a=$(steps_per_second "$out/${setup}_a.log"); b=$(steps_per_second "$out/${setup}_b.log"); mean=$(( (a + b) / 2 ))
    ratio=$([[ -n $reference && $reference -gt 0 ]] && echo "$(( 100 * mean / reference )) %" || echo "-")
    echo "| $setup | $a | $b | $mean | $ratio |"
  done
} | tee "$out/threads_compare.md"
stamp "done: $out/threads_compare.md (${iterations} iterations of ${num_envs} worlds per run, ${cores} cores, $(date -u +%F))"
