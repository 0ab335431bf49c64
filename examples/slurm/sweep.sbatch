#!/bin/bash
# A jaxstl sweep on a Slurm allocation: Ray's head on the first node, a Ray worker on each
# of the others, the sweep run on the head (docs/sweeps.md). Submit from a directory that
# every node sees, with jaxstl installed (pip install -e ".[rl,sweep]") in the same
# environment on every node:
#
#   sbatch examples/slurm/sweep.sbatch
#
# Edit the #SBATCH lines for your cluster (partition, account, time) and SWEEP for the grid.
#SBATCH --job-name=jaxstl-sweep
#SBATCH --nodes=3
#SBATCH --ntasks-per-node=1
#SBATCH --cpus-per-task=16
#SBATCH --mem=0
#SBATCH --time=12:00:00
#SBATCH --output=jaxstl-sweep-%j.log

set -euo pipefail
SWEEP=(--env hopper,walker2d,halfcheetah,ant,swimmer,humanoid --seeds 1-5
       --run-dir "$PWD/results/table4-sweep")

nodes=($(scontrol show hostnames "$SLURM_JOB_NODELIST"))
head=${nodes[0]}
port=6379
# the cells' processes at normal priority (Ray's workers default to niceness 15)
export RAY_worker_niceness=0

srun --nodes=1 --ntasks=1 -w "$head" \
    ray start --head --node-ip-address="$head" --port=$port \
    --num-cpus="$SLURM_CPUS_PER_TASK" --include-dashboard=false --block &
sleep 20
for node in "${nodes[@]:1}"; do
    srun --nodes=1 --ntasks=1 -w "$node" \
        ray start --address="$head:$port" --num-cpus="$SLURM_CPUS_PER_TASK" --block &
done
sleep 20

# the sweep itself on the head node; a finished cell is not run again, so a second
# submission of this script (after a time limit, a node failure) resumes the grid
srun --nodes=1 --ntasks=1 --overlap -w "$head" \
    jaxstl sweep --address "$head:$port" --no-progress "${SWEEP[@]}"
