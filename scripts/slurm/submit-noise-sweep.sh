#!/usr/bin/env bash
# Submit a robustness study (`mpcvs noise-sweep`) as an array of SHARDS
# tasks and its report (noise.md, noise.csv, noise.png/svg) as a job that
# starts when the array has ended, whether or not every task succeeded: the
# report names missing episodes; re-submit the array to fill them in.
#   scripts/slurm/submit-noise-sweep.sh SHARDS OUT_DIR [noise-sweep flags...]
set -euo pipefail
SHARDS=${1:?usage: submit-noise-sweep.sh SHARDS OUT_DIR [noise-sweep flags...]}
OUT=${2:?usage: submit-noise-sweep.sh SHARDS OUT_DIR [noise-sweep flags...]}
shift 2
HERE=$(cd "$(dirname "$0")" && pwd)
array=$(sbatch --parsable --array=0-$((SHARDS - 1)) "$HERE/noise-sweep.sbatch" "$OUT" "$@")
report=$(sbatch --parsable --dependency=afterany:"$array" "$HERE/report.sbatch" "$OUT")
echo "array job $array ($SHARDS shards), report job $report; results in $OUT"
