#!/usr/bin/env bash
# Stops what scripts/slurm/start.sh DIR started: slurmctld, slurmd and munged (by their pid files
# under DIR), then any job still running. Idempotent: exits 0 whatever is already stopped.
set -uo pipefail  # no -e: a step that finds nothing to stop fails, harmlessly
[ $# -eq 1 ] || { echo "usage: stop.sh DIR" >&2; exit 2; }
dir=${1%/}
# Running, not a zombie: killed processes stay in /proc until their parent (here PID 1) reaps them.
running() { local s; { read -r s <"/proc/$1/stat"; } 2>/dev/null || return 1; s=${s##*) }; [ "${s:0:1}" != Z ]; }

# A pid file's number counts only while that process has DIR on its command line: after a crash
# the number may belong to some other process. SIGTERM all three at once (each takes 1-2 s to
# exit), wait up to 10 s, then SIGKILL.
pids=()
for f in slurmctld.pid slurmd.pid munge/munged.pid; do
  p=$(cat "$dir/$f" 2>/dev/null) && [[ $p =~ ^[0-9]+$ ]] || continue
  tr '\0' ' ' 2>/dev/null <"/proc/$p/cmdline" | grep -qF "$dir/" && kill -TERM "$p" 2>/dev/null && pids+=("$p")
done
for _ in $(seq 50); do
  alive=0; for p in ${pids[@]+"${pids[@]}"}; do running "$p" && alive=1; done
  [ $alive -eq 0 ] && break; sleep 0.2
done
for p in ${pids[@]+"${pids[@]}"}; do kill -KILL "$p" 2>/dev/null; done

# A running job outlives slurmd: its slurmstepd stays. With the daemons gone no new one can start,
# so SIGKILL each slurmstepd of this cluster (it has SLURM_CONF=DIR/slurm.conf from slurmd's
# environment) and all its descendants, the job's processes (found through /proc/*/stat's parent
# field). Not scancel: that needs the daemons and waits KillWait (30 s) for a job to exit.
declare -A kids=()
for f in /proc/[0-9]*/stat; do
  { read -r s <"$f"; } 2>/dev/null || continue
  p=${s%% *}; s=${s##*) }; s=${s#* }; kids[${s%% *}]+=" $p"
done
queue=()
for e in /proc/[0-9]*/environ; do
  p=${e#/proc/}; p=${p%/environ}
  [ "$(cat "/proc/$p/comm" 2>/dev/null)" = slurmstepd ] || continue
  tr '\0' '\n' 2>/dev/null <"$e" | grep -qxF "SLURM_CONF=$dir/slurm.conf" && queue+=("$p")
done
while [ ${#queue[@]} -gt 0 ]; do
  p=${queue[0]}; queue=("${queue[@]:1}")
  kill -KILL "$p" 2>/dev/null && pids+=("$p")
  read -ra more <<<"${kids[$p]-}"; queue+=(${more[@]+"${more[@]}"})
done
# Give PID 1 up to 5 s to reap them all, so that a `pgrep` right after this finds nothing.
for _ in $(seq 25); do
  left=0; for p in ${pids[@]+"${pids[@]}"}; do [ -e "/proc/$p" ] && left=1; done
  [ $left -eq 0 ] && break; sleep 0.2
done
exit 0
