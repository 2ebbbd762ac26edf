#!/usr/bin/env python3
"""CPU seconds per t* of measurement for the settings of the run-time-against-
error study (BENCHMARKS.md): `granflux simulate --relax 0` at alpha = 0.8,
user + system time of the child process, median of REPEATS runs of TAU t*.
CPU time, not wall time, so that a loaded machine changes it little.

    python3 examples/cpu_rates.py [TAU] [REPEATS] [BINARY] > cpu_rates.json
"""
import json
import resource
import statistics
import subprocess
import sys

TAU = float(sys.argv[1]) if len(sys.argv) > 1 else 100.0
REPEATS = int(sys.argv[2]) if len(sys.argv) > 2 else 3
BIN = sys.argv[3] if len(sys.argv) > 3 else "granflux"
settings = [("md", 1000, {}), ("md", 3000, {})]
for sch in ["paper", "ntc"]:
    for (n, f, m, dt) in [(1000, 10, 20, 0.02), (1000, 10, 20, 0.01), (1000, 10, 20, 0.025),
                          (1000, 10, 10, 0.02), (1000, 3, 10, 0.02), (1000, 3, 20, 0.02),
                          (1000, 3, 10, 0.025), (1000, 3, 20, 0.025), (3000, 10, 35, 0.02)]:
        settings.append(("dsmc", n, dict(f=f, cells=m, dt=dt, collisions=sch)))
out = []
for eng, n, kw in settings:
    cmd = ["nice", "-n", "5", BIN, "simulate", "--engine", eng, "--alpha", "0.8", "--n", str(n),
           "--tau", str(TAU), "--relax", "0", "--json"]
    for k, v in kw.items():
        cmd += [f"--{k}", str(v)]
    cpus = []
    for rep in range(REPEATS):
        r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
        p = subprocess.run(cmd + ["--seed", str(7 + rep)], capture_output=True, text=True)
        r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
        if p.returncode != 0:
            sys.exit(f"{' '.join(cmd)}: {p.stderr.strip()}")
        cpus.append((r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime))
    cpu = statistics.median(cpus)
    row = dict(engine=eng, n=n, **kw, tau=TAU, repeats=REPEATS, cpu_s=cpus, cpu_per_tstar=cpu / TAU)
    print(json.dumps(row), file=sys.stderr, flush=True)
    out.append(row)
print(json.dumps(out, indent=1))
