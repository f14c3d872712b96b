#!/usr/bin/env bash
# Stop what scripts/ci/slurm_up.sh started: cancel the jobs, stop slurmd, slurmctld and munged, remove the
# slurm.conf it wrote. Idempotent; never touches a Slurm it did not configure.
set -uo pipefail

STATE=${VLA_SLURM_STATE:-/var/tmp/vla-slurm}
CONF=/etc/slurm/slurm.conf
MARK="# written by vla-lie-head scripts/ci/slurm_up.sh"

if [ ! -f "$CONF" ] || ! grep -qF "$MARK" "$CONF"; then
  echo "slurm_down: no cluster of slurm_up.sh here; nothing to stop"
  exit 0
fi
scancel --full --quiet --user="$(id -un)" 2>/dev/null || true
stop() {  # a daemon by its pid file: TERM, then KILL after 10 s
  local pidfile=$1
  [ -f "$pidfile" ] || return 0
  local pid
  pid=$(cat "$pidfile")
  kill "$pid" 2>/dev/null || return 0
  for _ in $(seq 1 20); do kill -0 "$pid" 2>/dev/null || return 0; sleep 0.5; done
  kill -9 "$pid" 2>/dev/null || true
}
stop "$STATE/slurmd.pid"
stop "$STATE/slurmctld.pid"
stop /run/munge/munged.pid
rm -f "$CONF"
echo "slurm_down: stopped (logs kept in $STATE)"
