#!/usr/bin/env bash
# A private Slurm cluster on this machine, for the tests: one controller and
# two simulated nodes (n1, n2), with their own config, ports, state and logs
# in DIR; nothing in /etc/slurm is used or touched. Installs Debian's Slurm
# packages when they are missing. Stops exactly the daemons it started.
#   scripts/slurm_cluster.sh install       installs the packages if missing
#   scripts/slurm_cluster.sh start DIR     prints `export SLURM_CONF=DIR/slurm.conf`
#   scripts/slurm_cluster.sh stop DIR
# XFER_SLURMD_TIMEOUT=S sets SlurmdTimeout (default 30): how soon a node
# whose slurmd is gone is marked down and its jobs requeued.
set -euo pipefail
cmd="${1:?install, start or stop}"
dir="${2:-}"
[ "$cmd" = install ] || [ -n "$dir" ] || { echo "usage: $0 start|stop DIR" >&2; exit 2; }

install() {
  if ! command -v slurmctld >/dev/null || ! command -v slurmd >/dev/null || ! command -v sbatch >/dev/null; then
    echo "xfer: installing Debian's Slurm packages for the cluster tests (apt-get)" >&2
    local sudo_=""; [ "$(id -u)" = 0 ] || sudo_="sudo"
    $sudo_ apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $sudo_ apt-get install -y -qq --no-install-recommends slurmctld slurmd slurm-client >/dev/null
  fi
}

free_port() {
  python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])'
}

case "$cmd" in
install)
  install
  ;;
start)
  install
  mkdir -p "$dir"/{state,spool/n1,spool/n2,log}
  dir="$(cd "$dir" && pwd)"
  host="$(hostname -s)"
  ctl=$(free_port); p1=$(free_port); p2=$(free_port)
  cpus=$(nproc)
  cat > "$dir/slurm.conf" <<EOF
ClusterName=xfer-test
SlurmctldHost=$host(127.0.0.1)
SlurmctldPort=$ctl
SlurmUser=root
SlurmdUser=root
AuthType=auth/none
CredType=cred/none
StateSaveLocation=$dir/state
SlurmdSpoolDir=$dir/spool/%n
SlurmctldPidFile=$dir/slurmctld.pid
SlurmdPidFile=$dir/slurmd-%n.pid
SlurmctldLogFile=$dir/log/slurmctld.log
SlurmdLogFile=$dir/log/slurmd-%n.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/filetxt
JobCompLoc=$dir/log/jobcomp.txt
JobAcctGatherType=jobacct_gather/none
MinJobAge=3600
MailProg=/bin/true
ReturnToService=2
SchedulerParameters=sched_interval=2,bf_interval=1
AuthInfo=cred_expire=5
SlurmctldTimeout=30
SlurmdTimeout=${XFER_SLURMD_TIMEOUT:-30}
KillWait=10
# Job ids of their own: two clusters running side by side (tests in parallel)
# would otherwise both number from 1, and a test that finds a job's processes
# by id (slurmstepd: [ID.batch]) could find the other cluster's.
FirstJobId=$(( ctl * 100 ))
NodeName=n1 NodeHostname=$host NodeAddr=127.0.0.1 Port=$p1 CPUs=$cpus State=UNKNOWN
NodeName=n2 NodeHostname=$host NodeAddr=127.0.0.1 Port=$p2 CPUs=$cpus State=UNKNOWN
PartitionName=test Nodes=n1,n2 Default=YES MaxTime=INFINITE State=UP OverSubscribe=NO
EOF
  export SLURM_CONF="$dir/slurm.conf"
  slurmctld -f "$SLURM_CONF" -i
  slurmd -f "$SLURM_CONF" -N n1
  slurmd -f "$SLURM_CONF" -N n2
  for _ in $(seq 1 100); do
    if [ "$(sinfo -h -o %t 2>/dev/null | sort -u | tr '\n' ' ')" = "idle " ]; then
      echo "export SLURM_CONF=$SLURM_CONF"
      exit 0
    fi
    sleep 0.1
  done
  echo "xfer: the test cluster in $dir did not come up; see $dir/log" >&2
  sinfo >&2 || true
  exit 1
  ;;
stop)
  # slurmd first: one waiting for a dead slurmctld ignores SIGTERM.
  for pidfile in "$dir"/slurmd-n1.pid "$dir"/slurmd-n2.pid "$dir"/slurmctld.pid; do
    if [ -f "$pidfile" ]; then
      pid=$(cat "$pidfile")
      kill "$pid" 2>/dev/null || true
      for _ in $(seq 1 50); do kill -0 "$pid" 2>/dev/null || break; sleep 0.1; done
      kill -9 "$pid" 2>/dev/null || true
      rm -f "$pidfile"
    fi
  done
  ;;
*)
  echo "usage: $0 start|stop DIR" >&2
  exit 2
  ;;
esac
