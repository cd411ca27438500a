#!/usr/bin/env bash
# A one-node Slurm cluster on this machine, for testing scripts/slurm/eval_array.sh with
# Slurm's own tools (sbatch, squeue, scontrol). No systemd: munged, slurmctld and slurmd are
# started by hand, with their configuration, state, spool, logs and pid files under one folder
# (default /tmp/vln-slurm, or $VLN_SLURM_DIR). Needs root and `apt-get install slurm-wlm`.
#
#   bash scripts/slurm/local_cluster.sh start    # write slurm.conf, start the daemons, wait for the node
#   bash scripts/slurm/local_cluster.sh stop     # stop the daemons this script started
#   bash scripts/slurm/local_cluster.sh status   # sinfo
#   eval "$(bash scripts/slurm/local_cluster.sh env)"   # SLURM_CONF for sbatch/squeue/scontrol
#
# The configuration is not written to /etc/slurm: clients find it through SLURM_CONF, which
# `start` and `env` print. cgroups are off (proctrack/linuxproc, task/none), accounting is off;
# finished jobs stay visible to `scontrol show job` for an hour (MinJobAge).
set -euo pipefail

DIR=${VLN_SLURM_DIR:-/tmp/vln-slurm}
CONF=$DIR/etc/slurm.conf
CTLD_PORT=${VLN_SLURM_CTLD_PORT:-6817}
SLURMD_PORT=${VLN_SLURM_SLURMD_PORT:-6818}

die() { echo "local_cluster.sh: $*" >&2; exit 1; }

need() {
    command -v "$1" >/dev/null 2>&1 || die "$1 not found; install Slurm with: apt-get install -y slurm-wlm"
}

# The pid in a pid file, if that process is alive.
alive_pid() {
    local f=$1 pid
    [[ -s $f ]] || return 1
    pid=$(<"$f")
    [[ $pid =~ ^[0-9]+$ ]] && kill -0 "$pid" 2>/dev/null && echo "$pid"
}

write_conf() {
    local host cpus mem
    host=$(hostname -s)
    # This host's real CPU and memory figures, as slurmd sees them (a mismatch drains the node).
    cpus=$(slurmd -C | sed -n 's/.* CPUs=\([0-9]*\).*/\1/p')
    mem=$(slurmd -C | sed -n 's/.* RealMemory=\([0-9]*\).*/\1/p')
    [[ -n $cpus && -n $mem ]] || die "slurmd -C did not report CPUs and RealMemory"
    mkdir -p "$DIR"/{etc,state,spool,log,run}
    cat >"$CONF" <<EOF
# Written by scripts/slurm/local_cluster.sh: a one-node test cluster.
ClusterName=vlntest
SlurmctldHost=$host(127.0.0.1)
SlurmctldPort=$CTLD_PORT
SlurmdPort=$SLURMD_PORT
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
StateSaveLocation=$DIR/state
SlurmdSpoolDir=$DIR/spool/slurmd-%n
SlurmctldPidFile=$DIR/run/slurmctld.pid
SlurmdPidFile=$DIR/run/slurmd.pid
SlurmctldLogFile=$DIR/log/slurmctld.log
SlurmdLogFile=$DIR/log/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/none
MpiDefault=none
ReturnToService=2
MinJobAge=3600
SchedulerType=sched/backfill
SchedulerParameters=bf_interval=1
KillWait=5
InactiveLimit=0
SlurmdTimeout=60
NodeName=$host NodeAddr=127.0.0.1 CPUs=$cpus RealMemory=$mem State=UNKNOWN
PartitionName=debug Nodes=$host Default=YES MaxTime=INFINITE State=UP
EOF
}

start_munge() {
    if munge -n </dev/null 2>/dev/null | unmunge >/dev/null 2>&1; then
        return 0  # a munged is already answering
    fi
    [[ -s /etc/munge/munge.key ]] || {
        if command -v mungekey >/dev/null; then mungekey --create --keyfile=/etc/munge/munge.key
        else dd if=/dev/urandom bs=1 count=1024 of=/etc/munge/munge.key 2>/dev/null; fi
        chown munge:munge /etc/munge/munge.key; chmod 400 /etc/munge/munge.key
    }
    mkdir -p /run/munge /var/log/munge /var/lib/munge
    chown munge:munge /run/munge /var/log/munge /var/lib/munge
    chmod 755 /run/munge
    runuser -u munge -- /usr/sbin/munged --pid-file=/run/munge/munged.pid
    for _ in $(seq 50); do
        munge -n </dev/null 2>/dev/null | unmunge >/dev/null 2>&1 && { touch "$DIR/run/munged.ours"; return 0; }
        sleep 0.1
    done
    die "munged did not start (see /var/log/munge/munged.log)"
}

start() {
    [[ $(id -u) -eq 0 ]] || die "run as root (the test cluster runs its daemons and jobs as root)"
    need slurmctld; need slurmd; need munged; need sinfo
    if alive_pid "$DIR/run/slurmctld.pid" >/dev/null; then
        echo "already running (slurmctld pid $(alive_pid "$DIR/run/slurmctld.pid"))"
    else
        write_conf
        start_munge
        # -i: ignore state from an earlier start (a fresh cluster every time).
        slurmctld -f "$CONF" -i || die "slurmctld failed to start; see $DIR/log/slurmctld.log"
        for _ in $(seq 50); do
            SLURM_CONF=$CONF scontrol ping 2>/dev/null | grep -q UP && break
            sleep 0.2
        done
        SLURM_CONF=$CONF scontrol ping 2>/dev/null | grep -q UP ||
            die "slurmctld does not answer; last lines of its log:$(echo; tail -n 20 "$DIR/log/slurmctld.log" 2>/dev/null)"
        slurmd -f "$CONF" || die "slurmd failed to start; see $DIR/log/slurmd.log"
    fi
    local state=""
    for _ in $(seq 100); do
        state=$(SLURM_CONF=$CONF sinfo -h -N -o '%T' 2>/dev/null | head -n1)
        [[ $state == idle* || $state == mixed* || $state == allocated* ]] && break
        sleep 0.2
    done
    case $state in
        idle*|mixed*|allocated*) ;;
        *) die "node is '${state:-unknown}', not idle; last lines of slurmd's log:$(echo; tail -n 20 "$DIR/log/slurmd.log" 2>/dev/null)" ;;
    esac
    SLURM_CONF=$CONF sinfo
    echo "export SLURM_CONF=$CONF"
}

stop() {
    local pid name
    for name in slurmd slurmctld; do
        if pid=$(alive_pid "$DIR/run/$name.pid"); then
            kill "$pid"
            for _ in $(seq 50); do kill -0 "$pid" 2>/dev/null || break; sleep 0.1; done
            kill -0 "$pid" 2>/dev/null && kill -9 "$pid"
            echo "stopped $name ($pid)"
        fi
    done
    # munged only when this script started it.
    if [[ -e $DIR/run/munged.ours ]] && pid=$(alive_pid /run/munge/munged.pid); then
        kill "$pid"; echo "stopped munged ($pid)"
        rm -f "$DIR/run/munged.ours"
    fi
}

case ${1:-} in
    start) start ;;
    stop) stop ;;
    status) SLURM_CONF=$CONF sinfo; SLURM_CONF=$CONF squeue ;;
    env) echo "export SLURM_CONF=$CONF" ;;
    *) echo "usage: $0 start|stop|status|env" >&2; exit 2 ;;
esac
