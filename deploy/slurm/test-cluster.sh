#!/usr/bin/env bash
# End-to-end test of the Slurm path against a real Slurm: a single-node
# cluster on 127.0.0.1 (munged, slurmctld, slurmd started here as ordinary
# background processes, no systemd, no cgroups), the granflux coordinator as
# a Slurm job (deploy/slurm/coordinator.sbatch, writing its address to a
# file), `granflux alloc slurm` submitting deploy/slurm/workers.sbatch arrays
# through the real sbatch while a small sweep is queued, then a worker array
# submitted by hand that finds the coordinator through the address file.
#
#   deploy/slurm/test-cluster.sh [PATH/TO/granflux]     (default: granflux on PATH)
#
# Installs slurm-wlm and munge with apt-get when slurmctld is missing (needs
# root and Debian's mirrors). Everything lives in one temporary directory;
# on exit (trap) it cancels the test cluster's jobs and stops only the
# processes it started, by the pids it recorded. Exits non-zero with a line
# starting "test-cluster: FAIL:" on any failure (the logs are printed then).
# GRANFLUX_SLURM_RESULTS=DIR copies the evidence (status, runs table, alloc
# log, worker outputs, Slurm's job completion log) there for the caller.
set -euo pipefail

HERE=$(cd "$(dirname "$0")" && pwd)
BIN=${1:-$(command -v granflux || true)}
T0=$SECONDS
say() { echo "test-cluster [$((SECONDS - T0))s]: $*" >&2; }
fail() {
  echo "test-cluster: FAIL: $*" >&2
  exit 1
}
[ -n "$BIN" ] && [ -x "$BIN" ] || fail "no granflux binary (give its path as the first argument)"
BIN=$(cd "$(dirname "$BIN")" && pwd)/$(basename "$BIN")

if ! command -v slurmctld >/dev/null 2>&1; then
  [ "$(id -u)" = 0 ] || fail "slurmctld is not installed and this is not root (apt-get install slurm-wlm munge)"
  say "installing slurm-wlm and munge"
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -qq >/dev/null
  apt-get install -y -qq --no-install-recommends slurm-wlm munge >/dev/null
fi
for c in munged mungekey slurmctld slurmd sbatch squeue sinfo scancel; do
  command -v "$c" >/dev/null 2>&1 || fail "$c not found after installing slurm-wlm and munge"
done

# munged wants execute permission for all on its socket's directories; the
# key stays 0600.
DIR=$(mktemp -d /tmp/granflux-slurm.XXXXXX)
chmod 755 "$DIR"
mkdir -p "$DIR"/{munge,state,spool,run,log,out,data}
PIDS=()      # every process this script started, in start order
NAMES=()

start() { # start NAME LOG CMD...: runs CMD in the background, records its pid
  local name=$1 log=$2
  shift 2
  "$@" >"$log" 2>&1 &
  PIDS+=($!)
  NAMES+=("$name")
  say "started $name (pid $!)"
}

stop_pid() { # stop_pid PID NAME: SIGTERM, then SIGKILL after 10 s
  local pid=$1 name=$2
  kill -0 "$pid" 2>/dev/null || return 0
  kill -TERM "$pid" 2>/dev/null || true
  for _ in $(seq 100); do kill -0 "$pid" 2>/dev/null || break; sleep 0.1; done
  if kill -0 "$pid" 2>/dev/null; then
    echo "test-cluster: $name (pid $pid) ignored SIGTERM; SIGKILL" >&2
    kill -KILL "$pid" 2>/dev/null || true
  fi
  wait "$pid" 2>/dev/null || true
}

