#!/bin/bash
# vti batch as a Slurm job array: each task describes its share of the videos (--shard auto
# reads SLURM_ARRAY_TASK_ID, SLURM_ARRAY_TASK_MIN and SLURM_ARRAY_TASK_COUNT), all tasks write
# to one output folder, and a task run again skips the videos already stored.
#
#   sbatch --array=0-15 examples/slurm/batch.sbatch tours/ runs/tours
#   sbatch --array=0-15 examples/slurm/batch.sbatch manifest.csv runs/yt --speaker vlm --model DIR
#
# Give --array as a range (0-15, or 1-16): a list with gaps cannot be split into shards.
#SBATCH --job-name=vti-batch
#SBATCH --cpus-per-task=4
#SBATCH --mem=8G
#SBATCH --time=12:00:00
#SBATCH --output=vti-batch-%A_%a.log
set -euo pipefail
if [ $# -lt 2 ]; then
  echo "usage: sbatch --array=0-N examples/slurm/batch.sbatch INPUT OUT [vti batch options]" >&2
  exit 2
fi
input=$1 out=$2
shift 2
exec vti --threads "${SLURM_CPUS_PER_TASK:-1}" batch "$input" --out "$out" --shard auto "$@"
