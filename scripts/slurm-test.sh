#!/usr/bin/env bash
# The Slurm test of `gridnav sweep slurm`: a one-node Slurm cluster on this machine (Debian's
# slurm-wlm and munge packages, installed when missing; needs root), a 4-task job array of a
# tiny sweep (DDQN and GRU-DDQN x 2 seeds on a 10x10 map), collected; its table must equal the
# same sweep run locally with `gridnav sweep run` (up to the timing columns). Then one task's run
# is removed, as if it had failed, and resubmitted by index with `--unfinished`.
# Run by .ci/run when GRIDNAV_SLURM_TEST=1; takes about a minute after the install.
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$PWD
W=${GRIDNAV_SLURM_DIR:-/tmp/gridnav-slurm-test}
export XDG_RUNTIME_DIR="${XDG_RUNTIME_DIR:-/tmp}"

say() { echo "slurm-test: $*"; }
fail() {
    echo "slurm-test: FAILED: $*" >&2
    for f in "$W"/slurmctld.log "$W"/slurmd.log; do
        [ -f "$f" ] && { echo "--- last lines of $f" >&2; tail -20 "$f" >&2; }
    done
    exit 1
}

# --- install -----------------------------------------------------------------------------
if ! command -v sbatch >/dev/null || ! command -v slurmctld >/dev/null || ! command -v slurmd >/dev/null || ! command -v munged >/dev/null; then
    say "installing slurm-wlm and munge"
    apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends slurm-wlm munge >/dev/null
fi

# --- stop what an earlier run of this script left, by its pid files ------------------------
stop_pidfile() {
    local f=$1
    if [ -f "$f" ]; then
        local pid
        pid=$(cat "$f")
        if [ -n "$pid" ] && kill -0 "$pid" 2>/dev/null; then
            kill "$pid" 2>/dev/null || true
            for _ in $(seq 50); do kill -0 "$pid" 2>/dev/null || break; sleep 0.1; done
        fi
        rm -f "$f"
    fi
}
stop_pidfile "$W/slurmd.pid"
stop_pidfile "$W/slurmctld.pid"
rm -rf "$W"
mkdir -p "$W/state" "$W/spool"

# --- munge: the system key and socket; started here only if no munged answers ---------------
STARTED_MUNGED=0
if ! munge -n </dev/null 2>/dev/null | unmunge >/dev/null 2>&1; then
    if [ ! -s /etc/munge/munge.key ]; then
        mungekey --create --keyfile=/etc/munge/munge.key
    fi
    mkdir -p /run/munge /var/log/munge /var/lib/munge
    chown munge:munge /etc/munge /etc/munge/munge.key /run/munge /var/log/munge /var/lib/munge
    chmod 0700 /etc/munge
    chmod 0400 /etc/munge/munge.key
    chmod 0755 /run/munge
    runuser -u munge -- /usr/sbin/munged --pid-file=/run/munge/munged.pid
    STARTED_MUNGED=1
    for _ in $(seq 50); do munge -n </dev/null 2>/dev/null | unmunge >/dev/null 2>&1 && break; sleep 0.1; done
    munge -n </dev/null | unmunge >/dev/null || fail "munged does not answer"
fi

cleanup() {
    stop_pidfile "$W/slurmd.pid"
    stop_pidfile "$W/slurmctld.pid"
    if [ "$STARTED_MUNGED" = 1 ]; then stop_pidfile /run/munge/munged.pid; fi
}
trap cleanup EXIT

# --- one node: this machine, as slurmd -C sees it ------------------------------------------
HOST=$(hostname -s)
NODE=$(slurmd -C | head -1)
export SLURM_CONF="$W/slurm.conf"
cat >"$SLURM_CONF" <<EOF
ClusterName=gridnavtest
SlurmctldHost=$HOST(127.0.0.1)
SlurmctldPort=16817
SlurmdPort=16818
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
CredType=cred/munge
StateSaveLocation=$W/state
SlurmdSpoolDir=$W/spool
SlurmctldPidFile=$W/slurmctld.pid
SlurmdPidFile=$W/slurmd.pid
SlurmctldLogFile=$W/slurmctld.log
SlurmdLogFile=$W/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
SchedulerType=sched/backfill
JobCompType=jobcomp/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
MpiDefault=none
ReturnToService=2
SlurmctldTimeout=30
SlurmdTimeout=30
InactiveLimit=0
KillWait=5
MinJobAge=600
$NODE NodeAddr=127.0.0.1 State=UNKNOWN
PartitionName=debug Nodes=$HOST Default=YES MaxTime=INFINITE State=UP
EOF

