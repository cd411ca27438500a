#!/usr/bin/env bash
# Test scripts/slurm/eval_array.sh on a real (one-node) Slurm cluster: local_cluster.sh starts
# munged, slurmctld and slurmd here, and the jobs go through sbatch, the scheduler and slurmd.
# Needs root and slurm-wlm (apt-get install -y slurm-wlm).
#
#   bash scripts/slurm/test_array.sh                 # with a fake vln (scripts/slurm/fake_vln.sh)
#   bash scripts/slurm/test_array.sh --real PATH     # also: the real vln on configs/ci_oracle.toml,
#                                                    # 2 shards, merged rows == an unsharded run's
#   --keep   leave the cluster running and the work folder in place
#
# With the fake vln it checks: N=3 gives 3 array tasks that ran --shard 1/3, 2/3, 3/3 with
# --threads from SLURM_CPUS_PER_TASK, each into OUT/shards/I; the merge job waited on the array
# (afterok) and started after every shard ended, with the 3 shard folders; a shard that fails
# cancels the merge, and resubmit.sh --only I continues that shard's folder and merges; bad
# arguments exit 2 before anything is submitted.
set -euo pipefail

here=$(dirname "$(realpath "${BASH_SOURCE[0]}")")
repo=$(realpath "$here/../..")
real="" keep=0
while [[ $# -gt 0 ]]; do
    case $1 in
        --real) real=$(realpath "$2"); shift 2 ;;
        --keep) keep=1; shift ;;
        *) echo "usage: $0 [--real VLN] [--keep]" >&2; exit 2 ;;
    esac
done

fails=0
pass() { echo "PASS $*"; }
fail() { echo "FAIL $*"; fails=$((fails + 1)); }
check() { local what=$1; shift; if "$@"; then pass "$what"; else fail "$what"; fi; }

bash "$here/local_cluster.sh" start
eval "$(bash "$here/local_cluster.sh" env)"
echo "Slurm: $(sbatch --version)"
work=$(mktemp -d /tmp/vln-slurm-test.XXXXXX)
cleanup() {
    if [[ $keep -eq 0 ]]; then bash "$here/local_cluster.sh" stop >/dev/null; rm -rf "$work"
    else echo "kept: $work, cluster running (SLURM_CONF=$SLURM_CONF)"; fi
}
trap cleanup EXIT
cd "$repo"
submit=(bash "$here/eval_array.sh")

