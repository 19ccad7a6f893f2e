#!/usr/bin/env bash
# The report of a sharded study, run after its array (submit-*.sh make it a
# dependent job): merges whatever finished and names what is missing.
#SBATCH --job-name=mpcvs-report
#SBATCH --cpus-per-task=1
#SBATCH --mem=4G
#SBATCH --time=00:30:00
#SBATCH --output=mpcvs-report-%j.log
set -euo pipefail
OUT=${1:?usage: report.sbatch OUT_DIR}
MPCVS=${MPCVS:-mpcvs}
"$MPCVS" report --out "$OUT"
