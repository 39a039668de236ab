#!/bin/bash
# parrbsm as a Slurm batch job that survives its wall-time limit: Slurm sends SIGTERM to this
# shell 3 minutes before the limit (--signal); the shell passes it to the job step, parrbsm
# writes a checkpoint and closes its output (exit 143), and the job resubmits itself, the next
# one restarting from the checkpoint (on whatever nodes and rank count it gets).
#
#   sbatch --export=ALL,CASE=cases/brick_wall.toml,OUT=$PWD/wall.h5 scripts/slurm/parrbsm.sbatch
#   DRY_RUN=1 CASE=... bash scripts/slurm/parrbsm.sbatch     # print what would be launched
#
# Site set-up: load the MPI module that mpi4py was built against (see docs/cluster.md, "Cluster MPI").
#SBATCH --job-name=parrbsm
#SBATCH --nodes=2
#SBATCH --ntasks-per-node=32
#SBATCH --time=04:00:00
#SBATCH --signal=B:TERM@180
#SBATCH --output=%x-%j.out
#SBATCH --open-mode=append
set -uo pipefail

CASE=${CASE:?set CASE to a case file}
OUT=${OUT:-$PWD/$(basename "${CASE%.toml}").h5}
CKPT=${CKPT:-${OUT%.h5}.ckpt.h5}
EVERY=${EVERY:-100000}        # also a checkpoint every EVERY steps (or simulated seconds, with s), against node failures
LAUNCH=${LAUNCH:-srun}         # srun (Slurm's own launcher) or mpirun (the MPI's; same MPI as mpi4py)
NTASKS=${SLURM_NTASKS:-${NTASKS:-2}}
PARRBSM=${PARRBSM:-parrbsm}    # e.g. $HOME/parrbsm/.venv/bin/parrbsm
EXTRA=${EXTRA:-}               # more parrbsm options, e.g. "--end-time 20"
if [ -n "${SLURM_JOB_ID:-}" ]; then  # the script as submitted, not Slurm's spooled copy
    SCRIPT=$(scontrol show job "$SLURM_JOB_ID" | sed -n 's/^ *Command=//p')
fi
RESUBMIT=${RESUBMIT:-sbatch --export=ALL ${SCRIPT:-$0}}

# shellcheck disable=SC2206
args=("$CASE" --out "$OUT" --checkpoint "$CKPT" --checkpoint-every "$EVERY" -q $EXTRA)
[ -f "$CKPT" ] && args+=(--restart "$CKPT")
srun_cmd=(srun --kill-on-bad-exit=1 --ntasks="$NTASKS" "$PARRBSM" "${args[@]}")
mpirun_cmd=(mpirun -n "$NTASKS" "$PARRBSM" "${args[@]}")
echo "parrbsm job: srun launch:   ${srun_cmd[*]}"
echo "parrbsm job: mpirun launch: ${mpirun_cmd[*]}"
if [ -n "${DRY_RUN:-}" ]; then
    exit 0
fi

if [ "$LAUNCH" = srun ]; then "${srun_cmd[@]}" & else "${mpirun_cmd[@]}" & fi
pid=$!
trap 'echo "parrbsm job: time limit near, stopping with a checkpoint"; kill -TERM "$pid"' TERM
wait "$pid"; rc=$?
if [ "$rc" -gt 128 ] && kill -0 "$pid" 2>/dev/null; then  # wait was cut short by the trap
    wait "$pid"; rc=$?
fi
if [ "$rc" -eq 143 ] && [ -f "$CKPT" ]; then
    echo "parrbsm job: checkpoint $CKPT written; resubmitting to continue: $RESUBMIT"
    $RESUBMIT
    exit 0
fi
exit "$rc"
