#!/usr/bin/env bash
# Submit one `vln eval` over a Slurm cluster: a job array with one shard per task
# (`vln eval --shard I/N`), then a merge job (`vln merge`) that starts only when every shard
# task ended with exit code 0 (--dependency=afterok). See docs/cluster.md.
#
#   bash scripts/slurm/eval_array.sh --config configs/etpnav_r2r.toml --shards 8 \
#       --out /shared/$USER/etpnav-r2r --cpus-per-task 8 --time 04:00:00 --partition gpu
#
# Layout under --out (it must be on a filesystem every node sees):
#   shards/I/<run folder>/   shard I's run folder (vln eval --out shards/I)
#   shards/I/run_dir         its path, written when the shard finished (exit 0)
#   merged/<run folder>/     the merged run; its path is written to `result`
#   logs/                    shard-I-<array job id>.out, merge-<job id>.out
#   slurm/                   the generated batch scripts, the submission's record, resubmit.sh
#
# A shard task that finds a run folder of an earlier attempt of the same shard (a requeued or
# resubmitted task) continues it with `vln eval --resume`, so submitting again into the same
# --out redoes only what is missing: `bash OUT/slurm/resubmit.sh [--only 3,5]`.
set -euo pipefail

prog=eval_array.sh
die() { echo "$prog: $*" >&2; exit 2; }

