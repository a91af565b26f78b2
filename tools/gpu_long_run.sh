#!/usr/bin/env bash
# A training run longer than one GPU machine lives (issue 20: SASD epsilon 0.05 at 16,384 worlds for 500 M env
# steps), resumed exactly across device calls and sessions from what came back. One run per NAME, detached so
# that it outlives the call that started it; every call ends by collecting its newest full checkpoint (optimiser
# states, lambda, the skill sampler: what `resume=` needs to go on exactly), split into 15 MB parts.
#
#   bash tools/gpu_long_run.sh start OUT CALL_SECONDS NAME EXPERIMENT NUM_ENVS MAX_ENV_STEPS [RESUME_DIR] [OVERRIDES...]
#       warm Warp's kernel cache, then train `+experiment=EXPERIMENT` with NUM_ENVS worlds up to MAX_ENV_STEPS env
#       steps in all (resume included), resumed from this machine's run if it has one, else from
#       RESUME_DIR/NAME.pt.* (the parts an earlier call brought back; "-" for none), else fresh; wait; collect
#   bash tools/gpu_long_run.sh more OUT CALL_SECONDS       # the runs go on; collected at the end of the call
#   bash tools/gpu_long_run.sh stop OUT CALL_SECONDS       # SIGINT to every run (each saves interrupted.pt), collect
#   bash tools/gpu_long_run.sh join PARTS_DIR NAME [DEST]  # here: the parts back into one checkpoint (DEST: NAME.pt)
#
# Several NAMEs may run side by side on one card (call `start` once per NAME, in one command: `start A ... &&
# start B ...` with CALL_SECONDS 1 for all but the last). What comes back (at most 8 files, 16 MiB each):
# session.log, runs.tgz (TensorBoard events, configs and logs of every run), checksums.sha256 (one line per run),
# NAME.pt.aa, NAME.pt.ab, ... per run (28 MB for SASD's full checkpoint: two parts each, so two runs leave room
# for warp_cache.tgz, Warp's kernel cache, sent once per machine if under 15 MB; three runs at most).
#
# To go on in a later session, commit the parts under results/checkpoints/long/ (15 MB each). Every call carries
# the tracked files, and 28 MB of parts beside a 29 MB bundle piece (tools/gpu_bundle_split.sh) and the rest of the
# tree is over a call's 64 MiB, so on the new machine: move results/checkpoints/long out of the tree, call `bash
# .gpu/piece1/stash.sh` up to piece3 (each carrying its folder), move it back, call `mkdir -p /tmp/long_resume && cp
# results/checkpoints/long/* /tmp/long_resume/` (carries nothing else), move it out again, then `source
# .gpu/piece4/setup.sh && bash tools/gpu_long_run.sh start OUT 560 NAME ... /tmp/long_resume` (carry .gpu/piece4),
# each call straight after the last. DEVICE=cpu runs the same on the CPU (a dry run).
set -uo pipefail
phase=${1:?start|more|stop|join}
join_parts() {  # join_parts PARTS_DIR NAME DEST: the parts back into one checkpoint, its checksum checked
  local parts=$1 name=$2 dest=$3
  ls "$parts/$name.pt."?? > /dev/null 2>&1 || { echo "no parts $parts/$name.pt.?? to join" >&2; return 2; }
  cat "$parts/$name.pt."?? > "$dest.tmp" && mv "$dest.tmp" "$dest"
  local want
  want=$(grep -E " $name\.pt\$" "$parts/checksums.sha256" 2>/dev/null | cut -d' ' -f1)
  [ -n "$want" ] || want=$(cut -d' ' -f1 < "$parts/$name.pt.sha256" 2>/dev/null)  # the layout before 2026-12-18
  if [ -n "$want" ] && [ "$(sha256sum < "$dest" | cut -d' ' -f1)" != "$want" ]; then
    echo "$dest: checksum differs from the one in $parts (a part is missing or damaged)" >&2; return 3
  fi
  echo "$dest"
}
if [ "$phase" = join ]; then
  join_parts "${2:?PARTS_DIR}" "${3:?NAME}" "${4:-$2/$3.pt}"; exit
