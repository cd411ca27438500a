#!/usr/bin/env bash
# A stand-in for `vln` in scripts/slurm/test_array.sh: `eval --shard I/N` and `merge` as the
# real binary does them on the command line (flags, run folders, the last stdout line
# `... results in <folder>`), without running any episode. Every call appends one line to
# calls.log beside this file: a start line and an end line, with the time, the Slurm job and
# array task ids and the arguments. FAKE_VLN_FAIL_SHARD=I makes shard I create its run
# folder and then fail with exit 4, as a real run that failed after it started.
set -euo pipefail
log=$(dirname "$(realpath "$0")")/calls.log
stamp() { date +%s.%N; }
note() { printf '%s %s job=%s task=%s %s\n' "$(stamp)" "$1" "${SLURM_JOB_ID:--}" "${SLURM_ARRAY_TASK_ID:--}" "$2" >>"$log"; }
# `vln eval --help` (eval_array.sh looks for --shard in it) is answered without a log line.
if [[ ${2:-} == --help ]]; then
    echo "Usage: vln $1 [OPTIONS] (fake: eval --config C --shard I/N [--out D] [--resume D] [--threads T] [--quiet]; merge [--out D] RUN...)"
    exit 0
fi
all="$*"
note start "$all"
trap 'note "end rc=$?" "$all"' EXIT

cmd=${1:-}; shift || true
case $cmd in
    eval)
        config="" shard="" out="" resume="" threads=""
        while [[ $# -gt 0 ]]; do
            case $1 in
                --config) config=$2; shift 2 ;;
                --shard) shard=$2; shift 2 ;;
                --out) out=$2; shift 2 ;;
                --resume) resume=$2; shift 2 ;;
                --threads) threads=$2; shift 2 ;;
                -q|--quiet) shift ;;
                *) echo "error: unexpected argument '$1'" >&2; exit 2 ;;
            esac
        done
        [[ -f $config ]] || { echo "error: no config $config" >&2; exit 3; }
        [[ $shard =~ ^([0-9]+)/([0-9]+)$ ]] || { echo "error: --shard I/N, got '$shard'" >&2; exit 2; }
        i=${BASH_REMATCH[1]} n=${BASH_REMATCH[2]}
        ((i >= 1 && i <= n)) || { echo "error: shard $shard out of range" >&2; exit 2; }
        if [[ -n $resume ]]; then
            [[ -f $resume/run.json ]] || { echo "error: $resume is not a run folder" >&2; exit 3; }
            dir=$resume
        else
            dir=${out:-results/runs}/fake-$(date -u +%Y%m%d-%H%M%S)-$$
            mkdir -p "$dir"
            printf '{"name":"fake","shard":"%s","config":"%s"}\n' "$shard" "$config" >"$dir/run.json"
        fi
        sleep 1
        if [[ ${FAKE_VLN_FAIL_SHARD:-} == "$i" ]]; then
            echo "error: shard $shard failed (FAKE_VLN_FAIL_SHARD)" >&2; exit 4
        fi
        echo "shard $shard threads ${threads:-default}" >"$dir/summary.json"
        echo "7 episodes in 1.0 s (7.0 episodes/s, ${threads:-1} threads); results in $dir"
        ;;
    merge)
        out=results/runs runs=()
        while [[ $# -gt 0 ]]; do
            case $1 in
                --out) out=$2; shift 2 ;;
                -*) echo "error: unexpected argument '$1'" >&2; exit 2 ;;
                *) runs+=("$1"); shift ;;
            esac
        done
        ((${#runs[@]} >= 1)) || { echo "error: no run folders" >&2; exit 2; }
        for r in "${runs[@]}"; do
            [[ -f $r/summary.json ]] || { echo "error: $r is not a finished run folder" >&2; exit 3; }
        done
        dir=$out/fake-merged-$(date -u +%Y%m%d-%H%M%S)-$$
        mkdir -p "$dir"
        printf '%s\n' "${runs[@]}" >"$dir/inputs"
        echo "merged ${#runs[@]} shards; results in $dir"
        ;;
    *) echo "fake vln: only eval and merge" >&2; exit 2 ;;
esac
