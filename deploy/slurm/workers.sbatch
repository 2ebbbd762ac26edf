#!/bin/bash
# granflux workers as a Slurm job array: each array task is one worker with
# one slot per allocated CPU, exiting after GRANFLUX_IDLE seconds without work.
#   sbatch --array=0-15 --export=ALL,GRANFLUX_ADDRESS_FILE=/shared/granflux/address,GRANFLUX_TOKEN_FILE=/shared/granflux/token deploy/slurm/workers.sbatch
#SBATCH --job-name=granflux-workers
#SBATCH --ntasks=1
#SBATCH --cpus-per-task=4
#SBATCH --time=24:00:00
set -euo pipefail
: "${GRANFLUX_ADDRESS_FILE:?set GRANFLUX_ADDRESS_FILE (written by the coordinator)}"
COORDINATOR=${GRANFLUX_COORDINATOR:-$(cat "$GRANFLUX_ADDRESS_FILE")}
TOKEN_ARGS=()
[ -n "${GRANFLUX_TOKEN_FILE:-}" ] && TOKEN_ARGS=(--token-file "$GRANFLUX_TOKEN_FILE")
exec granflux worker --coordinator "$COORDINATOR" --slots "${SLURM_CPUS_PER_TASK:-1}" \
  --idle-timeout "${GRANFLUX_IDLE:-300}" "${TOKEN_ARGS[@]}"
