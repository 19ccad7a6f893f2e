#!/usr/bin/env bash
# One shard of a robustness study (`mpcvs noise-sweep`) per array task.
# Submit with submit-noise-sweep.sh (which adds the report as a dependent
# job), or by hand:
#   sbatch --array=0-19 scripts/slurm/noise-sweep.sbatch /shared/noise \
#       --seeds 2 --model latency --levels 24,12,6 --model ou --levels 0.5,0.25
# Every task gets the same flags: they define the study's job list, which
# the shards split. The shard comes from SLURM_ARRAY_TASK_ID and
# SLURM_ARRAY_TASK_COUNT.
#SBATCH --job-name=mpcvs-noise
#SBATCH --cpus-per-task=1
#SBATCH --mem=4G
#SBATCH --time=04:00:00
#SBATCH --output=mpcvs-noise-%A_%a.log
set -euo pipefail
OUT=${1:?usage: noise-sweep.sbatch OUT_DIR [noise-sweep flags...]}
shift
MPCVS=${MPCVS:-mpcvs}
export RAYON_NUM_THREADS=${SLURM_CPUS_PER_TASK:-1}
"$MPCVS" noise-sweep --out "$OUT" --jobs 1 --no-progress "$@"