cleanup() {
  local rc=$?
  set +e
  if [ -n "${SLURM_CONF:-}" ] && [ -n "${CTLD_PID:-}" ] && kill -0 "$CTLD_PID" 2>/dev/null; then
    # This cluster's jobs only (SLURM_CONF points at it), so that no
    # slurmstepd outlives the daemons.
    local jobs
    jobs=$(squeue -h -o %A 2>/dev/null | tr '\n' ' ')
    if [ -n "${jobs// /}" ]; then
      scancel $jobs 2>/dev/null
      for _ in $(seq 100); do [ -z "$(squeue -h -o %A 2>/dev/null)" ] && break; sleep 0.1; done
    fi
  fi
  local i
  for ((i = ${#PIDS[@]} - 1; i >= 0; i--)); do stop_pid "${PIDS[$i]}" "${NAMES[$i]}"; done
  if [ "$rc" != 0 ]; then
    for f in "$DIR"/log/*.log "$DIR"/log/*.stdout "$DIR"/out/*; do
      [ -f "$f" ] || continue
      echo "---- $f (last 30 lines)" >&2
      tail -n 30 "$f" >&2
    done
  fi
  if [ -n "${GRANFLUX_SLURM_KEEP:-}" ]; then say "kept $DIR"; else rm -rf "$DIR"; fi
  say "stopped ${#PIDS[@]} processes this script started; exit $rc"
  exit "$rc"
}
trap cleanup EXIT
trap 'exit 130' INT TERM

port_free() { ! (exec 3<>"/dev/tcp/127.0.0.1/$1") 2>/dev/null; }
for _ in $(seq 50); do
  CTLD_PORT=$((20000 + RANDOM % 20000))
  SLURMD_PORT=$((CTLD_PORT + 1))
  port_free "$CTLD_PORT" && port_free "$SLURMD_PORT" && break
done

# munged with its own key and socket.
mungekey --create --keyfile="$DIR/munge/munge.key" >/dev/null
chmod 600 "$DIR/munge/munge.key"
start munged "$DIR/log/munged.log" munged --foreground --socket="$DIR/munge/munge.socket" \
  --key-file="$DIR/munge/munge.key" --pid-file="$DIR/munge/munged.pid" \
  --log-file="$DIR/log/munged.file.log" --seed-file="$DIR/munge/munged.seed"
for _ in $(seq 100); do [ -S "$DIR/munge/munge.socket" ] && break; sleep 0.1; done
munge -S "$DIR/munge/munge.socket" -n | unmunge -S "$DIR/munge/munge.socket" >/dev/null ||
  fail "munged does not answer on $DIR/munge/munge.socket"

# slurm.conf: the node line is this machine's real hardware (slurmd -C).
NODE_LINE=$(slurmd -C | head -n 1)
NODE=$(sed -n 's/^NodeName=\([^ ]*\).*/\1/p' <<<"$NODE_LINE")
[ -n "$NODE" ] || fail "slurmd -C printed no node line: $NODE_LINE"
mkdir -p "$DIR/spool/slurmd-$NODE"
sed -e "s|@DIR@|$DIR|g" -e "s|@NODE@|$NODE|g" -e "s|@CTLD_PORT@|$CTLD_PORT|g" \
  -e "s|@SLURMD_PORT@|$SLURMD_PORT|g" -e "s|@NODE_LINE@|$NODE_LINE|" \
  "$HERE/test-cluster.conf.in" >"$DIR/slurm.conf"
export SLURM_CONF=$DIR/slurm.conf
say "slurm.conf: $NODE_LINE, ports $CTLD_PORT/$SLURMD_PORT, state in $DIR"

start slurmctld "$DIR/log/slurmctld.stdout" slurmctld -D -i -f "$SLURM_CONF"
CTLD_PID=${PIDS[-1]}
start slurmd "$DIR/log/slurmd.stdout" slurmd -D -N "$NODE" -f "$SLURM_CONF"
for _ in $(seq 300); do
  state=$(sinfo -h -n "$NODE" -o %T 2>/dev/null || true)
  [ "$state" = idle ] && break
  kill -0 "$CTLD_PID" 2>/dev/null || fail "slurmctld exited"
  sleep 0.2
done
[ "$state" = idle ] || fail "node $NODE is not idle after 60 s (sinfo: ${state:-no answer})"
say "node $NODE idle"

export GRANFLUX_BIN=$BIN   # the batch scripts run this binary (sbatch --export=ALL)
cd "$DIR"

# The coordinator as a Slurm job on one of the node's CPUs: it creates the
# token (0600), binds 0.0.0.0 on a free port (GRANFLUX_PORT=0) and writes
# http://NODE:PORT to the address file.
COORD_JOB=$(sbatch --parsable --cpus-per-task=1 --output="$DIR/out/coordinator-%j.out" \
  --export=ALL,GRANFLUX_DATA="$DIR/data",GRANFLUX_ADDRESS_FILE="$DIR/address",GRANFLUX_PORT=0 \
  "$HERE/coordinator.sbatch") || fail "sbatch coordinator.sbatch failed"
for _ in $(seq 600); do [ -s "$DIR/address" ] && break; sleep 0.1; done
URL=$(cat "$DIR/address" 2>/dev/null) || fail "coordinator job $COORD_JOB wrote no address file in 60 s"
[[ "$URL" =~ ^http://[^:/]+:[1-9][0-9]*$ ]] || fail "address file holds '$URL', expected http://NODE:PORT"
[ "$(stat -c %a "$DIR/data/token")" = 600 ] || fail "the coordinator job's token file is not mode 0600"
CONN=(--coordinator "$URL" --token-file "$DIR/data/token")
"$BIN" status "${CONN[@]}" >/dev/null || fail "the coordinator job at $URL does not answer"
! "$BIN" status --coordinator "$URL" >/dev/null 2>&1 || fail "the coordinator job answers without the token"
say "coordinator: Slurm job $COORD_JOB at $URL (token required)"

# A small MD sweep: 6 jobs of a fraction of a second each.
cat >"$DIR/sweep.toml" <<'EOF'
name = "slurm-e2e"
tau = 100.0
sample_interval = 0.05
seeds = 3
seed = 8
relax = 10.0

[[scan]]
engine = "md"
alpha = [0.9]
n = [200, 300]
EOF
ID=$("$BIN" submit "$DIR/sweep.toml" "${CONN[@]}") || fail "granflux submit failed"
say "sweep $ID submitted"

ALLOC=("$BIN" alloc slurm "${CONN[@]}" --script "$HERE/workers.sbatch" --cpus-per-worker 1
  --sbatch-arg="--output=$DIR/out/worker-%A_%a.out" --sbatch-arg=--time=10)

# 1. Repeated sbatch failures (a partition that does not exist): the
# allocator backs off, gives up with exit 1 and names sbatch and its error.
set +e
"${ALLOC[@]}" --sbatch-arg=--partition=nosuch --max-failures 3 --poll 0.2 >"$DIR/log/alloc-fail.log" 2>&1
rc=$?
set -e
[ "$rc" = 1 ] || fail "alloc with a bad partition exited $rc, expected 1"
grep -q "giving up after 3 consecutive failure" "$DIR/log/alloc-fail.log" &&
  grep -q "sbatch --parsable" "$DIR/log/alloc-fail.log" &&
  grep -qi "invalid partition" "$DIR/log/alloc-fail.log" ||
  fail "alloc's failure message lacks the sbatch command or its stderr"
[ "$(grep -c 'retrying in' "$DIR/log/alloc-fail.log")" = 2 ] || fail "alloc did not back off twice before giving up"
[ "$(squeue -h -o %A)" = "$COORD_JOB" ] || fail "a failed submission left a job in Slurm"
say "alloc gave up cleanly after 3 failed sbatch calls: $(tail -n 1 "$DIR/log/alloc-fail.log")"

# 2. The real allocator: at most 1 worker (the coordinator holds one of the
# node's CPUs), workers exit after 5 s idle, the allocator 6 s after the
# queue empties.
start alloc "$DIR/log/alloc.log" "${ALLOC[@]}" --max-workers 1 --array-size 2 --idle-timeout 5 \
  --poll 1 --exit-after-idle 6
ALLOC_PID=${PIDS[-1]}
timeout 180 "$BIN" watch "$ID" "${CONN[@]}" >/dev/null 2>"$DIR/log/watch.log" ||
  fail "sweep $ID did not finish within 180 s: $(tail -n 1 "$DIR/log/watch.log")"
STATUS=$("$BIN" status "$ID" "${CONN[@]}" --json)
num() { sed -n "s/.*\"$1\":\([0-9]*\).*/\1/p" <<<"$STATUS"; }
TOTAL=$(num jobs_total)
[ "$TOTAL" = 6 ] && [ "$(num jobs_done)" = 6 ] || fail "sweep $ID: $STATUS"
"$BIN" pull "$ID" "${CONN[@]}" --table runs --out "$DIR/runs.parquet" 2>/dev/null || fail "pull runs failed"
[ -s "$DIR/runs.parquet" ] || fail "empty runs table"
say "sweep $ID done: $TOTAL/$TOTAL jobs, runs table $(stat -c %s "$DIR/runs.parquet") bytes"

# The allocator exits by itself once the queue has been empty for 6 s, and
# the workers exit after their idle timeout: the Slurm queue drains.
for _ in $(seq 600); do kill -0 "$ALLOC_PID" 2>/dev/null || break; sleep 0.1; done
kill -0 "$ALLOC_PID" 2>/dev/null && fail "alloc still running 60 s after the sweep ended"
wait "$ALLOC_PID" || fail "alloc exited with status $?"
workers_left() { squeue -h -r -n granflux-workers -o %i; }
for _ in $(seq 600); do [ -z "$(workers_left)" ] && break; sleep 0.1; done
[ -z "$(workers_left)" ] || fail "worker tasks still in Slurm 60 s after the sweep: $(workers_left)"

# Evidence that the jobs ran in Slurm array tasks started by the allocator.
mapfile -t ARRAYS < <(sed -n 's/.*submitted array job \([0-9]*\) .*/\1/p' "$DIR/log/alloc.log")
[ "${#ARRAYS[@]}" -ge 1 ] || fail "alloc logged no submission"
grep -q "at the maximum (1 of our tasks alive)" "$DIR/log/alloc.log" || fail "alloc did not hold at its maximum of 1"
TASKS=0
DONE=0
for a in "${ARRAYS[@]}"; do
  for f in "$DIR/out/worker-${a}"_*.out; do
    [ -f "$f" ] || fail "no Slurm output for array job $a"
    grep -q "^granflux worker: slurm job ${a}_[0-9]* on " "$f" || fail "$f: not a worker array task"
    n=$(sed -n 's/^worker done: \([0-9]*\) jobs completed.*/\1/p' "$f")
    [ -n "$n" ] || fail "$f: the worker did not exit on its idle timeout"
    TASKS=$((TASKS + 1))
    DONE=$((DONE + n))
  done
done
[ "$DONE" = "$TOTAL" ] || fail "the array tasks completed $DONE jobs, the sweep has $TOTAL"
for a in "${ARRAYS[@]}"; do
  grep "ArrayJobId=$a " "$DIR/log/jobcomp.txt" | grep -q "Name=granflux-workers JobState=COMPLETED" ||
    fail "Slurm's job completion log has no completed granflux-workers task of array $a"
done
[ "$(grep -c 'Name=granflux-workers JobState=COMPLETED' "$DIR/log/jobcomp.txt")" = "$TASKS" ] ||
  fail "Slurm recorded a different number of completed worker tasks than the $TASKS outputs"
say "all $TOTAL jobs ran in $TASKS Slurm array tasks of ${#ARRAYS[@]} array job(s) (${ARRAYS[*]}), every task exited on its idle timeout"

# 3. By hand: a worker array that reads the coordinator's address file.
sed -e 's/^name = .*/name = "slurm-by-hand"/' -e 's/^seed = .*/seed = 9/' -e 's/^seeds = .*/seeds = 1/' \
  "$DIR/sweep.toml" >"$DIR/sweep2.toml"
ID2=$("$BIN" submit "$DIR/sweep2.toml" "${CONN[@]}") || fail "granflux submit (second sweep) failed"
HAND=$(sbatch --parsable --array=0-0 --cpus-per-task=1 --output="$DIR/out/hand-%A_%a.out" \
  --export=ALL,GRANFLUX_ADDRESS_FILE="$DIR/address",GRANFLUX_TOKEN_FILE="$DIR/data/token",GRANFLUX_IDLE=3 \
  "$HERE/workers.sbatch") || fail "sbatch workers.sbatch by hand failed"
timeout 120 "$BIN" watch "$ID2" "${CONN[@]}" >/dev/null 2>"$DIR/log/watch2.log" ||
  fail "sweep $ID2 did not finish on the hand-submitted array $HAND: $(tail -n 1 "$DIR/log/watch2.log")"
for _ in $(seq 600); do [ -z "$(workers_left)" ] && break; sleep 0.1; done
[ -z "$(workers_left)" ] || fail "hand-submitted worker $HAND still in Slurm 60 s after its sweep"
grep -q "^granflux worker: slurm job ${HAND}_0 on .* coordinator $URL\$" "$DIR/out/hand-${HAND}_0.out" &&
  grep -q "^worker done: 2 jobs completed" "$DIR/out/hand-${HAND}_0.out" ||
  fail "the hand-submitted array task did not run sweep $ID2's 2 jobs through the address file"
say "sweep $ID2 (2 jobs) done by hand-submitted array task ${HAND}_0, which read $URL from the address file"

# The coordinator job ends with scancel (SIGTERM); its state stays in the data directory.
scancel "$COORD_JOB"
for _ in $(seq 300); do [ -z "$(squeue -h -o %A)" ] && break; sleep 0.1; done
[ -z "$(squeue -h -o %A)" ] || fail "coordinator job $COORD_JOB still in Slurm 30 s after scancel"
grep -q "^granflux coordinator: slurm job $COORD_JOB at $URL\$" "$DIR/out/coordinator-$COORD_JOB.out" ||
  fail "the coordinator job's output does not name its address"

if [ -n "${GRANFLUX_SLURM_RESULTS:-}" ]; then
  mkdir -p "$GRANFLUX_SLURM_RESULTS"
  cp "$DIR/runs.parquet" "$DIR/log/alloc.log" "$DIR/log/alloc-fail.log" "$DIR/log/jobcomp.txt" "$DIR"/out/*.out \
    "$GRANFLUX_SLURM_RESULTS/"
  echo "$STATUS" >"$GRANFLUX_SLURM_RESULTS/status.json"
fi
echo "test-cluster: OK: coordinator as Slurm job $COORD_JOB; sweep $ID ($TOTAL jobs) on $TASKS array tasks from alloc; sweep $ID2 on hand-submitted array $HAND; $((SECONDS - T0)) s"