fi
out=${2:?OUT}; call_seconds=${3:?CALL_SECONDS}
here="$(cd "$(dirname "$0")/.." && pwd)"
work=${LONG_RUN_WORK:-/tmp/long_run}
t0=$(date +%s); deadline=$(( t0 + call_seconds ))
mkdir -p "$out" "$work"
export PYTHONUNBUFFERED=1
device=${DEVICE:-cuda}
tag=gpu_long_run
# shellcheck source=tools/gpu_call_lib.sh
source "$here/tools/gpu_call_lib.sh"
pids() { ls "$work"/*.pid 2>/dev/null; }

collect() {  # the newest full checkpoint of every run, split; events, configs and logs
  local dir name ck sums=""
  for dir in "$work"/*/checkpoints; do
    [ -d "$dir" ] || continue
    name=$(basename "$(dirname "$dir")")
    ck=$(ls -t "$dir"/*.pt 2>/dev/null | grep -v '/latest.pt$' | head -n 1)
    [ -n "$ck" ] || continue
    rm -f "$out/$name.pt."??
    split -b 15M "$ck" "$out/$name.pt." || continue
    sums="$sums$(sha256sum < "$ck" | cut -d' ' -f1)  $name.pt"$'\n'
    log "$name: $(basename "$ck") ($(( $(stat -c %s "$ck") / 1048576 )) MiB) in $(ls "$out/$name.pt."?? | wc -l) parts"
  done
  [ -n "$sums" ] && printf '%s' "$sums" > "$out/checksums.sha256"
  # the cache once every kernel a run needs is in it: after a run's first logged iteration
  grep -qs '^\[train\] iteration' "$work"/*.log && send_warp_cache
  tar czf "$out/runs.tgz" -C "$work" --exclude=checkpoints --exclude='*.pid' --exclude='*.resume.pt' \
    --exclude=warm . 2>/dev/null
  for f in "$work"/*.log; do
    [ -f "$f" ] && [ "$(basename "$f")" != warm.log ] && \
      log "$(basename "$f" .log): $(grep -E '^\[train\] (iteration|done|interrupted)' "$f" | tail -n 1 | cut -c 1-240 \
        | grep . || echo 'no iteration logged yet')"
  done
}

case "$phase" in
  start)
    name=${4:?NAME}; experiment=${5:?EXPERIMENT}; num_envs=${6:?NUM_ENVS}; max_steps=${7:?MAX_ENV_STEPS}
    resume_dir=${8:--}; shift $(( $# < 8 ? $# : 8 ))
    dir=$work/$name
    if running "$work/$name.pid"; then log "$name is already running"
    else
      warm "$work/warm.log"
      resume=()
      if [ -f "$dir/checkpoints/latest.pt" ]; then resume=(resume="$dir/checkpoints/latest.pt")
      elif [ "$resume_dir" != - ] && ls "$resume_dir/$name.pt."?? > /dev/null 2>&1; then
        joined=$(join_parts "$resume_dir" "$name" "$work/$name.resume.pt") \
          || { log "$name: could not join the parts in $resume_dir"; exit 3; }
        resume=(resume="$joined")
      fi
      detach 1750 "$work/$name.log" "$work/$name.pid" python3 -m safe_skills train +experiment="$experiment" \
        env.num_envs="$num_envs" device="$device" train.max_env_steps="$max_steps" train.save_interval=25 \
        hydra.run.dir="$dir" "${resume[@]}" "$@"
      log "$name started: +experiment=$experiment, $num_envs worlds, up to $max_steps env steps ${resume[*]} $*"
    fi
    wait_for 45 $(pids)
    collect ;;
  more)
    wait_for 45 $(pids)
    collect ;;
  stop)
    interrupt $(pids)
    log "SIGINT sent; waiting for the checkpoints"
    wait_for 20 $(pids)
    collect ;;
  *) echo "unknown phase $phase (start, more, stop or join)" >&2; exit 2 ;;
esac
log "done"
