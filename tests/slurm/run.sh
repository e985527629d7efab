#!/usr/bin/env bash
# The real Slurm test of `velmap survey` (issue 14): a one-node Slurm cluster on this machine
# (munged, slurmctld, slurmd from Debian's slurm-wlm and munge, installed when missing), a
# job array over seven small mock cubes (one corrupt), and checks of what it leaves:
#   1. every good galaxy done, the corrupt one failed with its one-sentence reason, the
#      collected table complete (FITS + CSV, one row per galaxy, the Slurm task recorded);
#   2. a second submission does no work (velmap submits nothing; the script resubmitted by
#      hand runs tasks that skip every galaxy and rewrite no record);
#   3. a job cancelled midway (scancel) and resubmitted finishes the sample with no duplicate
#      or partial outputs.
# It needs root and apt (as CI has) and fails loudly without them. It stops the daemons it
# started, on success and on failure, and keeps its state in a temporary directory (the
# Slurm configuration too: nothing is written to /etc/slurm). Bounded: about 2 minutes here,
# every wait has a timeout, the whole script stops after 270 s.
# Usage: tests/slurm/run.sh [VELMAP]   (default: target/release/velmap, built by cargo test --release)
set -euo pipefail
cd "$(dirname "$0")/../.."
ROOT=$PWD
VELMAP=$(realpath "${1:-target/release/velmap}")
T_START=$(date +%s)
say() { echo "slurm test [$(( $(date +%s) - T_START )) s]: $*"; }
fail() { echo "slurm test: FAIL: $*" >&2; exit 1; }
[ -x "$VELMAP" ] || fail "$VELMAP is not an executable (build it with cargo build --release)"
[ "$(id -u)" = 0 ] || fail "needs root to install and run Slurm (CI runs as root); not skipped"

# Install what is missing.
if ! command -v slurmctld >/dev/null || ! command -v slurmd >/dev/null || ! command -v sbatch >/dev/null \
    || ! command -v munged >/dev/null; then
    command -v apt-get >/dev/null || fail "apt-get is not available to install slurm-wlm and munge"
    say "installing slurm-wlm and munge"
    export DEBIAN_FRONTEND=noninteractive
    timeout 120 apt-get update -qq || fail "apt-get update failed"
    timeout 180 apt-get install -y -qq --no-install-recommends slurm-wlm munge >/dev/null \
        || fail "apt-get install slurm-wlm munge failed"
fi
for c in slurmctld slurmd sbatch squeue sinfo scancel munged; do
    command -v $c >/dev/null || fail "$c is missing after installing slurm-wlm and munge"
done