say "starting slurmctld and slurmd (node: $NODE)"
slurmctld -c
slurmd
for i in $(seq 60); do
    state=$(sinfo -h -n "$HOST" -o %T 2>/dev/null || true)
    case "$state" in
        idle*) break ;;
        down* | drain* | unknown*) scontrol update nodename="$HOST" state=resume 2>/dev/null || true ;;
    esac
    sleep 1
    [ "$i" = 60 ] && fail "the node is not idle after 60 s (state: ${state:-none})"
done
say "node $HOST is $(sinfo -h -n "$HOST" -o %T)"

# --- the sweep ------------------------------------------------------------------------------
cargo build --release --quiet
BIN=$ROOT/target/release/gridnav
cat >"$W/tiny.toml" <<EOF
device = "cpu"
[config]
iterations = 400
log_every = 100
envs = 8
batch = 16
stop_after_optimal = 0
[axes]
maps = ["$ROOT/maps/paper-10x10-10.map"]
model = ["mlp", "gru"]
seeds = 2
EOF
"$BIN" sweep plan "$W/tiny.toml" --out "$W/sweep"

# wait for a job to leave the queue (at most 10 minutes)
wait_job() {
    local job=$1
    for _ in $(seq 600); do
        [ -z "$(squeue -h -j "$job" 2>/dev/null)" ] && return 0
        sleep 1
    done
    squeue -j "$job" >&2 || true
    fail "job $job still queued or running after 10 minutes"
}

submit() {
    local out
    out=$("$BIN" sweep slurm "$W/sweep" --partition debug --time 10 --cpus-per-task 1 "$@" --submit)
    echo "$out" >&2
    echo "$out" | sed -n 's/^Submitted batch job \([0-9]*\).*/\1/p' | head -1
}

JOB=$(submit)
[ -n "$JOB" ] || fail "no job id from sbatch"
say "job array $JOB submitted; waiting"
squeue -j "$JOB" || true
wait_job "$JOB"
for i in 0 1 2 3; do
    log="$W/sweep/logs/slurm-${JOB}_$i.log"
    [ -f "$log" ] || fail "$log is missing"
    grep -q "^task $i (" "$log" || fail "$log does not show task $i: $(tail -3 "$log")"
done
"$BIN" sweep collect "$W/sweep" >/dev/null || fail "collect after the job array"

# the same sweep on this machine
"$BIN" sweep plan "$W/tiny.toml" --out "$W/local" >/dev/null
"$BIN" sweep run "$W/local" --jobs 2 2>/dev/null
"$BIN" sweep collect "$W/local" >/dev/null

# results.csv without the timing columns (wall times differ from run to run)
untimed() { awk -F, 'NR==1{for(i=1;i<=NF;i++) keep[i]=($i !~ /^time_/)} {s=""; for(i=1;i<=NF;i++) if(keep[i]) s=s (s==""?"":",") $i; print s}' "$1"; }
rows=$(($(wc -l <"$W/sweep/results.csv") - 1))
[ "$rows" = 2 ] || fail "results.csv has $rows rows, expected 2 (ddqn, gru-ddqn)"
awk -F, 'NR>1 && ($2 != (NR==2 ? "ddqn" : "gru-ddqn") || $4 != 2) {bad=1} END {exit bad}' "$W/sweep/results.csv" ||
    fail "results.csv rows are not ddqn and gru-ddqn over 2 seeds: $(cat "$W/sweep/results.csv")"
diff <(untimed "$W/sweep/results.csv") <(untimed "$W/local/results.csv") >&2 || fail "the Slurm table differs from the local one"
say "the job array's table equals the local run's:"
cat "$W/sweep/results.md"

# a failed task, resubmitted by index
RUN1="$W/sweep/runs/$(sed -n 2p "$W/sweep/tasks.jsonl" | sed 's/.*"name":"\([^"]*\)".*/\1/')"
rm "$RUN1/summary.json"
JOB2=$(submit --unfinished)
[ -n "$JOB2" ] || fail "no job id for the resubmission"
say "task 1 resubmitted as job $JOB2; waiting"
wait_job "$JOB2"
[ -f "$W/sweep/logs/slurm-${JOB2}_1.log" ] || fail "the resubmission did not run array index 1"
ls "$W/sweep/logs/" | grep -q "^slurm-${JOB2}_[023].log$" && fail "the resubmission ran more than index 1"
[ -f "$RUN1/summary.json" ] || fail "task 1 did not finish again"
"$BIN" sweep collect "$W/sweep" >/dev/null
diff <(untimed "$W/sweep/results.csv") <(untimed "$W/local/results.csv") >&2 || fail "the table after the resubmission differs"
say "passed: 4-task job array $JOB collected, task 1 resubmitted as job $JOB2"
