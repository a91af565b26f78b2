#!/usr/bin/env bash
# The paper's Fig. 7 on one GPU, spread over as few device calls as it can and resumable in a later session:
# skills (SASD epsilon 0.05 and SD), then the downstream runs of a plan (HRL on each repertoire, SafeRL), all
# detached so that they outlive the call that started them; every call ends by collecting what exists into OUT.
#
#   bash tools/gpu_fig7.sh skills OUT CALL_SECONDS SKILL_ITERATIONS [NUM_ENVS=4096] [SEED=0]
#       warm Warp's kernel cache with a 2-step rollout, then train SASD (eps 0.05) and SD (or SKILL_PLAN's runs)
#       side by side for SKILL_ITERATIONS iterations each; wait until the call's CALL_SECONDS are nearly up; collect
#   bash tools/gpu_fig7.sh hrl OUT CALL_SECONDS PLAN [RESUME_DIR]
#       wait for the skills (if they are still training here, until 120 s before the call's end), write their slim
#       checkpoints, then launch every run of PLAN (tools/fig7_plans/*.txt) that has not finished and whose skills
#       are not still training here (those wait for a later hrl call; `more` starts nothing): resumed from this
#       machine's latest.pt, else from RESUME_DIR/<name>.pt (brought back by an earlier session), else fresh; wait;
#       collect
#   bash tools/gpu_fig7.sh more OUT CALL_SECONDS          # the runs go on; collected at the end of the call
#   bash tools/gpu_fig7.sh eval OUT CALL_SECONDS          # zero-shot goal following of EVAL_SKILLS; collect
#   bash tools/gpu_fig7.sh stop OUT CALL_SECONDS [NAME...] # SIGINT to the named runs (skill or downstream; all
#       without names): each saves interrupted.pt as its latest.pt; wait for them; collect. To free the GPU for the
#       others, or to bring back the checkpoints of runs that cannot finish before the machine goes
#   bash tools/gpu_fig7.sh restore-cache WARP_CACHE_TGZ   # before the first run on a fresh machine: the Warp kernel
#       cache an earlier call brought back (warp_cache.tgz), so that mujoco-warp is not compiled again (242 s on
#       the H100 of 2026-12-16). Carry it in a call of its own (with the bundle's half it exceeds one transfer)
#
# CALL_SECONDS is cut to FIG7_CALL_LIMIT (600, the device's limit on one call) minus 15 s. The runs are left
# FIG7_COLLECT_SECONDS (default 90) before CALL_SECONDS for the collection: with seven runs sharing the machine
# (2026-12-24, H200) it took more than the 55 s it had then, the call ran out and nothing came back.
# The machine goes back after 30 s without a call: a call that ran out, or any pause between calls, loses every run.
# EVAL_OVERRIDES adds Hydra overrides to the eval phase (e.g. "eval.goal.learned.batch_size=8192" for 4,096 worlds).
# SKILL_OVERRIDES adds Hydra overrides to every skill run (e.g. "algo.discriminator.input_scale=1.0", the paper's metric, not the default since 2026-12-19).
# SKILL_PLAN names a file of skill runs, one per line `NAME EXPERIMENT [OVERRIDES...]` (e.g. `sasd_t150 sasd_eps005
# env.episode_length=150`; tools/fig7_plans/skills/*.txt); without it the two runs `sasd sasd_eps005` and `sd sd`.
# Skills come from this machine's skill runs, else from SKILLS_<NAME> (SKILLS_SASD, SKILLS_SD, SKILLS_SASD_T150: slim
# checkpoints, e.g. those a session committed under results/checkpoints/). A plan line is `NAME TASK METHOD SEED
# ENV_STEPS [OVERRIDES...]`, METHOD saferl or the NAME of a repertoire (sasd, sd, or one of SKILL_PLAN: HRL on it).
# EVAL_SKILLS (default "sasd sd") names the repertoires the eval phase compares. Every run uses NUM_WORLDS (default
# 4096) worlds.
#
# What comes back (at most 8 files, 16 MiB each): session.log, logs.tgz (nvidia-smi, versions, every log, the
# eval), runs.tgz (TensorBoard events and configs of every run), skills.tgz (the slim skill checkpoints and
# their runs' events; without the safety critics, `--keep policy`, when those make it exceed 15 MiB), hrl_ckpts.tgz
# (each downstream run's latest.pt, optimiser states included, so that a later session resumes exactly; split into
# .aa/.ab when over 15 MB; the smallest first, up to FIG7_CKPT_MB = 44 MB (45 at most) and to what the call's other
# files leave of 60 MB, since the device sends back about 64 MB a call and a lost part spoils the archive: SafeRL's
# checkpoints, 25 MB each with its safety critic, are the first left out; session.log names those), warp_cache.tgz
# (once, if under 15 MB).
# A skill run's full checkpoint (28 MB with its optimiser states) does not fit beside them: `skills` resumes one
# from RESUME_DIR/skill_<name>.pt, but bringing it back is left to a call of its own.
set -uo pipefail
if [ "${1:-}" = restore-cache ]; then
  mkdir -p ~/.cache && tar xzf "${2:?WARP_CACHE_TGZ}" -C ~/.cache && du -sm ~/.cache/warp && exit 0
  exit 1
