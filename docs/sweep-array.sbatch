#!/bin/bash
# A vmap sweep as a Slurm array job: one task per cell, into a runs dir every node sees.
#   sbatch --array=0-59 docs/sweep-array.sbatch        (vmap sweep --name e3 ... --list: the cells, 0..N-1)
# A task resubmitted keeps its finished cell and resumes a stopped one. The compute nodes write
# run folders only; the login node's next `vmap runs list` indexes them.
#SBATCH --job-name=vmap-e3
#SBATCH --cpus-per-task=2
#SBATCH --mem=8G
#SBATCH --time=01:00:00
#SBATCH --signal=B:TERM@120          # SIGTERM 2 min before the limit: the run writes a checkpoint
#SBATCH --output=logs/%x-%a.out

set -euo pipefail
source .venv/bin/activate
export VMAP_THREADS=$SLURM_CPUS_PER_TASK
exec vmap sweep --name e3 --er 0.01..0.05 --algo a3c,vma3c --preset two-agent,three-agent --seeds 3 \
    --steps 1000000 --runs-dir /shared/vmap-runs --index "$SLURM_ARRAY_TASK_ID"
