#!/bin/bash
# The granflux coordinator as a long Slurm job (when no service node is
# available). It writes its address to $GRANFLUX_ADDRESS_FILE (on a shared
# file system) for the workers to read.
#   sbatch --export=ALL,GRANFLUX_DATA=/shared/granflux,GRANFLUX_ADDRESS_FILE=/shared/granflux/address deploy/slurm/coordinator.sbatch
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
# Advertise this node's name, not the wildcard address it listens on.
echo "http://$(hostname -f):$PORT" > "$GRANFLUX_ADDRESS_FILE.tmp" && mv "$GRANFLUX_ADDRESS_FILE.tmp" "$GRANFLUX_ADDRESS_FILE"
exec granflux coordinator --listen "0.0.0.0:$PORT" --data "$GRANFLUX_DATA" --token-file "$GRANFLUX_TOKEN_FILE"
