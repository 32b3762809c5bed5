#!/usr/bin/env bash
# A single-node Slurm on this machine, for tests/slurm.rs (and for trying `laneplay sweep --slurm`
# without a cluster): munge, slurmctld and slurmd from Debian's packages, one node of this
# machine's cores, state and logs in one folder.
#
#   scripts/slurm-local.sh install        apt-get install slurm-wlm munge (as root)
#   scripts/slurm-local.sh start DIR [CTLD_PORT SLURMD_PORT]
#                                         write DIR/slurm.conf, start the daemons, wait for the node
#                                         (ports default to Slurm's 6817 and 6818)
#   scripts/slurm-local.sh stop DIR       stop them
#
# Then `export SLURM_CONF=DIR/slurm.conf` for sbatch, squeue, scancel.
set -euo pipefail
cmd="${1:-}"
case "$cmd" in
  install)
    if ! command -v slurmctld >/dev/null || ! command -v munged >/dev/null; then
      if [ "$(id -u)" -ne 0 ]; then
        echo "slurm-local.sh: Slurm is missing and installing it needs root (apt-get install slurm-wlm munge)" >&2
        exit 1
      fi
      apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq slurm-wlm munge >/dev/null
    fi
    ;;
  start)
    dir="$(realpath -m "${2:?give the folder for the state of the cluster}")"
    mkdir -p "$dir/state" "$dir/spool" "$dir/log"
    for tool in munged slurmctld slurmd sinfo; do
      command -v "$tool" >/dev/null || { echo "$tool not found: run scripts/slurm-local.sh install (Debian's slurm-wlm and munge)" >&2; exit 2; }
    done
    # munge: one key for this machine, the daemon if it is not running yet.
    if ! munge -n >/dev/null 2>&1; then
      mkdir -p /etc/munge /run/munge /var/log/munge /var/lib/munge
      [ -f /etc/munge/munge.key ] || /usr/sbin/mungekey -c -f
      chown -R munge:munge /etc/munge /run/munge /var/log/munge /var/lib/munge
      chmod 400 /etc/munge/munge.key
      su -s /bin/sh munge -c /usr/sbin/munged
      for _ in $(seq 1 50); do munge -n >/dev/null 2>&1 && break; sleep 0.1; done
    fi
    host="$(hostname -s)"
    cat > "$dir/slurm.conf" <<CONF
ClusterName=laneplay
SlurmctldHost=$host
SlurmctldPort=${3:-6817}
SlurmdPort=${4:-6818}
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
StateSaveLocation=$dir/state
SlurmdSpoolDir=$dir/spool
SlurmctldPidFile=$dir/slurmctld.pid
SlurmdPidFile=$dir/slurmd.pid
SlurmctldLogFile=$dir/log/slurmctld.log
SlurmdLogFile=$dir/log/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SchedulerType=sched/backfill
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
ReturnToService=2
MpiDefault=none
JobAcctGatherType=jobacct_gather/none
NodeName=$host CPUs=$(nproc) State=UNKNOWN
PartitionName=debug Nodes=$host Default=YES MaxTime=INFINITE State=UP
CONF
    export SLURM_CONF="$dir/slurm.conf"
    slurmctld -f "$SLURM_CONF"
    slurmd -f "$SLURM_CONF"
    for _ in $(seq 1 100); do
      sinfo -h -o %t 2>/dev/null | grep -qE '^(idle|mix|alloc)' && exit 0
      sleep 0.2
    done
    echo "the local Slurm did not come up: see $dir/log" >&2
    exit 1
    ;;
  stop)
    dir="$(realpath -m "${2:?give the folder of the cluster}")"
    for pid in "$dir/slurmd.pid" "$dir/slurmctld.pid"; do
      [ -f "$pid" ] && kill "$(cat "$pid")" 2>/dev/null || true
    done
    ;;
  *)
    sed -n '2,13p' "$0" | sed 's/^# \{0,1\}//'
    exit 2
    ;;
esac
