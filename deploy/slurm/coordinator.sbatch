#!/bin/bash
# The granflux coordinator as a long Slurm job (when no service node is
# available). It writes its address, http://NODE:PORT, to
# $GRANFLUX_ADDRESS_FILE (on a file system the workers share) once it
# listens; workers.sbatch reads it.
#   sbatch --export=ALL,GRANFLUX_DATA=/shared/granflux,GRANFLUX_ADDRESS_FILE=/shared/granflux/address deploy/slurm/coordinator.sbatch
# GRANFLUX_TOKEN_FILE defaults to $GRANFLUX_DATA/token (created, mode 0600,
# if missing); GRANFLUX_PORT (default 7070; 0 picks a free port) is the one
# TCP port the workers and clients connect to. GRANFLUX_BIN overrides the
# binary (default: granflux on PATH).
#SBATCH --job-name=granflux-coordinator
#SBATCH --ntasks=1
#SBATCH --cpus-per-task=2
#SBATCH --time=7-00:00:00
set -euo pipefail
: "${GRANFLUX_DATA:?set GRANFLUX_DATA to a directory on a shared file system}"
: "${GRANFLUX_ADDRESS_FILE:?set GRANFLUX_ADDRESS_FILE}"
: "${GRANFLUX_TOKEN_FILE:=$GRANFLUX_DATA/token}"
PORT=${GRANFLUX_PORT:-7070}
mkdir -p "$GRANFLUX_DATA"
[ -s "$GRANFLUX_TOKEN_FILE" ] || (umask 077; head -c 32 /dev/urandom | base64 > "$GRANFLUX_TOKEN_FILE")
rm -f "$GRANFLUX_ADDRESS_FILE" "$GRANFLUX_ADDRESS_FILE.bound"
"${GRANFLUX_BIN:-granflux}" coordinator --listen "0.0.0.0:$PORT" --data "$GRANFLUX_DATA" \
  --token-file "$GRANFLUX_TOKEN_FILE" --address-file "$GRANFLUX_ADDRESS_FILE.bound" &
PID=$!
trap 'kill -INT $PID 2>/dev/null; wait $PID' TERM INT
# Advertise this node's name and the bound port, not the wildcard address.
for _ in $(seq 300); do [ -s "$GRANFLUX_ADDRESS_FILE.bound" ] && break; kill -0 $PID || exit 1; sleep 0.2; done
BOUND=$(cat "$GRANFLUX_ADDRESS_FILE.bound")
echo "http://$(hostname -f):${BOUND##*:}" > "$GRANFLUX_ADDRESS_FILE.tmp" && mv "$GRANFLUX_ADDRESS_FILE.tmp" "$GRANFLUX_ADDRESS_FILE"
echo "granflux coordinator: slurm job ${SLURM_JOB_ID:-?} at $(cat "$GRANFLUX_ADDRESS_FILE")"
wait $PID