fi
phase=${1:?skills|hrl|more|eval|stop|restore-cache}; out=${2:?OUT}; call_seconds=${3:?CALL_SECONDS}
here="$(cd "$(dirname "$0")/.." && pwd)"
work=${FIG7_WORK:-/tmp/fig7}; skills=$work/skills; runs=$work/runs
t0=$(date +%s)
mkdir -p "$out" "$skills" "$runs" "$work/logs"
# The device stops a call at its limit (600 s) and then sends nothing back: a CALL_SECONDS at or past it would lose
# the call's whole collection (it did on 2026-12-22). FIG7_CALL_LIMIT names another limit (a machine of one's own).
call_limit=${FIG7_CALL_LIMIT:-600}
if ! [[ "$call_seconds" =~ ^[0-9]+$ ]] || [ "$call_seconds" -lt 1 ]; then
  echo "[gpu_fig7] CALL_SECONDS must be a whole number of seconds > 0, got '$call_seconds'" >&2; exit 2
fi
if [ "$call_seconds" -gt $(( call_limit - 15 )) ]; then
  echo "[gpu_fig7] CALL_SECONDS $call_seconds leaves no time to collect before the call's limit of $call_limit s:" \
    "using $(( call_limit - 15 )) (FIG7_CALL_LIMIT sets the limit)" | tee -a "$out/session.log" >&2
  call_seconds=$(( call_limit - 15 ))
fi
deadline=$(( t0 + call_seconds ))
collect_margin=${FIG7_COLLECT_SECONDS:-90}
if ! [[ "$collect_margin" =~ ^[0-9]+$ ]]; then
  echo "[gpu_fig7] FIG7_COLLECT_SECONDS must be a whole number of seconds, got '$collect_margin'" >&2; exit 2
