#!/usr/bin/env bash
# One shard of `mpcvs reproduce` per array task. Submit with submit-reproduce.sh
# (which adds the report as a dependent job), or by hand:
#   sbatch --array=0-9 scripts/slurm/reproduce.sbatch /shared/results
# Every task of the array writes into the same directory; the shard comes
# from SLURM_ARRAY_TASK_ID and SLURM_ARRAY_TASK_COUNT.
#SBATCH --job-name=mpcvs-reproduce
#SBATCH --cpus-per-task=1
#SBATCH --mem=4G
#SBATCH --time=02:00:00
#SBATCH --output=mpcvs-reproduce-%A_%a.log
set -euo pipefail
OUT=${1:?usage: reproduce.sbatch OUT_DIR [reproduce flags...]}
shift
MPCVS=${MPCVS:-mpcvs}
# One thread per task: the episode's estimators then run as on one core.
export RAYON_NUM_THREADS=${SLURM_CPUS_PER_TASK:-1}
"$MPCVS" reproduce --out "$OUT" --jobs 1 --no-progress "$@"