usage() {
    cat <<'EOF'
usage: eval_array.sh --config FILE --shards N --out DIR [options] [-- SBATCH_ARGS...]

  --config FILE        the vln config (paths in it are relative to this directory, the
                       jobs' working directory)
  --shards N           number of shards = array tasks (N >= 1)
  --out DIR            shared folder for the shards, the merged run and the logs
  --vln PATH           the vln binary the jobs run (default: `vln` on PATH, else
                       ./target/release/vln); must be visible on the compute nodes
  --cpus-per-task C    CPUs per shard task (default 1); vln eval runs with
                       --threads $SLURM_CPUS_PER_TASK
  --time T             time limit per shard task (sbatch --time)
  --partition P        partition of both jobs
  --mem M              memory per shard task (sbatch --mem)
  --gres G             generic resources per shard task (sbatch --gres, e.g. gpu:1)
  --max-parallel K     at most K shard tasks at once (--array=1-N%K)
  --only LIST          submit only these array indices (e.g. 3 or 2,5-7), to redo failed
                       shards in an earlier submission's --out; the merge still takes all N
  --merge-time T       time limit of the merge job
  --job-name NAME      job name (default vln-<config name>; the merge job gets NAME-merge)
  --dry-run            print the sbatch commands, submit and write nothing
  -h, --help           this help
  -- SBATCH_ARGS...    passed to both sbatch calls (e.g. --account=X --qos=Y)
EOF
}

config="" shards="" out="" vln="" cpus=1 time_limit="" partition="" mem="" gres=""
max_parallel="" only="" merge_time="" job_name="" dry_run=0
extra=()
orig_args=("$@") own_count=$#

need_val() { [[ $# -ge 2 && -n $2 ]] || die "$1 needs a value (see --help)"; }
while [[ $# -gt 0 ]]; do
    case $1 in
        --config) need_val "$@"; config=$2; shift 2 ;;
        --shards) need_val "$@"; shards=$2; shift 2 ;;
        --out) need_val "$@"; out=$2; shift 2 ;;
        --vln) need_val "$@"; vln=$2; shift 2 ;;
        --cpus-per-task) need_val "$@"; cpus=$2; shift 2 ;;
        --time) need_val "$@"; time_limit=$2; shift 2 ;;
        --partition) need_val "$@"; partition=$2; shift 2 ;;
        --mem) need_val "$@"; mem=$2; shift 2 ;;
        --gres) need_val "$@"; gres=$2; shift 2 ;;
        --max-parallel) need_val "$@"; max_parallel=$2; shift 2 ;;
        --only) need_val "$@"; only=$2; shift 2 ;;
        --merge-time) need_val "$@"; merge_time=$2; shift 2 ;;
        --job-name) need_val "$@"; job_name=$2; shift 2 ;;
        --dry-run) dry_run=1; shift ;;
        -h|--help) usage; exit 0 ;;
        --) own_count=$((${#orig_args[@]} - $#)); shift; extra=("$@"); break ;;
        *) die "unknown argument '$1' (sbatch arguments go after --; see --help)" ;;
    esac
done

# The options given before `--` (resubmit.sh repeats them; options given to it come after).
own_args=("${orig_args[@]:0:own_count}")

[[ -n $config ]] || die "--config is required (see --help)"
[[ -n $shards ]] || die "--shards is required (see --help)"
[[ -n $out ]] || die "--out is required (see --help)"
is_count() { [[ $1 =~ ^[0-9]{1,9}$ ]] && ((10#$1 >= 1)); }
is_count "$shards" || die "--shards must be an integer >= 1, got '$shards'"
shards=$((10#$shards))
is_count "$cpus" || die "--cpus-per-task must be an integer >= 1, got '$cpus'"
if [[ -n $max_parallel ]]; then
    is_count "$max_parallel" || die "--max-parallel must be an integer >= 1, got '$max_parallel'"
fi
array="1-$shards"
if [[ -n $only ]]; then
    [[ $only =~ ^[0-9]+(-[0-9]+)?(,[0-9]+(-[0-9]+)?)*$ ]] || die "--only must be indices like 3 or 2,5-7, got '$only'"
    for n in ${only//[,-]/ }; do
        ((10#$n >= 1 && 10#$n <= shards)) || die "--only: index $n is not in 1-$shards"
    done
    array=$only
fi
[[ -n $max_parallel ]] && array="$array%$max_parallel"

[[ -f $config && -r $config ]] || die "config '$config' is not a readable file"
config=$(realpath "$config")
if [[ -z $vln ]]; then
    if command -v vln >/dev/null 2>&1; then vln=$(command -v vln)
    elif [[ -x target/release/vln ]]; then vln=target/release/vln
    else die "no vln binary: pass --vln PATH (or put vln on PATH)"; fi
fi
[[ -f $vln && -x $vln ]] || die "--vln '$vln' is not an executable file"
vln=$(realpath "$vln")
# An old vln fails every task only once they run; say so now.
if help=$("$vln" eval --help 2>&1); then
    grep -q -- '--shard' <<<"$help" || die "$vln has no 'eval --shard' (too old a vln? rebuild it)"
else
    echo "$prog: warning: '$vln eval --help' does not run here; the compute nodes must be able to run it" >&2
fi
if [[ $dry_run -eq 0 ]]; then
    command -v sbatch >/dev/null 2>&1 || die "sbatch not found: run this on a Slurm submit (login) node"
fi
[[ -n $job_name ]] || job_name="vln-$(basename "$config" .toml)"
workdir=$PWD

# Absolute --out without requiring it to exist yet.
case $out in /*) ;; *) out=$workdir/$out ;; esac
out=$(realpath -m "$out")

# One --out holds one evaluation: the same config, vln and number of shards every time.
record="config=$config
shards=$shards
vln=$vln"
if [[ -f $out/slurm/submission ]]; then
    if [[ $(<"$out/slurm/submission") != "$record" ]]; then
        die "$out already holds another evaluation:
$(sed 's/^/    /' "$out/slurm/submission")
  this submission:
    ${record//$'\n'/$'\n'    }
  use another --out, or the same --config, --vln and --shards to resubmit"
    fi
    resubmit=1
else
    [[ -n $only ]] && die "--only redoes shards of an earlier submission, but $out has none"
    if [[ -d $out/shards ]] && [[ -n $(ls -A "$out/shards") ]]; then
        die "$out/shards is not empty but has no submission record; use another --out"
    fi
    resubmit=0
fi

q() { printf '%q' "$1"; }

# Written into both generated scripts (declare -f): the run folder named by the last line of
# vln's output file $1 (`... results in DIR`), or an error from script $2.
run_folder_of() {
    local last run
    last=$(tail -n 1 "$1")
    run=${last##*results in }
    if [[ $last != *"results in "* || ! -d $run ]]; then
        echo "$2: vln's last line does not name its run folder: $last" >&2
        return 1
    fi
    printf '%s\n' "$run"
}

shard_script() {
    cat <<EOF
#!/usr/bin/env bash
# Generated by scripts/slurm/eval_array.sh: shard \$SLURM_ARRAY_TASK_ID of $shards.
set -euo pipefail
VLN=$(q "$vln")
CONFIG=$(q "$config")
SHARDS=$shards
OUT=$(q "$out")
EOF
    declare -f run_folder_of
    cat <<'EOF'
i=${SLURM_ARRAY_TASK_ID:?shard.sh runs as a Slurm array task (sbatch --array)}
if ! [[ $i =~ ^[0-9]+$ ]] || ((i < 1 || i > SHARDS)); then
    echo "shard.sh: array index $i is not in 1-$SHARDS" >&2; exit 2
fi
threads=${SLURM_CPUS_PER_TASK:-1}
dir=$OUT/shards/$i
mkdir -p "$dir"
args=(eval --config "$CONFIG" --shard "$i/$SHARDS" --threads "$threads" --quiet)
# A run folder of an earlier attempt of this shard (requeued, resubmitted): continue it.
prev=()
if [[ -s $dir/run_dir ]]; then
    prev=("$(<"$dir/run_dir")")
else
    while IFS= read -r f; do prev+=("${f%/run.json}"); done < <(find "$dir" -mindepth 2 -maxdepth 2 -name run.json | sort)
fi
if ((${#prev[@]} > 1)); then
    echo "shard.sh: shard $i has several run folders; keep the one to continue, move the others away:" >&2
    printf '    %s\n' "${prev[@]}" >&2
    exit 2
elif ((${#prev[@]} == 1)); then
    args+=(--resume "${prev[0]}")
else
    args+=(--out "$dir")
fi
echo "shard $i/$SHARDS on $(hostname), job ${SLURM_ARRAY_JOB_ID:-?}_$i, $threads threads"
echo "+ $VLN ${args[*]}"
rm -f "$dir/run_dir"
"$VLN" "${args[@]}" | tee "$dir/eval.out" || {
    rc=${PIPESTATUS[0]}
    case $rc in
        2) why="a usage error, nothing ran" ;;
        3) why="bad input (config, episodes, captures or models), nothing ran" ;;
        4) why="the run failed after it started; its finished episodes are kept and resubmitting the shard continues it" ;;
        *) why="resubmitting the shard continues its run folder" ;;
    esac
    echo "shard.sh: vln eval of shard $i/$SHARDS exited $rc: $why" >&2
    exit "$rc"
}
run=$(run_folder_of "$dir/eval.out" shard.sh) || exit 1
printf '%s\n' "$run" >"$dir/run_dir.tmp" && mv "$dir/run_dir.tmp" "$dir/run_dir"
echo "shard $i/$SHARDS done: $run"
EOF
}

merge_script() {
    cat <<EOF
#!/usr/bin/env bash
# Generated by scripts/slurm/eval_array.sh: merges the $shards shards.
set -euo pipefail
VLN=$(q "$vln")
SHARDS=$shards
OUT=$(q "$out")
EOF
    declare -f run_folder_of
    cat <<'EOF'
runs=() missing=()
for ((i = 1; i <= SHARDS; i++)); do
    if [[ -s $OUT/shards/$i/run_dir ]]; then runs+=("$(<"$OUT/shards/$i/run_dir")")
    else missing+=("$i"); fi
done
if ((${#missing[@]} > 0)); then
    list=$(IFS=,; echo "${missing[*]}")
    echo "merge.sh: shards without a finished run: $list; redo them with: bash $OUT/slurm/resubmit.sh --only $list" >&2
    exit 3
fi
mkdir -p "$OUT/merged"
echo "+ $VLN merge --out $OUT/merged ${runs[*]}"
"$VLN" merge --out "$OUT/merged" "${runs[@]}" | tee "$OUT/merge.out" || {
    rc=${PIPESTATUS[0]}
    echo "merge.sh: vln merge exited $rc; nothing was merged" >&2
    exit "$rc"
}
run=$(run_folder_of "$OUT/merge.out" merge.sh) || exit 1
printf '%s\n' "$run" >"$OUT/result.tmp" && mv "$OUT/result.tmp" "$OUT/result"
echo "merged $SHARDS shards: $run"
EOF
}

shard_cmd=(sbatch --parsable --job-name "$job_name" --array "$array" --cpus-per-task "$cpus"
    --chdir "$workdir" --output "$out/logs/shard-%a-%A.out")
[[ -n $time_limit ]] && shard_cmd+=(--time "$time_limit")
[[ -n $partition ]] && shard_cmd+=(--partition "$partition")
[[ -n $mem ]] && shard_cmd+=(--mem "$mem")
[[ -n $gres ]] && shard_cmd+=(--gres "$gres")
shard_cmd+=("${extra[@]}" "$out/slurm/shard.sh")

merge_cmd=(sbatch --parsable --job-name "$job_name-merge" --cpus-per-task 1 --kill-on-invalid-dep=yes
    --chdir "$workdir" --output "$out/logs/merge-%j.out")
[[ -n $merge_time ]] && merge_cmd+=(--time "$merge_time")
[[ -n $partition ]] && merge_cmd+=(--partition "$partition")
merge_tail=("${extra[@]}" "$out/slurm/merge.sh")

if [[ $dry_run -eq 1 ]]; then
    echo "would write $out/slurm/{shard.sh,merge.sh} and submit:"
    printf '%q ' "${shard_cmd[@]}"; echo
    printf '%q ' "${merge_cmd[@]}" --dependency=afterok:ARRAY_JOB_ID "${merge_tail[@]}"; echo
    exit 0
fi

mkdir -p "$out/shards" "$out/logs" "$out/slurm"
shard_script >"$out/slurm/shard.sh"
merge_script >"$out/slurm/merge.sh"
chmod +x "$out/slurm/shard.sh" "$out/slurm/merge.sh"
printf '%s\n' "$record" >"$out/slurm/submission"
{
    echo "#!/usr/bin/env bash"
    echo "# Submit this evaluation again (finished shards are kept); options given here, such as --only 3, override the original ones."
    printf 'cd %q && exec bash %q' "$workdir" "$(realpath "${BASH_SOURCE[0]}")"
    printf ' %q' "${own_args[@]}"
    printf ' "$@"'
    if [[ ${#extra[@]} -gt 0 ]]; then printf ' --'; printf ' %q' "${extra[@]}"; fi
    echo
} >"$out/slurm/resubmit.sh"

submit() {  # prints the job id of `sbatch --parsable` (id or id;cluster)
    local id
    id=$("$@") || return 1
    id=${id%%;*}
    [[ $id =~ ^[0-9]+$ ]] || { echo "$prog: sbatch printed '$id', not a job id" >&2; return 1; }
    echo "$id"
}

array_id=$(submit "${shard_cmd[@]}") || die "sbatch of the shard array failed (command: ${shard_cmd[*]})"
echo "submitted shards: job array $array_id, tasks $array of $shards ($cpus CPUs each)"
merge_cmd+=(--dependency="afterok:$array_id" "${merge_tail[@]}")
if ! merge_id=$(submit "${merge_cmd[@]}"); then
    echo "$prog: sbatch of the merge job failed; the shards still run. Submit the merge by hand:" >&2
    printf '    %q ' "${merge_cmd[@]}" >&2; echo >&2
    exit 1
fi
printf '%s %s %s\n' "$(date -u +%FT%TZ)" "$array_id" "$merge_id" >>"$out/slurm/jobs"
echo "submitted merge: job $merge_id (starts when every task of $array_id exits 0)"
[[ $resubmit -eq 1 ]] && echo "resubmission: shards with a run folder continue it (vln eval --resume)"
echo "logs in $out/logs; watch with: squeue -j $array_id,$merge_id"
echo "the merged run's folder will be named in $out/result"