STATE=$(mktemp -d /tmp/velmap-slurm.XXXXXX)
chmod 755 "$STATE"
PIDS=()
STARTED_MUNGE=0
cleanup() {
    local rc=$?
    set +e
    if [ -n "${SLURM_CONF:-}" ] && [ -f "$SLURM_CONF" ]; then
        scancel --user=root >/dev/null 2>&1
    fi
    [ -n "${WATCHDOG:-}" ] && pkill -P "$WATCHDOG" 2>/dev/null
    for p in "${PIDS[@]}"; do kill "$p" 2>/dev/null; done
    for p in "${PIDS[@]}"; do
        for _ in $(seq 50); do kill -0 "$p" 2>/dev/null || break; sleep 0.1; done
        kill -9 "$p" 2>/dev/null
    done
    if [ "$STARTED_MUNGE" = 1 ] && [ -f /run/munge/munged.pid ]; then
        kill "$(cat /run/munge/munged.pid)" 2>/dev/null
    fi
    if [ $rc != 0 ]; then
        echo "--- slurmctld log (tail)"; tail -n 20 "$STATE/slurmctld.log" 2>/dev/null
        echo "--- slurmd log (tail)"; tail -n 20 "$STATE/slurmd.log" 2>/dev/null
        for f in "$STATE"/out*/slurm/logs/*.log; do [ -f "$f" ] && { echo "--- $f"; tail -n 15 "$f"; }; done
    fi
    rm -rf "$STATE"
    exit $rc
}
trap cleanup EXIT
trap 'exit 124' TERM INT
trap 'echo "slurm test: FAIL: command failed (exit $?) at line $LINENO of tests/slurm/run.sh" >&2' ERR
# A hard bound on the whole test (the waits below have their own).
( sleep 270; echo "slurm test: FAIL: took more than 270 s" >&2; kill -TERM $$ ) 2>/dev/null &
WATCHDOG=$!
PIDS+=("$WATCHDOG")

# munge: key, run directory, daemon (unless one already answers).
if ! munge -n </dev/null 2>/dev/null | unmunge >/dev/null 2>&1; then
    id munge >/dev/null 2>&1 || fail "no munge user after installing munge"
    mkdir -p /run/munge /var/lib/munge /var/log/munge /etc/munge
    chown munge:munge /run/munge /var/lib/munge /var/log/munge
    chmod 755 /run/munge
    if [ ! -s /etc/munge/munge.key ]; then
        dd if=/dev/urandom bs=1 count=1024 of=/etc/munge/munge.key status=none
    fi
    chown munge:munge /etc/munge/munge.key
    chmod 400 /etc/munge/munge.key
    runuser -u munge -- /usr/sbin/munged || fail "munged did not start"
    STARTED_MUNGE=1
    for _ in $(seq 50); do munge -n </dev/null 2>/dev/null | unmunge >/dev/null 2>&1 && break; sleep 0.1; done
    munge -n </dev/null | unmunge >/dev/null || fail "munge does not answer"
fi
say "munge answers"

# slurm.conf for this host, its real CPUs and memory (addressed as 127.0.0.1, so that the
# test does not depend on the host name resolving).
HOST=$(hostname -s)
NODE=$(slurmd -C | head -n 1)
case "$NODE" in NodeName=*) ;; *) fail "slurmd -C printed '$NODE'";; esac
export SLURM_CONF=$STATE/slurm.conf
mkdir -p "$STATE/ctld" "$STATE/spool"
cat > "$SLURM_CONF" <<CONF
ClusterName=velmap-test
SlurmctldHost=$HOST(127.0.0.1)
SlurmUser=root
AuthType=auth/munge
CredType=cred/munge
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
SchedulerType=sched/backfill
SelectType=select/cons_tres
SelectTypeParameters=CR_Core_Memory
MpiDefault=none
ReturnToService=2
KillWait=5
StateSaveLocation=$STATE/ctld
SlurmdSpoolDir=$STATE/spool
SlurmctldPidFile=$STATE/slurmctld.pid
SlurmdPidFile=$STATE/slurmd.pid
SlurmctldLogFile=$STATE/slurmctld.log
SlurmdLogFile=$STATE/slurmd.log
$NODE NodeAddr=127.0.0.1 State=UNKNOWN
PartitionName=test Nodes=$HOST Default=YES MaxTime=INFINITE State=UP
CONF
slurmctld -D -i -f "$SLURM_CONF" >"$STATE/slurmctld.out" 2>&1 &
PIDS+=($!)
slurmd -D -f "$SLURM_CONF" >"$STATE/slurmd.out" 2>&1 &
PIDS+=($!)
state=""
for _ in $(seq 60); do
    state=$(sinfo -h -N -o %t 2>/dev/null | head -n 1 || true)
    [ "$state" = idle ] && break
    sleep 0.5
done
[ "$state" = idle ] || fail "node $HOST is '$state', not idle, 30 s after starting slurmctld and slurmd"
say "one-node cluster up: $NODE"

# Seven small cubes: six good mocks and one corrupt (a truncated copy).
DATA=$STATE/data
mkdir -p "$DATA"
MANIFEST=$DATA/manifest.csv
echo "id,path" > "$MANIFEST"
for k in 1 2 3 4 5 6; do
    "$VELMAP" simulate --mock "$ROOT/tests/slurm/survey-small.toml" --seed $k --out "$DATA/g$k" >/dev/null
    echo "g$k,g$k/cube.fits" >> "$MANIFEST"
done
head -c 200000 "$DATA/g1/cube.fits" > "$DATA/bad.fits"
echo "bad,bad.fits" >> "$MANIFEST"
say "7 cubes made"
RUN_OPTS=(-- --chains 2 --tune 150 --draws 150)
SUBMIT_OPTS=(--tasks 3 --cpus-per-task 1 --mem 1G --time 00:05:00)

wait_job() { # JOB TIMEOUT_S
    local t0=$(date +%s)
    while [ -n "$(squeue -h -j "$1" 2>/dev/null)" ]; do
        [ $(( $(date +%s) - t0 )) -lt "$2" ] || fail "job $1 still queued or running after $2 s"
        sleep 1
    done
}
submit() { # OUT -> prints the job id
    local out
    out=$("$VELMAP" survey slurm "$MANIFEST" --out "$1" "${SUBMIT_OPTS[@]}" --submit "${RUN_OPTS[@]}") \
        || fail "velmap survey slurm --submit failed: $out"
    echo "$out" >&2
    echo "$out" | sed -n 's/^submitted job \([0-9]*\)$/\1/p'
}
py() { python3 - "$@"; }
check_complete() { # OUT: 6 done (exactly their files), 1 failed with its reason, nothing stray
    py "$1" <<'PY'
import json, os, sys
out = sys.argv[1]
def files(d):
    return sorted(os.path.relpath(os.path.join(r, f), d) for r, _, fs in os.walk(d) for f in fs)
for k in range(1, 7):
    d = os.path.join(out, f"g{k}")
    rec = json.load(open(os.path.join(d, "status.json")))
    assert rec["status"] == "done", (d, rec.get("reason"))
    assert "map/maps.fits" in rec["files"] and "fit/posterior.fits" in rec["files"], rec["files"]
    assert rec["slurm_task"], "no Slurm task recorded"
    want = sorted(rec["files"] + ["status.json", ".lock"])
    assert files(d) == want, (d, sorted(set(files(d)) ^ set(want)))
rec = json.load(open(os.path.join(out, "bad", "status.json")))
assert rec["status"] == "failed" and rec["stage"] == "read", rec
assert "bad.fits" in rec["reason"] and "\n" not in rec["reason"], rec["reason"]
assert files(os.path.join(out, "bad")) == [".lock", "status.json"]
top = sorted(e for e in os.listdir(out) if e not in ("slurm", "table"))
assert top == [".survey.lock", "bad"] + [f"g{k}" for k in range(1, 7)] + ["survey.json"], top
print("reason of bad:", rec["reason"])
PY
}

# 1. The sample on Slurm.
OUT=$STATE/out1
t0=$(date +%s)
JOB=$(submit "$OUT")
[ -n "$JOB" ] || fail "no job id from velmap survey slurm --submit"
wait_job "$JOB" 150
say "job $JOB (3 tasks, 7 galaxies) finished in $(( $(date +%s) - t0 )) s"
check_complete "$OUT" || fail "the first submission did not leave 6 done and 1 failed galaxies"
"$VELMAP" survey status "$OUT" | tee "$STATE/status1" >&2
grep -q "7 galaxies: 6 done, 1 failed, 0 running, 0 pending" "$STATE/status1" || fail "survey status disagrees"
"$VELMAP" survey collect "$OUT" >&2 || fail "survey collect failed"
py "$OUT" <<'PY' || fail "the collected table is not complete"
import csv, sys
rows = list(csv.DictReader(open(sys.argv[1] + "/table/survey.csv")))
assert len(rows) == 7, len(rows)
st = {r["ID"]: r["STATUS"] for r in rows}
assert st == {**{f"g{k}": "done" for k in range(1, 7)}, "bad": "failed"}, st
for r in rows:
    if r["STATUS"] == "done":
        for c in ("MAX_RHAT", "MIN_ESS_BULK", "N_FIT_GLOBAL", "V_1RE", "T_TOTAL", "SLURM_TASK", "REF_X", "PA", "Z"):
            assert r[c] != "", (r["ID"], c)
    else:
        assert r["REASON"] and r["MAX_RHAT"] == ""
with open(sys.argv[1] + "/table/survey.fits", "rb") as f:
    head = f.read(2880 * 4).decode("ascii", "replace")
assert head.startswith("SIMPLE  =") and "XTENSION= 'BINTABLE'" in head and "NAXIS2  =                    7" in head
print("table: 7 rows (FITS and CSV)")
PY

# 2. A second submission does no work.
before=$(stat -c %Y "$OUT"/*/status.json | md5sum)
"$VELMAP" survey slurm "$MANIFEST" --out "$OUT" "${SUBMIT_OPTS[@]}" --submit "${RUN_OPTS[@]}" | tee "$STATE/second" >&2
grep -q "nothing left to run: not submitted" "$STATE/second" || fail "a second submission was not refused as empty"
JOB2=$(sbatch --parsable "$OUT/slurm/survey.sbatch") || fail "sbatch of the written script failed"
JOB2=${JOB2%%;*}
wait_job "$JOB2" 60
for f in "$OUT"/slurm/logs/task-"${JOB2}"_*.log; do
    grep -q "0 done and 0 failed now" "$f" || fail "task log $f shows work: $(tail -n 2 "$f")"