fi
export PYTHONUNBUFFERED=1
num_worlds=${NUM_WORLDS:-4096}; device=${DEVICE:-cuda}  # DEVICE=cpu NUM_WORLDS=16: a dry run here
tag=gpu_fig7
# shellcheck source=tools/gpu_call_lib.sh
source "$here/tools/gpu_call_lib.sh"
skill_pids() { ls "$skills"/*.pid 2>/dev/null; }
run_pids() { ls "$runs"/*.pid 2>/dev/null; }

skill_plan() {  # the skill runs, `NAME EXPERIMENT [OVERRIDES...]` per line, comments and blank lines dropped
  if [ -n "${SKILL_PLAN:-}" ]; then grep -Ev '^[[:space:]]*(#|$)' "$SKILL_PLAN"; else printf 'sasd sasd_eps005\nsd sd\n'; fi
}

slim_skills() {  # the latest checkpoint of each skill run of this machine, without what HRL does not need
  local ck name
  for ck in "$skills"/*/checkpoints/latest.pt; do
    [ -f "$ck" ] || continue
    name=${ck#"$skills"/}; name=${name%%/*}
    [ "$skills/$name.pt" -nt "$ck" ] && continue  # slimmed since its last save
    python3 "$here/tools/slim_checkpoint.py" "$ck" "$skills/$name.pt" --keep skills 2>> "$out/session.log"
  done
}

send_checkpoints() {  # the runs' latest.pt, smallest first, as many as fit: a part the device drops spoils the rest
  rm -f "$out"/hrl_ckpts.tgz*
  [ -d "$work/ckpts" ] && compgen -G "$work/ckpts/*.pt" > /dev/null || return 0
  local mib=$(( 1024 * 1024 )) used cap total=0 size name kept=() left_out=()
  used=$(du -cb "$out" | tail -n 1 | cut -f 1)  # what this call already sends beside them (about 64 MB in all)
  cap=$(( ${FIG7_CKPT_MB:-44} * mib )); [ "$cap" -gt $(( 45 * mib )) ] && cap=$(( 45 * mib ))  # 3 parts: 8 files
  [ $(( 60 * mib - used )) -lt "$cap" ] && cap=$(( 60 * mib - used ))
  while read -r size name; do
    if [ $(( total + size )) -le "$cap" ]; then kept+=("$name"); total=$(( total + size )); else left_out+=("$name"); fi
  done < <(cd "$work/ckpts" && stat -c '%s %n' -- *.pt | sort -n)
  [ ${#left_out[@]} -gt 0 ] && log "checkpoints not sent (over $(( cap / mib )) MiB, FIG7_CKPT_MB=${FIG7_CKPT_MB:-44} and \
what else this call sends): ${left_out[*]}"
  [ ${#kept[@]} -gt 0 ] || return 0
  tar czf "$work/hrl_ckpts.tgz" -C "$work/ckpts" "${kept[@]}"
  if [ "$(stat -c %s "$work/hrl_ckpts.tgz")" -gt $(( 15 * mib )) ]; then
    split -b 15M "$work/hrl_ckpts.tgz" "$out/hrl_ckpts.tgz."
  else
    cp "$work/hrl_ckpts.tgz" "$out/"
  fi
}

send_skills() {  # skills.tgz: the slim checkpoints with their safety critics when under 15 MiB, else without them
  # (three repertoires with their critics, 8 MB each, did not come back on 2026-12-24: the device drops a file over
  # 16 MiB); the critics stay on the machine for `eval`, the policies and phi are what HRL and the tree need
  local mib=$(( 1024 * 1024 )) ck name policies=$work/skills_policy
  tar czf "$out/skills.tgz" -C "$skills" --exclude=checkpoints --exclude='*.pid' . 2>/dev/null
  [ "$(stat -c %s "$out/skills.tgz" 2>/dev/null || echo 0)" -le $(( 15 * mib )) ] && return 0
  mkdir -p "$policies"
  for ck in "$skills"/*.pt; do
    [ -f "$ck" ] || continue
    name=$(basename "$ck")
    [ "$policies/$name" -nt "$ck" ] && continue
    python3 "$here/tools/slim_checkpoint.py" "$ck" "$policies/$name" --keep policy 2>> "$out/session.log" > /dev/null
  done
  # beside the policy copies, the runs' other files as before (logs, events, configs)
  tar cf - -C "$skills" --exclude=checkpoints --exclude='*.pid' --exclude='./*.pt' . 2>/dev/null | tar xf - -C "$policies"
  tar czf "$out/skills.tgz" -C "$policies" . 2>/dev/null
  local size; size=$(stat -c %s "$out/skills.tgz" 2>/dev/null || echo 0)
  log "skills.tgz: the slim checkpoints with their safety critics exceed 15 MiB: sent without them (--keep policy," \
      "$(( size / mib )) MiB); the full ones stay in $skills"
  [ "$size" -le $(( 15 * mib )) ] || log "skills.tgz is still over 15 MiB: the device will drop it (fewer repertoires a call)"
}

collect() {
  local started; started=$(date +%s)
  slim_skills
  send_skills
  tar czf "$out/runs.tgz" -C "$runs" --exclude=checkpoints --exclude='*.pid' . 2>/dev/null
  (cd "$runs" && ls -d */checkpoints/latest.pt 2>/dev/null | while read -r ck; do
     name=${ck%%/*}; mkdir -p "$work/ckpts"; cp -L "$ck" "$work/ckpts/$name.pt"; done)
  send_warp_cache
  cp "$skills"/*.log "$runs"/*.log "$work/logs/" 2>/dev/null
  tar czf "$out/logs.tgz" -C "$work/logs" . 2>/dev/null
  send_checkpoints  # last: into what is left of the call's transfer
  for f in "$skills"/*.log "$runs"/*.log; do
    [ -f "$f" ] && log "$(basename "$f" .log): $(grep -E '^\[(train|hrl)\] (iteration|done)' "$f" | tail -n 1 | cut -c 1-220)"
  done
  log "collected in $(( $(date +%s) - started )) s"
}

skills_for() {  # the slim checkpoint of a repertoire: this machine's, else SKILLS_<NAME> (SKILLS_SASD, SKILLS_SD, ...)
  local name=$1 var="SKILLS_${1^^}"
  if [ "${FIG7_SKILLS:-}" != given ] && [ -f "$skills/$name.pt" ]; then echo "$skills/$name.pt"; else echo "${!var:-}"; fi
}

start_skills() {  # start_skills ITERATIONS WORLDS SEED [RESUME_DIR]: the runs of skill_plan, detached; resumed where possible
  local iterations=$1 n=$2 seed=$3 resume_dir=${4:-} name exp extra resume
  [ -z "${SKILL_PLAN:-}" ] || [ -f "$SKILL_PLAN" ] || { log "no skill plan file $SKILL_PLAN"; exit 2; }
  nvidia-smi > "$work/logs/nvidia-smi.txt" 2>&1
  python3 -c "import torch; from importlib.metadata import version as v; print({p: v(p) for p in \
('torch', 'warp-lang', 'newton', 'mujoco-warp', 'rsl-rl-lib')}, torch.cuda.get_device_name(0))" > "$work/logs/versions.txt" 2>&1
  log "versions: $(tail -n 1 "$work/logs/versions.txt")"
  warm "$work/logs/warm.log"
  while read -r name exp extra; do
    running "$skills/$name.pid" && continue
    resume=()
    if [ -f "$skills/$name/checkpoints/latest.pt" ]; then resume=(resume="$skills/$name/checkpoints/latest.pt")
    elif [ -n "$resume_dir" ] && [ -f "$resume_dir/skill_$name.pt" ]; then resume=(resume="$resume_dir/skill_$name.pt")
    fi
    # shellcheck disable=SC2086
    detach 1700 "$skills/$name.log" "$skills/$name.pid" python3 -m safe_skills train +experiment=$exp env.num_envs="$n" \
      device="$device" seed="$seed" train.max_iterations="$iterations" train.save_interval=25 hydra.run.dir="$skills/$name" \
      "${resume[@]}" ${SKILL_OVERRIDES:-} $extra
    log "skills $name started: $exp, $n worlds, $iterations iterations, seed $seed ${resume[*]} ${SKILL_OVERRIDES:-} $extra"
  done < <(skill_plan)
}

start_runs() {  # start_runs PLAN [RESUME_DIR]: every unfinished run of PLAN, detached, resumed where possible
  local plan=$1 resume_dir=${2:-} launched=0 name task method seed steps extra dir sk
  warm "$work/logs/warm.log"
  while read -r name task method seed steps extra; do
    [[ -z "$name" || "$name" == \#* ]] && continue
    dir=$runs/$name
    if grep -q '^\[hrl\] done' "$runs/$name.log" 2>/dev/null; then continue; fi
    running "$runs/$name.pid" && continue
    args=(task="$task" seed="$seed" env.num_envs="$num_worlds" device="$device" train.max_env_steps="$steps"
          train.save_interval=10 hydra.run.dir="$dir")
    case "$method" in
      saferl) args+=(algo=saferl) ;;
      *) if [ "${FIG7_SKILLS:-}" != given ] && running "$skills/$method.pid"; then  # not on half-trained skills
           log "$name: its skills ($method) are still training here: not started (repeat this hrl call later)"
           continue
         fi
         sk=$(skills_for "$method")
         [ -f "$sk" ] || { log "$name: no skills $method (a skill run of this machine or SKILLS_${method^^})"; continue; }
         args+=(skills="$sk") ;;
    esac
    if [ -f "$dir/checkpoints/latest.pt" ]; then args+=(resume="$dir/checkpoints/latest.pt")
    elif [ -n "$resume_dir" ] && [ -f "$resume_dir/$name.pt" ]; then args+=(resume="$resume_dir/$name.pt")
    fi
    # shellcheck disable=SC2086
    detach 1700 "$runs/$name.log" "$runs/$name.pid" python3 -m safe_skills hrl "${args[@]}" $extra
    launched=$(( launched + 1 ))
    log "$name started: $task, $method, seed $seed, $steps env steps $extra"
  done < "$plan"
  log "$launched runs started"
}

case "$phase" in
  skills)
    start_skills "${4:?SKILL_ITERATIONS}" "${5:-4096}" "${6:-0}" "${7:-}"
    wait_for "$collect_margin" $(skill_pids)
    collect ;;
  hrl)
    plan=${4:?PLAN}; resume_dir=${5:-}
    [ -f "$plan" ] || { log "no plan file $plan"; exit 2; }
    if [ "${FIG7_SKILLS:-}" != given ] && running $(skill_pids); then  # FIG7_SKILLS=given: SKILLS_* only
      log "waiting for the skills to finish"; wait_for 120 $(skill_pids)
    fi
    slim_skills
    start_runs "$plan" "$resume_dir"  # a run on a repertoire still training here waits for a later hrl call
    wait_for "$collect_margin" $(skill_pids) $(run_pids)
    collect ;;
  more)
    wait_for "$collect_margin" $(skill_pids) $(run_pids)
    collect ;;
  eval)
    cks=""; for name in ${EVAL_SKILLS:-sasd sd}; do cks="$cks${cks:+,}$(skills_for "$name")"; done
    timeout $(( $(left) - collect_margin )) python3 -m safe_skills eval "checkpoints=[$cks]" device="$device" \
      "eval.steps_per_skill=[25]" eval.render.enabled=false "eval.goal.replan_every=[1,5,25]" \
      hydra.run.dir="$work/logs/eval" ${EVAL_OVERRIDES:-} > "$work/logs/eval.log" 2>&1
    log "eval exit $?: $(grep 'goal following' "$work/logs/eval.log" | tr '\n' ';' | cut -c 1-600)"
    collect ;;
  stop)
    shift 3; names=("$@"); targets=()
    if [ ${#names[@]} -eq 0 ]; then mapfile -t targets < <(skill_pids; run_pids)
    else
      for name in "${names[@]}"; do
        if [ -f "$skills/$name.pid" ]; then targets+=("$skills/$name.pid")
        elif [ -f "$runs/$name.pid" ]; then targets+=("$runs/$name.pid")
        else log "stop: no run $name on this machine (skill runs: $(cd "$skills" && ls *.pid 2>/dev/null | tr '\n' ' ')" \
                 "downstream: $(cd "$runs" && ls *.pid 2>/dev/null | tr '\n' ' '))"; fi
      done
    fi
    interrupt "${targets[@]}"
    wait_for "$collect_margin" "${targets[@]}"
    running "${targets[@]}" && log "stop: some runs had not saved by the collection"
    collect ;;
  *) echo "unknown phase $phase (skills, hrl, more, eval, stop or restore-cache)" >&2; exit 2 ;;
esac
log "done"
