#!/usr/bin/env bash
# Start a single-node Slurm cluster on this machine (localhost), for the cluster tests; idempotent.
#
# Needs root and Debian's packages (apt-get install -y slurm-wlm munge). Writes /etc/slurm/slurm.conf only
# when there is none or it is one this script wrote (a real cluster's file is never touched), keeps the
# daemons' state and logs in $VLA_SLURM_STATE (default /var/tmp/vla-slurm), starts munged (as user munge),
# slurmctld and slurmd, and waits until `sinfo` reports the node idle. scripts/ci/slurm_down.sh stops them.
set -euo pipefail

STATE=${VLA_SLURM_STATE:-/var/tmp/vla-slurm}
CONF=/etc/slurm/slurm.conf
MARK="# written by vla-lie-head scripts/ci/slurm_up.sh"

die() { echo "slurm_up: $*" >&2; exit 1; }
[ "$(id -u)" = 0 ] || die "needs root (it starts munged, slurmctld and slurmd)"
for exe in munged slurmctld slurmd sinfo; do
  command -v "$exe" >/dev/null || die "$exe not found: apt-get install -y slurm-wlm munge"
done
if [ -f "$CONF" ] && ! grep -qF "$MARK" "$CONF"; then
  die "$CONF exists and was not written by this script: this machine has its own Slurm; not touching it"
fi

if sinfo -h -o %T 2>/dev/null | grep -qE '^idle|^mixed|^allocated'; then
  echo "slurm_up: already running ($(sinfo -h -o '%P %D %T'))"
  exit 0
fi

mkdir -p "$STATE/ctld" "$STATE/slurmd" /run/munge /var/log/munge /var/lib/munge /etc/munge
chown munge:munge /run/munge /var/log/munge /var/lib/munge /etc/munge
chmod 0700 /etc/munge /var/log/munge /var/lib/munge
chmod 0755 /run/munge
if [ ! -s /etc/munge/munge.key ]; then
  dd if=/dev/urandom of=/etc/munge/munge.key bs=1024 count=1 status=none
fi
chown munge:munge /etc/munge/munge.key
chmod 0400 /etc/munge/munge.key
alive() { [ -f "$1" ] && kill -0 "$(cat "$1")" 2>/dev/null; }   # a daemon by its pid file (no procps needed)
if ! alive /run/munge/munged.pid; then
  runuser -u munge -- /usr/sbin/munged --force
fi

node=$(hostname -s)
cpus=$(nproc)
mkdir -p /etc/slurm
cat > "$CONF" <<CONFEOF
$MARK
ClusterName=vla-ci
SlurmctldHost=$node(127.0.0.1)
SlurmUser=root
AuthType=auth/munge
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
SchedulerType=sched/backfill
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
MpiDefault=none
ReturnToService=2
JobRequeue=1
KillWait=5
StateSaveLocation=$STATE/ctld
SlurmdSpoolDir=$STATE/slurmd
SlurmctldPidFile=$STATE/slurmctld.pid
SlurmdPidFile=$STATE/slurmd.pid
SlurmctldLogFile=$STATE/slurmctld.log
SlurmdLogFile=$STATE/slurmd.log
NodeName=$node NodeAddr=127.0.0.1 CPUs=$cpus State=UNKNOWN
PartitionName=debug Nodes=$node Default=YES MaxTime=INFINITE State=UP
CONFEOF

alive "$STATE/slurmctld.pid" || slurmctld -c   # -c: a clean start, no jobs kept from an earlier cluster
alive "$STATE/slurmd.pid" || slurmd -c
for _ in $(seq 1 60); do
  if sinfo -h -o %T 2>/dev/null | grep -qx idle; then
    echo "slurm_up: node $node idle ($cpus CPUs, partition debug); state and logs in $STATE"
    exit 0
  fi
  scontrol update nodename="$node" state=resume >/dev/null 2>&1 || true
  sleep 1
done
tail -n 20 "$STATE/slurmctld.log" "$STATE/slurmd.log" >&2 || true
die "the node did not become idle within 60 s (logs above)"
