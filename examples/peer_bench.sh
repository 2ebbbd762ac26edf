#!/bin/bash
# Side-by-side CPU-time comparison of granflux with a peer code (issue 15;
# BENCHMARKS.md, "Engines side by side with the public codes", says how each peer was
# built and configured):
#
#   examples/peer_bench.sh ROUNDS WORK_KEY "GRANFLUX_COMMAND" "PEER_COMMAND"
#
# Runs the two commands alternately (A, B, A, B, ...) ROUNDS times, each
# under /usr/bin/time, and reads from each run's standard output the amount
# of work done, `WORK_KEY=<number>` (collisions for MD, particle-steps for
# DSMC), and its CPU time (user + sys of the whole process, setup and
# relaxation included on both sides). Prints each command's median work per
# CPU second and the median of the per-round ratios granflux / peer.
#
# granflux's engine examples print the keys: `md_rate` prints
# `total_collisions=`, `dsmc_run` prints `total_particle_steps=`. A peer
# that prints its counts differently is run through a small wrapper that
# prints the key (examples in docs/benchmarks-log.md). Example:
#
#   examples/peer_bench.sh 7 total_collisions \
#     "target/release/examples/md_rate 1000 0.8 1 300" \
#     "$PEERS/edmd2d-wrapper.sh 1000 300"   # PEERS: where the peer codes were built
set -euo pipefail
if [ $# -ne 4 ]; then
  sed -n '2,22p' "$0" >&2
  exit 2
fi
rounds=$1; key=$2; cmd_a=$3; cmd_b=$4
out=${PEER_OUT:-/tmp/peer_bench.out}
: > "$out"
run() { # label command
  local t o
  t=$(mktemp)
  o=$(/usr/bin/time -f '%U %S' -o "$t" bash -c "$2")
  local work
  work=$(echo "$o" | grep -o "$key=[0-9.e+]*" | tail -1 | cut -d= -f2)
  if [ -z "$work" ]; then echo "no $key= in the output of: $2" >&2; exit 1; fi
  echo "$1 $work $(tail -1 "$t")" >> "$out"
  rm -f "$t"
}
for r in $(seq "$rounds"); do
  run granflux "$cmd_a"
  run peer "$cmd_b"
done
python3 - "$out" <<'P'
import statistics, sys
rates = {"granflux": [], "peer": []}
for line in open(sys.argv[1]):
    label, work, user, sys_ = line.split()
    rates[label].append(float(work) / (float(user) + float(sys_)))
a, b = rates["granflux"], rates["peer"]
pr = [x / y for x, y in zip(a, b)]
print(f"granflux: median {statistics.median(a):.3e} per CPU second (n={len(a)})")
print(f"peer:     median {statistics.median(b):.3e} per CPU second (n={len(b)})")
print(f"granflux / peer: paired-ratio median {statistics.median(pr):.3f} (min {min(pr):.3f}, max {max(pr):.3f}, {len(pr)} rounds)")
P
