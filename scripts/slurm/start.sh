#!/usr/bin/env bash
# Starts a throwaway single-node Slurm cluster (munged + slurmctld + slurmd) whose every file —
# config, munge key and socket, state, spool, pid and log files — lives under DIR, so a test can
# start it on a fresh machine and remove it without touching /etc, /run or /var. Prints the
# variables a client needs (`eval "$(scripts/slurm/start.sh DIR)"`); stop with scripts/slurm/stop.sh DIR.
# Needs root and Debian's slurm-wlm and munge packages (scripts/setup.sh installs them).
#
# No cgroups: CI machines and containers often have no writable or delegated cgroup tree, and
# Slurm's cgroup plugins then fail to start slurmd. proctrack/linuxproc (tracks a job's processes
# through /proc's parent links), task/none and jobacct_gather/none load no cgroup code at all.
set -euo pipefail

export PATH="$PATH:/usr/sbin:/usr/bin:/sbin:/bin"  # the daemons are in /usr/sbin
die() { echo "slurm: $*" >&2; exit 1; }
[ $# -eq 1 ] && [[ "$1" == /* ]] || die "usage: start.sh DIR (an absolute path)"
dir=${1%/}
[ "$(id -u)" -eq 0 ] || die "must run as root (the daemons and the jobs run as root)"
for b in munged slurmctld slurmd sinfo sbatch; do
  command -v "$b" >/dev/null || die "$b not found; run scripts/setup.sh"
done
# A unix socket's path may hold at most 107 bytes.
sock="$dir/munge/munge.socket.2"
[ ${#sock} -lt 108 ] || die "DIR is too long for munge's socket path ($sock)"
if [ -f "$dir/slurmctld.pid" ] && kill -0 "$(cat "$dir/slurmctld.pid")" 2>/dev/null; then
  die "a cluster is already running in $dir (scripts/slurm/stop.sh $dir first)"
fi

# If anything below fails, stop what was started and show the end of the logs.
fail() {
  echo "slurm: $*" >&2
  for log in "$dir"/*.log "$dir/daemons.out"; do [ -s "$log" ] && { echo "--- $log" >&2; tail -n 15 "$log" >&2; }; done
  bash "$(dirname "$0")/stop.sh" "$dir" >&2 || true
  exit 1
}

# munged checks that the directories of its socket, key and log are not writable by others and
# that the socket's directory is searchable by all, so DIR and its subdirectories are 0755.
rm -rf "$dir/state" "$dir/spool" "$dir/munge"
mkdir -p "$dir/state" "$dir/spool" "$dir/munge"
chmod 0755 "$dir" "$dir/state" "$dir/spool" "$dir/munge"
(umask 077; head -c 1024 /dev/urandom >"$dir/munge/munge.key")

# Two free TCP ports below Linux's ephemeral range (32768-60999), so no outgoing connection can
# take them: pick at random, skip any port /proc/net/tcp{,6} shows in use (any state).
used=$(awk 'NR > 1 { split($2, a, ":"); print a[2] }' /proc/net/tcp /proc/net/tcp6 2>/dev/null || true)
ports=()
while [ ${#ports[@]} -lt 2 ]; do
  p=$((20000 + RANDOM % 12000))
  hex=$(printf '%04X' "$p")
  grep -qx "$hex" <<<"$used" || [[ " ${ports[*]-} " == *" $p "* ]] || ports+=("$p")
done

# MinJobAge=86400: keep finished jobs for the cluster's life. `sbatch --wait` takes the highest exit
# code among the array's task records it still finds, so once a failed task's record is purged (the
# default is 300 s after it ends, while its siblings may run on) it exits 0. The price (0 is refused,
# "must be at least 2"): `sbatch --wait` polls after 2 s, 8 s, then every 32 s; a test that wants a
# quick return polls squeue itself. batch_sched_delay=0: jobs start at once, not up to 3 s after
# submission. MailProg: Debian's default, /usr/bin/mail, is absent (an error in the log).
host=$(uname -n); host=${host%%.*}
mem_mb=$(awk '/^MemTotal:/ { print int($2 / 1024 / 2) }' /proc/meminfo)  # half: never "Low RealMemory"
cat >"$dir/slurm.conf" <<CONF
# Written by scripts/slurm/start.sh: a single-node cluster, all files under $dir.
ClusterName=vtitest
SlurmctldHost=$host(127.0.0.1)
SlurmctldPort=${ports[0]}
SlurmdPort=${ports[1]}
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
CredType=cred/munge
AuthInfo=socket=$sock
StateSaveLocation=$dir/state
SlurmdSpoolDir=$dir/spool
SlurmctldPidFile=$dir/slurmctld.pid
SlurmdPidFile=$dir/slurmd.pid
SlurmctldLogFile=$dir/slurmctld.log
SlurmdLogFile=$dir/slurmd.log
SlurmctldDebug=info
SlurmdDebug=info
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/none
MpiDefault=none
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
ReturnToService=2
MaxArraySize=100001
MaxJobCount=200000
MinJobAge=86400
SchedulerParameters=batch_sched_delay=0
MailProg=/bin/true
NodeName=$host NodeAddr=127.0.0.1 CPUs=$(nproc) RealMemory=$mem_mb State=UNKNOWN
PartitionName=debug Nodes=$host Default=YES MaxTime=INFINITE State=UP
CONF

# Daemons get their own session and no inherited stdio: a caller that reads this script's output
# through a pipe would otherwise wait for them to exit. Each daemonises and writes its pid file.
launch() { setsid -w "$@" </dev/null >>"$dir/daemons.out" 2>&1 || fail "$1 failed to start"; }
# SLURM_CONF in each daemon's environment also marks them and the slurmstepd they fork (stop.sh).
export SLURM_CONF="$dir/slurm.conf"
# --force: munged refuses a key, socket or seed file below a group-writable directory (a TMPDIR
# with mode 0775, say) unless forced, and then only warns.
launch munged --force --socket="$sock" --key-file="$dir/munge/munge.key" \
  --pid-file="$dir/munge/munged.pid" --log-file="$dir/munged.log" --seed-file="$dir/munge/munged.seed"
launch slurmctld -f "$SLURM_CONF"
launch slurmd -f "$SLURM_CONF"

alive() { local p; p=$(cat "$dir/$1.pid" 2>/dev/null) && kill -0 "$p" 2>/dev/null; }
start=$SECONDS
until [ "$(sinfo -h -N -n "$host" -o '%T' 2>/dev/null)" = idle ]; do
  # A daemon that dies on a bad setting logs why; say so now rather than after the timeout.
  if [ $((SECONDS - start)) -ge 2 ]; then
    for d in slurmctld slurmd; do alive $d || fail "$d exited at start (see $dir/$d.log)"; done
  fi
  [ $((SECONDS - start)) -lt 60 ] || fail "node $host not idle after 60 s (sinfo: $(sinfo -h -N -o '%T %E' 2>&1 | head -n 1))"
  sleep 0.5
done
echo "export SLURM_CONF=$SLURM_CONF"
