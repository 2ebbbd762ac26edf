#!/bin/bash
# Interleaved comparison of rate-printing binaries (BENCHMARKS.md):
#   examples/md_cmp.sh ROUNDS ARGS... -- BIN1 BIN2 ...
# runs every binary once per round with ARGS (A, B, A, B, ...), prints each
# one's median rate, its ratio to the first binary, the median of the
# per-round ratios (robust to the machine's drift) and the checksum of its
# samples. The rate is read from `coll/s=` (md_rate: collisions per CPU
# second) or, with RATE_KEY=rate, from `rate=` (dsmc_run: particle-steps per
# CPU second). Results go to ${CMP_OUT:-/tmp/cmp.out}.
rounds=$1; shift
key=${RATE_KEY:-coll/s}
out=${CMP_OUT:-/tmp/cmp.out}
args=(); while [ "$1" != "--" ]; do args+=("$1"); shift; done; shift
bins=("$@")
: > "$out"
for r in $(seq $rounds); do for b in "${bins[@]}"; do
  o=$($b "${args[@]}")
  echo "$b $(echo "$o" | grep -o " $key=[0-9.e+]*" | cut -d= -f2) $(echo "$o" | grep -o 'checksum=[0-9a-f]*')" >> "$out"
done; done
python3 - "$out" <<'P'
import collections,statistics,sys
d=collections.defaultdict(list); cs={}
for l in open(sys.argv[1]):
    b,v,c=l.split(); d[b].append(float(v)); cs[b]=c
base=None
names=list(d)
for b,v in d.items():
    m=statistics.median(v)
    if base is None: base=m
    pr=[x/y for x,y in zip(v,d[names[0]])]
    print(f"{b}: median {m:.3e} (n={len(v)}) ratio {m/base:.3f} paired-ratio median {statistics.median(pr):.3f} faster in {sum(r>1 for r in pr)}/{len(pr)} max {max(v):.3e} {cs[b]}")
P
