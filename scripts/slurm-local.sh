#!/usr/bin/env bash
# A real single-node Slurm on this machine, for the `silo submit` tests (and for trying it by
# hand): Debian's slurmctld + slurmd + munge, started directly (no systemd), torn down by PID.
#   scripts/slurm-local.sh up     install if needed, configure, start, smoke-test (idempotent)
#   scripts/slurm-local.sh down   cancel jobs, stop the daemons, check nothing is left behind
#   scripts/slurm-local.sh status
# Needs root. State lives in $SLURM_LOCAL_DIR (default /var/tmp/silo-slurm: short, because
# slurmstepd's socket path must stay under 108 characters). SLURM_CI_CPUS=N advertises N CPUs.
# The facts behind every step (and the traps) are in ../shared/SLURM.md.
set -euo pipefail

D=${SLURM_LOCAL_DIR:-/var/tmp/silo-slurm}
CONF=/etc/slurm/slurm.conf
NODE=${SLURM_CI_NODE:-$(hostname -s 2>/dev/null || echo node1)}
MUNGE_PID=/run/munge/munged.pid

say() { echo "slurm-local: $*" >&2; }
die() {
  say "error: $*"
  for f in "$D"/log/slurmctld.log "$D"/log/slurmd.log; do
    [ -f "$f" ] && { say "last lines of $f:"; tail -n 15 "$f" >&2; }
  done
  exit 1
}
alive() { [ -f "$1" ] && kill -0 "$(cat "$1")" 2>/dev/null; }

install() {
  if command -v slurmctld >/dev/null && command -v slurmd >/dev/null && command -v sbatch >/dev/null \
     && command -v munged >/dev/null; then
    return
  fi
  [ "$(id -u)" = 0 ] || die "not root: cannot install Slurm (apt-get)"
  say "installing slurmctld slurmd slurm-client munge (Debian packages)"
  local made_policy=0
  if [ ! -e /usr/sbin/policy-rc.d ]; then
    # Keep the packages' scripts from starting services (we start them ourselves).
    printf '#!/bin/sh\nexit 101\n' > /usr/sbin/policy-rc.d; chmod +x /usr/sbin/policy-rc.d; made_policy=1
  fi
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -qq >/dev/null || { [ $made_policy = 1 ] && rm -f /usr/sbin/policy-rc.d; die "apt-get update failed"; }
  apt-get install -y -qq --no-install-recommends slurmctld slurmd slurm-client munge >/dev/null 2>&1 \
    || { [ $made_policy = 1 ] && rm -f /usr/sbin/policy-rc.d; die "apt-get install failed"; }
  [ $made_policy = 1 ] && rm -f /usr/sbin/policy-rc.d
  true
}

start_munge() {
  if alive "$MUNGE_PID" && munge -n 2>/dev/null | unmunge >/dev/null 2>&1; then return; fi
  [ -f /etc/munge/munge.key ] || die "/etc/munge/munge.key is missing (the munge package makes it)"
  chown munge:munge /etc/munge/munge.key && chmod 0400 /etc/munge/munge.key
  mkdir -p /run/munge /var/log/munge /var/lib/munge
  chown munge:munge /run/munge /var/log/munge /var/lib/munge
  chmod 0755 /run/munge
  runuser -u munge -- munged || die "munged did not start"
  for _ in $(seq 50); do munge -n 2>/dev/null | unmunge >/dev/null 2>&1 && return; sleep 0.1; done
  die "munge does not answer (munge -n | unmunge)"
}

