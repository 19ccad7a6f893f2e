#!/usr/bin/env bash
# Submit `mpcvs reproduce` as an array of SHARDS tasks and its report as a
# job that starts when the array has ended (whether or not every task
# succeeded: the report names missing episodes; re-submit the array to fill
# them in, finished episodes are skipped).
#   scripts/slurm/submit-reproduce.sh SHARDS OUT_DIR [reproduce flags...]
set -euo pipefail
SHARDS=${1:?usage: submit-reproduce.sh SHARDS OUT_DIR [reproduce flags...]}
OUT=${2:?usage: submit-reproduce.sh SHARDS OUT_DIR [reproduce flags...]}
shift 2
HERE=$(cd "$(dirname "$0")" && pwd)
array=$(sbatch --parsable --array=0-$((SHARDS - 1)) "$HERE/reproduce.sbatch" "$OUT" "$@")
report=$(sbatch --parsable --dependency=afterany:"$array" "$HERE/report.sbatch" "$OUT")
echo "array job $array ($SHARDS shards), report job $report; results in $OUT"
