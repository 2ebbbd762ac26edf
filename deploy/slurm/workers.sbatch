#!/bin/bash
# granflux workers as a Slurm job array: each array task is one worker with
# one slot per allocated CPU, exiting after GRANFLUX_IDLE seconds without work
# (so the array drains when the queue is empty).
#
# By hand (the coordinator's address from its address file):
#   sbatch --array=0-15 --export=ALL,GRANFLUX_ADDRESS_FILE=/shared/granflux/address,GRANFLUX_TOKEN_FILE=/shared/granflux/token deploy/slurm/workers.sbatch
# `granflux alloc slurm` submits it with GRANFLUX_COORDINATOR, GRANFLUX_IDLE,
# GRANFLUX_TOKEN_FILE (and GRANFLUX_CA_CERT) exported. The token is passed as
# a file path, never its value. With a separate worker token (coordinator
# --worker-token-file), export GRANFLUX_WORKER_TOKEN_FILE too: the worker
# uses it instead. GRANFLUX_BIN overrides the binary (default: granflux on
# PATH).
#SBATCH --job-name=granflux-workers
#SBATCH --ntasks=1
#SBATCH --cpus-per-task=4
#SBATCH --time=24:00:00
set -euo pipefail
if [ -z "${GRANFLUX_COORDINATOR:-}" ]; then
  : "${GRANFLUX_ADDRESS_FILE:?set GRANFLUX_COORDINATOR or GRANFLUX_ADDRESS_FILE (written by the coordinator)}"
  # The coordinator job may still be starting: wait up to 10 minutes for its address.
  for _ in $(seq 600); do [ -s "$GRANFLUX_ADDRESS_FILE" ] && break; sleep 1; done
  GRANFLUX_COORDINATOR=$(cat "$GRANFLUX_ADDRESS_FILE")
fi
ARGS=(--coordinator "$GRANFLUX_COORDINATOR" --slots "${SLURM_CPUS_PER_TASK:-1}" --idle-timeout "${GRANFLUX_IDLE:-300}")
[ -n "${GRANFLUX_TOKEN_FILE:-}" ] && ARGS+=(--token-file "$GRANFLUX_TOKEN_FILE")
[ -n "${GRANFLUX_CA_CERT:-}" ] && ARGS+=(--ca-cert "$GRANFLUX_CA_CERT")
echo "granflux worker: slurm job ${SLURM_ARRAY_JOB_ID:-${SLURM_JOB_ID:-?}}_${SLURM_ARRAY_TASK_ID:-0} on $(hostname), ${SLURM_CPUS_PER_TASK:-1} slot(s), coordinator $GRANFLUX_COORDINATOR"
exec "${GRANFLUX_BIN:-granflux}" worker "${ARGS[@]}"