# Wait until none of the jobs is pending or running (they stay visible for MinJobAge).
wait_jobs() {
    local ids=$1 t
    for ((t = 0; t < 300; t++)); do
        if ! scontrol -o show job "${ids%%,*}" >/dev/null 2>&1; then return 1; fi
        local busy=0 id
        for id in ${ids//,/ }; do
            scontrol -o show job "$id" | grep -qE 'JobState=(PENDING|RUNNING|CONFIGURING|COMPLETING)' && busy=1
        done
        [[ $busy -eq 0 ]] && return 0
        sleep 1
    done
    echo "timeout waiting for jobs $ids"; squeue; return 1
}
field() { sed -n "s/.* $1=\([^ ]*\).*/\1/p"; }  # a field of `scontrol -o show job` lines
ids_of() { tail -n 1 "$1/slurm/jobs" | cut -d' ' -f2,3; }

fake_bin() {  # a fresh copy of the fake vln with its own calls.log
    mkdir -p "$work/$1"; cp "$here/fake_vln.sh" "$work/$1/vln"; chmod +x "$work/$1/vln"; echo "$work/$1/vln"
}

echo "== 1. three shards and a merge"
vln=$(fake_bin bin-ok); out=$work/ok
"${submit[@]}" --config configs/ci_oracle.toml --shards 3 --out "$out" --vln "$vln" \
    --cpus-per-task 1 --time 00:05:00 --partition debug
read -r aid mid < <(ids_of "$out")
dep=$(scontrol -o show job "$mid" | field Dependency)
echo "merge job $mid right after submission: Dependency=$dep"
check "the merge job depends on the array (afterok:${aid}_*)" [ "${dep%%(*}" = "afterok:${aid}_*" ]
wait_jobs "$aid,$mid"
scontrol -o show job "$aid" | awk '{for(i=1;i<=NF;i++) if($i~/^(JobId|ArrayTaskId|JobState|ExitCode|StartTime|EndTime)=/) printf "%s ", $i; print ""}'
scontrol -o show job "$mid" | awk '{for(i=1;i<=NF;i++) if($i~/^(JobId|JobState|ExitCode|StartTime|EndTime)=/) printf "%s ", $i; print ""}'
tasks=$(scontrol -o show job "$aid" | grep -c "ArrayJobId=$aid ")
check "3 array tasks" [ "$tasks" = 3 ]
check "all 3 tasks COMPLETED with exit 0" [ "$(scontrol -o show job "$aid" | grep -c 'JobState=COMPLETED .*ExitCode=0:0')" = 3 ]
check "merge COMPLETED with exit 0" [ "$(scontrol -o show job "$mid" | grep -c 'JobState=COMPLETED .*ExitCode=0:0')" = 1 ]
last_end=$(scontrol -o show job "$aid" | field EndTime | sort | tail -n 1)
merge_start=$(scontrol -o show job "$mid" | field StartTime)
check "merge started ($merge_start) after the last shard ended ($last_end)" [ ! "$merge_start" \< "$last_end" ]
echo "calls of the fake vln:"; sed 's/^/    /' "$(dirname "$vln")/calls.log"
log=$(dirname "$vln")/calls.log
for i in 1 2 3; do
    check "task $i ran: vln eval --shard $i/3 --threads 1 --out $out/shards/$i" \
        grep -qE "start job=[0-9]+ task=$i eval --config $repo/configs/ci_oracle.toml --shard $i/3 --threads 1 --quiet --out $out/shards/$i\$" "$log"
    check "shard $i recorded a run folder under shards/$i" grep -q "^$out/shards/$i/fake-" "$out/shards/$i/run_dir"
done
check "3 eval calls, no more" [ "$(grep -c ' start .* eval ' "$log")" = 3 ]
expected="merge --out $out/merged $(cat "$out"/shards/{1,2,3}/run_dir | tr '\n' ' ')"
check "the merge ran once with the 3 shard folders in order" [ "$(grep ' start .* merge ' "$log" | sed 's/.* task=- //')" = "${expected% }" ]
ev_end=$(grep ' end rc=0 .* eval ' "$log" | cut -d' ' -f1 | sort -n | tail -n 1 || true)
mg_start=$(grep ' start .* merge ' "$log" | cut -d' ' -f1 || true)
check "merge call ($mg_start) after the last eval call ended ($ev_end)" awk -v a="$mg_start" -v b="$ev_end" 'BEGIN{exit !(a > b)}'
check "OUT/result names the merged folder" test -f "$(cat "$out/result")/inputs"
echo "last line of the merge log: $(tail -n 1 "$out"/logs/merge-"$mid".out)"

echo "== 2. a failed shard cancels the merge; resubmit.sh --only continues it"
vln=$(fake_bin bin-fail); out=$work/fail; log=$(dirname "$vln")/calls.log
FAKE_VLN_FAIL_SHARD=2 "${submit[@]}" --config configs/ci_oracle.toml --shards 3 --out "$out" --vln "$vln"
read -r aid mid < <(ids_of "$out")
wait_jobs "$aid,$mid"
check "task 2 FAILED with exit 4" [ "$(scontrol -o show job "${aid}_2" | grep -c 'JobState=FAILED .*ExitCode=4:0')" = 1 ]
check "tasks 1 and 3 COMPLETED" [ "$(scontrol -o show job "$aid" | grep -c 'JobState=COMPLETED')" = 2 ]
check "merge job not run ($(scontrol -o show job "$mid" | field JobState), $(scontrol -o show job "$mid" | field Reason))" \
    [ "$(scontrol -o show job "$mid" | field JobState)" = CANCELLED ]
check "no merge call" [ "$(grep -c ' merge ' "$log")" = 0 ]
echo "shard 2's log ends: $(tail -n 1 "$out"/logs/shard-2-"$aid".out)"
first=$(find "$out/shards/2" -mindepth 1 -maxdepth 1 -type d)
env -u FAKE_VLN_FAIL_SHARD bash "$out/slurm/resubmit.sh" --only 2
read -r aid2 mid2 < <(ids_of "$out")
wait_jobs "$aid2,$mid2"
check "resubmission: one task (2), COMPLETED" [ "$(scontrol -o show job "$aid2" | grep -c 'ArrayTaskId=2 .*JobState=COMPLETED')" = 1 ]
check "shard 2 continued its first folder (--resume $first)" grep -qE "task=2 eval .* --shard 2/3 .* --resume $first\$" "$log"
check "merge COMPLETED after the resubmission" [ "$(scontrol -o show job "$mid2" | field JobState)" = COMPLETED ]
check "merge took 3 shard folders" [ "$(wc -l <"$(cat "$out/result")/inputs")" = 3 ]

echo "== 3. bad arguments exit 2 and submit nothing"
before=$(squeue -h | wc -l; scontrol -o show job 2>/dev/null | wc -l)
expect_usage() {
    local what=$1 msg rc; shift
    msg=$("${submit[@]}" "$@" 2>&1) && rc=0 || rc=$?
    if [[ $rc -eq 2 ]]; then pass "$what: exit 2: $msg"; else fail "$what: exit $rc: $msg"; fi
}
expect_usage "--shards 0" --config configs/ci_oracle.toml --shards 0 --out "$work/bad" --vln "$vln"
expect_usage "--shards x" --config configs/ci_oracle.toml --shards x --out "$work/bad" --vln "$vln"
expect_usage "no --config" --shards 2 --out "$work/bad" --vln "$vln"
expect_usage "missing config" --config nope.toml --shards 2 --out "$work/bad" --vln "$vln"
expect_usage "--only 4 of 3" --config configs/ci_oracle.toml --shards 3 --out "$work/ok" --vln "$vln" --only 4
expect_usage "another N into a used --out" --config configs/ci_oracle.toml --shards 4 --out "$work/ok" --vln "$work/bin-ok/vln"
mkdir -p "$work/bin-old"; printf '#!/bin/sh\necho "Usage: vln eval [OPTIONS] --config <CONFIG>"\n' >"$work/bin-old/vln"; chmod +x "$work/bin-old/vln"
expect_usage "a vln without eval --shard" --config configs/ci_oracle.toml --shards 2 --out "$work/bad" --vln "$work/bin-old/vln"
check "nothing was submitted" [ "$(squeue -h | wc -l; scontrol -o show job 2>/dev/null | wc -l)" = "$before" ]

if [[ -n $real ]]; then
    echo "== 4. the real vln ($real), configs/ci_oracle.toml, 2 shards"
    if ! "$real" eval --help | grep -q -- '--shard'; then
        fail "$real has no eval --shard"
    else
        out=$work/real
        "${submit[@]}" --config configs/ci_oracle.toml --shards 2 --out "$out" --vln "$real" --cpus-per-task 1
        read -r aid mid < <(ids_of "$out")
        wait_jobs "$aid,$mid"
        scontrol -o show job "$aid" | field JobState | tr '\n' ' '; scontrol -o show job "$mid" | field JobState
        check "2 shard tasks COMPLETED" [ "$(scontrol -o show job "$aid" | grep -c 'JobState=COMPLETED .*ExitCode=0:0' || true)" = 2 ]
        check "merge COMPLETED" [ "$(scontrol -o show job "$mid" | field JobState)" = COMPLETED ]
        tail -n 3 "$out"/logs/merge-"$mid".out
        "$real" eval --config configs/ci_oracle.toml --out "$work/unsharded" --threads 1 --quiet | tail -n 1
        whole=$(find "$work/unsharded" -mindepth 2 -maxdepth 2 -name summary.json)
        merged=$(cat "$out/result")/summary.json
        check "merged summary.json rows == the unsharded run's" python3 - "$whole" "$merged" <<'EOF'
import json, sys
a, b = (json.load(open(p)) for p in sys.argv[1:3])
print(f"    unsharded: {a['episodes_run']} episodes, {len(a['rows'])} rows; merged: {b['episodes_run']} episodes, {len(b['rows'])} rows")
for ra, rb in zip(a["rows"], b["rows"]):
    s = ra["summary"]
    print(f"    {ra['dataset']}/{ra['split']}/{ra['language'] or 'all'}: n={s['episodes']} SR={s['sr']:.3f} SPL={s['spl']:.4f} nDTW={s['ndtw']:.4f}  merged equal: {ra == rb}")
sys.exit(0 if a["rows"] == b["rows"] else 1)
EOF
    fi
fi

echo "== $fails failed"
[[ $fails -eq 0 ]]