done
[ "$(ls "$OUT"/slurm/logs/task-"${JOB2}"_*.log | wc -l)" = 3 ] || fail "the resubmitted array did not run 3 tasks"
after=$(stat -c %Y "$OUT"/*/status.json | md5sum)
[ "$before" = "$after" ] || fail "a record was rewritten by the second submission"
say "second submission: nothing submitted; the script resubmitted by hand ran 3 tasks that skipped all"

# 3. Cancel a job midway, resubmit, finish.
OUT=$STATE/out2
JOB=$(submit "$OUT")
[ -n "$JOB" ] || fail "no job id from velmap survey slurm --submit"
t0=$(date +%s)
while :; do
    ndone=$(find "$OUT" -mindepth 2 -maxdepth 2 -name status.json | wc -l)
    [ "$ndone" -ge 1 ] && break
    [ $(( $(date +%s) - t0 )) -lt 120 ] || fail "no galaxy finished in 120 s"
    sleep 0.2
done
[ -n "$(squeue -h -j "$JOB")" ] || fail "job $JOB ended before it could be cancelled midway"
scancel "$JOB"
wait_job "$JOB" 60
"$VELMAP" survey status "$OUT" | tee "$STATE/status2" >&2
npend=$(sed -n 's/.* \([0-9]*\) pending.*/\1/p' "$STATE/status2" | head -n 1)
[ "${npend:-0}" -ge 1 ] || fail "the cancelled job left nothing pending: cancelled too late to test a resume"
say "job $JOB cancelled with $ndone galaxies recorded, $npend pending"
JOB=$(submit "$OUT")
[ -n "$JOB" ] || fail "no job id from the resubmission"
wait_job "$JOB" 150
check_complete "$OUT" || fail "the resubmission did not finish the sample cleanly"
say "resubmitted job $JOB finished the sample: no duplicate or partial output"
say "PASS"
