# Shared by the scripts that spread detached runs over GPU device calls (tools/gpu_fig7.sh, tools/gpu_long_run.sh);
# sourced, not run. The caller sets: tag (the log prefix), t0 and deadline (epoch seconds of the call's start and
# end), out (where session.log goes), work (this machine's scratch folder) and device.

log() { echo "[$tag] $(( $(date +%s) - t0 )) s: $*" | tee -a "$out/session.log"; }
left() { echo $(( deadline - $(date +%s) )); }
running() { for f in "$@"; do [ -f "$f" ] && kill -0 "$(cat "$f")" 2>/dev/null && return 0; done; return 1; }

wait_for() {  # wait_for MARGIN_SECONDS PIDFILES...: until they exit or the call is nearly over
  local margin=$1; shift
  while running "$@" && [ "$(left)" -gt "$margin" ]; do sleep 5; done
}

detach() {  # detach SECONDS LOG PIDFILE command...: outlives the call; one SIGINT after SECONDS saves the run
  local seconds=$1 logf=$2 pidf=$3; shift 3
  setsid nohup timeout -s INT "$seconds" "$@" >> "$logf" 2>&1 < /dev/null &
  echo $! > "$pidf"  # timeout's pid: signal it alone (it passes one signal on; the group would get two)
}

interrupt() {  # interrupt PIDFILES...: one SIGINT to each running run's timeout (detach's pid file), which passes it on
  # and the run saves interrupted.pt; signalling the group would send two, and the second stops it unsaved
  local f; for f in "$@"; do running "$f" && kill -INT "$(cat "$f")" 2>/dev/null && log "SIGINT to $(basename "$f" .pid)"; done
}
warm() {  # warm LOGFILE: compile mujoco-warp's kernels once per machine, before several processes would each compile them
  [ -f "$work/warmed" ] && return 0
  log "warming Warp's kernel cache (one 2-step rollout)"
  python3 -m safe_skills rollout env.num_envs=64 rollout.steps=2 device="$device" hydra.run.dir="$work/warm" \
    > "$1" 2>&1; local rc=$?; log "warm exit $rc"
  [ $rc -eq 0 ] && touch "$work/warmed"
}

send_warp_cache() {  # once per machine: Warp's kernel cache to OUT/warp_cache.tgz if under 15 MB, so that a later
  # machine of the same card family restores it (`tools/gpu_fig7.sh restore-cache`) instead of compiling again
  [ -f "$work/warp_cache_sent" ] || [ ! -d ~/.cache/warp ] && return 0
  tar czf "$out/warp_cache.tgz" -C ~/.cache warp 2>/dev/null
  if [ "$(stat -c %s "$out/warp_cache.tgz")" -gt $(( 15 * 1024 * 1024 )) ]; then
    log "Warp's cache is over 15 MB compressed; not sent"; rm -f "$out/warp_cache.tgz"
  else touch "$work/warp_cache_sent"; log "warp_cache.tgz: $(( $(stat -c %s "$out/warp_cache.tgz") / 1048576 )) MiB"; fi
}
