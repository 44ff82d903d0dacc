#!/usr/bin/env bash
# A throwaway single-node Slurm cluster on this machine, for the test suite and for trying
# `zsrl grid launcher=slurm` without a cluster (docs/cli.md, "Running on a cluster").
#
#   scripts/slurm_test_cluster.sh start [DIR]   # install (apt) if needed, start; prints the export
#   scripts/slurm_test_cluster.sh stop  [DIR]   # stop its daemons (DIR is kept for the logs)
#
# Everything lives under DIR (default /tmp/zsrl-slurm): slurm.conf written from this machine's
# cores and memory, a munge key and socket, state, spool and logs; the daemons listen on
# localhost ports 16817/16818 (SLURM_TEST_PORT to move them). Needs root (slurmd runs jobs as
# their user; Debian's slurm-wlm and munge packages). No cgroups: proctrack/linuxproc,
# task/none. Clients find it through SLURM_CONF=DIR/slurm.conf.
set -euo pipefail

command=${1:-}
dir=${2:-/tmp/zsrl-slurm}
port=${SLURM_TEST_PORT:-16817}

stop() {
    for name in slurmd slurmctld munge/munged; do
        if [[ -f "$dir/$name.pid" ]]; then
            kill "$(cat "$dir/$name.pid")" 2>/dev/null || true
            rm -f "$dir/$name.pid"
        fi
    done
}

install() {
    if command -v sbatch >/dev/null && command -v slurmctld >/dev/null && command -v munged >/dev/null; then
        return
    fi
    if [[ $(id -u) -ne 0 ]]; then
        echo "slurm_test_cluster: slurm-wlm and munge are not installed; run as root or install them" >&2
        exit 2
    fi
    DEBIAN_FRONTEND=noninteractive apt-get install -y -q slurm-wlm munge >"$dir/apt.log" 2>&1 \
        || { echo "slurm_test_cluster: apt-get install slurm-wlm munge failed; see $dir/apt.log" >&2; exit 2; }
}

write_config() {
    local cpus mem host
    cpus=$(nproc)
    mem=$(( $(awk '/MemTotal/ {print $2}' /proc/meminfo) / 1024 - 1024 ))  # MiB, 1 GiB spare
    host=$(hostname -s)
    cat >"$dir/slurm.conf" <<EOF
ClusterName=zsrltest
SlurmctldHost=$host(127.0.0.1)
SlurmUser=root
SlurmctldPort=$port
SlurmdPort=$((port + 1))
AuthType=auth/munge
AuthInfo=socket=$dir/munge/munge.socket
StateSaveLocation=$dir/state
SlurmdSpoolDir=$dir/spool
SlurmctldPidFile=$dir/slurmctld.pid
SlurmdPidFile=$dir/slurmd.pid
SlurmctldLogFile=$dir/log/slurmctld.log
SlurmdLogFile=$dir/log/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_Core_Memory
ReturnToService=2
SchedulerType=sched/backfill
SchedulerParameters=sched_interval=1
MpiDefault=none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
# a requeued job may start again at once (the default waits 120 s)
JobRequeue=1
MinJobAge=300
KillWait=10
NodeName=$host NodeAddr=127.0.0.1 CPUs=$cpus RealMemory=$mem State=UNKNOWN
PartitionName=debug Nodes=$host Default=YES MaxTime=INFINITE State=UP
EOF
}

start() {
    mkdir -p "$dir/state" "$dir/spool" "$dir/log" "$dir/munge"
    install
    stop
    write_config
    if [[ ! -f "$dir/munge/munge.key" ]]; then
        dd if=/dev/urandom bs=1 count=1024 of="$dir/munge/munge.key" 2>/dev/null
        chmod 400 "$dir/munge/munge.key"
    fi
    munged --key-file="$dir/munge/munge.key" --socket="$dir/munge/munge.socket" \
        --pid-file="$dir/munge/munged.pid" --log-file="$dir/log/munged.log" \
        --seed-file="$dir/munge/seed" --force
    export SLURM_CONF="$dir/slurm.conf"
    slurmctld -f "$SLURM_CONF"
    slurmd -f "$SLURM_CONF"
    for _ in $(seq 60); do  # the node registers within seconds
        if sinfo -h -o %t 2>/dev/null | grep -qx idle; then
            echo "export SLURM_CONF=$SLURM_CONF"
            return
        fi
        sleep 0.5
    done
    echo "slurm_test_cluster: the node did not become idle; see $dir/log/" >&2
    exit 1
}

case "$command" in
    start) start ;;
    stop) stop ;;
    *) echo "usage: $0 start|stop [DIR]" >&2; exit 2 ;;
esac
