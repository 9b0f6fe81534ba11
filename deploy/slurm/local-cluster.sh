#!/usr/bin/env bash
# Starts a single-node Slurm cluster on this machine (Debian's slurm-wlm and munge), for CI and
# for trying deploy/slurm/ without a real cluster. Run as root (or with sudo available):
#
#   bash deploy/slurm/local-cluster.sh            # installs the packages if missing, starts munged,
#                                                 # slurmctld and slurmd, waits for the node
#   export SLURM_CONF=/tmp/koala-slurm/slurm.conf # then sbatch, squeue and sinfo use it
#
# It writes its configuration and state under /tmp/koala-slurm, and runs every daemon as root
# with process tracking by /proc (no cgroups needed, so it works in a container). It is a test
# bed, not a production cluster: on a real one, use the site's Slurm and skip this script.
# Exit status 3: Slurm cannot be started on this machine (no root or sudo, no packages); any
# other failure is 1.
set -euo pipefail
root=/tmp/koala-slurm
SUDO=""
if [ "$(id -u)" != 0 ]; then
  if ! command -v sudo >/dev/null || ! sudo -n true 2>/dev/null; then
    echo "local-cluster.sh: needs root or passwordless sudo to start munged and Slurm" >&2
    exit 3
  fi
  SUDO="sudo -n"
fi

if ! command -v slurmctld >/dev/null || ! command -v munged >/dev/null; then
  echo "== installing slurm-wlm and munge (Debian packages)"
  if ! command -v apt-get >/dev/null \
    || ! $SUDO env DEBIAN_FRONTEND=noninteractive apt-get update -q \
    || ! $SUDO env DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends slurm-wlm munge; then
    echo "local-cluster.sh: cannot install slurm-wlm and munge (no apt-get, or no package mirror)" >&2
    exit 3
  fi
fi

host=$(hostname -s)
cpus=$(nproc)
mem_mb=$(( $(awk '/MemTotal/ {print $2}' /proc/meminfo) / 1024 - 512 ))
$SUDO mkdir -p "$root"/{state,spool,log}
$SUDO tee "$root/slurm.conf" >/dev/null <<CONF
ClusterName=koala
SlurmctldHost=$host
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
CredType=cred/munge
MpiDefault=none
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
SchedulerType=sched/backfill
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
ReturnToService=2
StateSaveLocation=$root/state
SlurmdSpoolDir=$root/spool
SlurmctldPidFile=$root/slurmctld.pid
SlurmdPidFile=$root/slurmd.pid
SlurmctldLogFile=$root/log/slurmctld.log
SlurmdLogFile=$root/log/slurmd.log
SlurmctldTimeout=30
SlurmdTimeout=30
NodeName=$host CPUs=$cpus RealMemory=$mem_mb State=UNKNOWN
PartitionName=koala Nodes=$host Default=YES MaxTime=INFINITE State=UP OverSubscribe=NO
CONF
# Slurm's own tools look for cgroup.conf only with cgroup plugins; none are used here.
export SLURM_CONF=$root/slurm.conf

if ! pgrep -x munged >/dev/null; then
  echo "== starting munged"
  if [ ! -s /etc/munge/munge.key ]; then
    $SUDO sh -c 'dd if=/dev/urandom of=/etc/munge/munge.key bs=1024 count=1 status=none'
  fi
  $SUDO chown munge:munge /etc/munge/munge.key
  $SUDO chmod 400 /etc/munge/munge.key
  $SUDO mkdir -p /run/munge /var/log/munge /var/lib/munge
  $SUDO chown munge:munge /run/munge /var/log/munge /var/lib/munge
  $SUDO runuser -u munge -- /usr/sbin/munged
fi

echo "== starting slurmctld and slurmd ($host, $cpus CPUs, $mem_mb MB)"
pgrep -x slurmctld >/dev/null || $SUDO env SLURM_CONF="$SLURM_CONF" slurmctld
pgrep -x slurmd >/dev/null || $SUDO env SLURM_CONF="$SLURM_CONF" slurmd

for _ in $(seq 60); do
  state=$(sinfo -h -N -o '%t' 2>/dev/null | head -1 || true)
  case "$state" in
    idle*|mix*|alloc*) echo "== node $host is $state: SLURM_CONF=$SLURM_CONF"; exit 0 ;;
  esac
  sleep 1
done
echo "local-cluster.sh: the node did not come up; the logs:" >&2
$SUDO tail -n 30 "$root"/log/*.log >&2 || true
exit 1