write_conf() {
  local c
  c=$(slurmd -C | head -1)   # NodeName=… CPUs=… Boards=… … RealMemory=…
  local mem cpus extra=""
  mem=$(sed -n 's/.*RealMemory=\([0-9]*\).*/\1/p' <<<"$c")
  mem=$(( mem * 9 / 10 ))      # above what slurmd detects, the node drains
  cpus=$(sed -n 's/.*CPUs=\([0-9]*\).*/\1/p' <<<"$c")
  local node_hw
  node_hw=$(sed -e 's/^NodeName=[^ ]* //' -e 's/ *RealMemory=[0-9]*//' -e 's/ *UpTime=.*//' <<<"$c")
  if [ -n "${SLURM_CI_CPUS:-}" ]; then
    node_hw="CPUs=$SLURM_CI_CPUS"; cpus=$SLURM_CI_CPUS; extra="SlurmdParameters=config_overrides"
  fi
  local sock="$D/spool/${NODE}_4294967291.4294967291"
  [ ${#sock} -lt 108 ] || die "state folder $D is too long for slurmstepd's socket path (${#sock} ≥ 108); set SLURM_LOCAL_DIR shorter"
  mkdir -p /etc/slurm "$D/state" "$D/spool" "$D/log"
  cat > "$CONF" <<EOF
# Written by silo's scripts/slurm-local.sh: a single-node cluster on this machine.
ClusterName=silo-local
SlurmctldHost=localhost(127.0.0.1)
AuthType=auth/munge
CredType=cred/munge
SlurmUser=root
SlurmdUser=root
SlurmctldPort=6817
SlurmdPort=6818
StateSaveLocation=$D/state
SlurmdSpoolDir=$D/spool
SlurmctldPidFile=$D/slurmctld.pid
SlurmdPidFile=$D/slurmd.pid
SlurmctldLogFile=$D/log/slurmctld.log
SlurmdLogFile=$D/log/slurmd.log
JobCompType=jobcomp/filetxt
JobCompLoc=$D/log/jobcomp.txt
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
MpiDefault=none
SchedulerType=sched/backfill
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
ReturnToService=2
MinJobAge=600
DependencyParameters=kill_invalid_depend
$extra
NodeName=$NODE NodeAddr=127.0.0.1 $node_hw RealMemory=$mem State=UNKNOWN
PartitionName=debug Nodes=$NODE Default=YES MaxTime=INFINITE State=UP
EOF
  say "configured node $NODE: $cpus CPUs, RealMemory=$mem MB"
}

port_free() { ! (ss -ltnH 2>/dev/null | awk '{print $4}' | grep -qE "[:.]$1\$"); }

up() {
  [ "$(id -u)" = 0 ] || die "not root (the daemons and their state need root)"
  install
  start_munge
  if alive "$D/slurmctld.pid" && alive "$D/slurmd.pid" && scontrol ping 2>/dev/null | grep -q UP; then
    say "already up"; return
  fi
  # Never rewrite the configuration under running daemons.
  if alive "$D/slurmctld.pid" || alive "$D/slurmd.pid"; then
    die "half up (one daemon running): run '$0 down' first"
  fi
  for p in 6817 6818; do port_free $p || die "port $p is taken by another process"; done
  write_conf
  rm -rf "${D:?}/state"/* "${D:?}/spool"/*   # fresh state: no stray jobs come back
  slurmctld || true    # forks first, fails later: watch the pid file and ping instead
  for _ in $(seq 100); do scontrol ping 2>/dev/null | grep -q UP && break; sleep 0.1; done
  scontrol ping 2>/dev/null | grep -q UP || die "slurmctld did not come up"
  slurmd -N "$NODE" || true
  local st=""
  for _ in $(seq 100); do
    st=$(sinfo -h -n "$NODE" -o %t 2>/dev/null | head -1)
    case $st in idle|mix|alloc) break ;; down*|drain*) scontrol update nodename="$NODE" state=resume 2>/dev/null || true ;; esac
    sleep 0.1
  done
  case $st in idle|mix|alloc) ;; *) die "node $NODE is '$st', not idle" ;; esac
  timeout 30 srun -N1 -n1 true || die "srun smoke test failed"
  for _ in $(seq 50); do   # 'completing' for a moment after the smoke test
    [ "$(sinfo -h -n "$NODE" -o %t | head -1)" = idle ] && break; sleep 0.1
  done
  say "up: $(sinfo -h -o '%P %a %D %t' | head -1)"
}

down() {
  if command -v scancel >/dev/null && scontrol ping 2>/dev/null | grep -q UP; then
    scancel --user="$(id -un)" 2>/dev/null || true
    for _ in $(seq 100); do [ -z "$(squeue -h 2>/dev/null)" ] && break; sleep 0.1; done
  fi
  local pids=""
  for f in "$D/slurmd.pid" "$D/slurmctld.pid" "$MUNGE_PID"; do
    alive "$f" && pids="$pids $(cat "$f")"
  done
  [ -n "$pids" ] && kill $pids 2>/dev/null || true
  for _ in $(seq 100); do
    local left=""
    for p in $pids; do kill -0 "$p" 2>/dev/null && left="$left $p"; done
    [ -z "$left" ] && break
    sleep 0.1
  done
  for p in $pids; do kill -0 "$p" 2>/dev/null && kill -9 "$p" 2>/dev/null; done
  local steps
  steps=$(pgrep -x slurmstepd || true)
  if [ -n "$steps" ]; then
    kill $steps 2>/dev/null || true; sleep 1
    steps=$(pgrep -x slurmstepd || true)
    [ -n "$steps" ] && { say "error: slurmstepd left behind: $steps"; exit 1; }
  fi
  say "down"
}

case ${1:-} in
  up) up ;;
  down) down ;;
  status) scontrol ping && sinfo ;;
  *) echo "usage: $0 up|down|status" >&2; exit 2 ;;
esac
