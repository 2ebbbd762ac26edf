#!/usr/bin/env python3
"""Benchmark of precision targets (issue 9): the cost of reaching c_inf within
a relative error with a c_inf target, against the smallest uniform seed count
that reaches the same error on the same seeds.

    python3 examples/bench_targets.py [--bin target/release/granflux] [--rel 0.02]
        [--alphas 0.8,0.95] [--n 200,300,400] [--tau 200] [--seeds 1,2,3]

For each alpha and sweep seed:
  1. a sweep with target = { quantity = "c_inf", rel_error = REL } is run;
     its cost is sum over points of runs * N * tau (particle-t*: MD costs
     N/2 collisions per t*, so CPU is proportional to it at fixed density);
  2. uniform sweeps with the same sweep seed (hence the same job seeds, reused
     from the data directory, so the comparison is paired) and S seeds per
     point, S doubling from 4 and then bisected, give the smallest S whose
     c_inf error meets the same goal; its cost is len(N) * S * mean(N) * tau.
Prints one JSON line per (alpha, seed) and a summary with medians; the wall
time of each `granflux run` is also printed (the uniform ones mostly reuse).
"""
import argparse
import json
import pathlib
import statistics
import subprocess
import sys
import tempfile
import time


def run_sweep(binary, data, name, body):
    path = data.parent / f"{name}.toml"
    path.write_text(f'name = "{name}"\n' + body)
    t0 = time.monotonic()
    out = subprocess.run([binary, "run", str(path), "--workers", "2", "--data", str(data), "--json"],
                         capture_output=True, text=True)
    wall = time.monotonic() - t0
    if out.returncode != 0:
        sys.exit(f"{name}: {out.stderr.strip()}")
    lines = [json.loads(l) for l in out.stdout.splitlines() if l.strip()]
    status = [l for l in lines if "targets" in l][-1]
    return lines[0], status, lines[-1], wall


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--bin", default="target/release/granflux")
    ap.add_argument("--rel", type=float, default=0.02)
    ap.add_argument("--alphas", default="0.8,0.95")
    ap.add_argument("--n", default="200,300,400")
    ap.add_argument("--tau", type=float, default=200.0)
    ap.add_argument("--seeds", default="1,2,3")
    ap.add_argument("--max-runs", type=int, default=1024)
    a = ap.parse_args()
    ns = [int(x) for x in a.n.split(",")]
    tmp = pathlib.Path(tempfile.mkdtemp(prefix="gf-bench-targets-"))
    results = []
    for alpha in [float(x) for x in a.alphas.split(",")]:
        for seed in [int(x) for x in a.seeds.split(",")]:
            data = tmp / f"a{alpha}-s{seed}" / "data"
            data.parent.mkdir(parents=True)
            head = (f"tau = {a.tau}\nsample_interval = 0.05\nrelax = 20.0\nseed = {seed}\n"
                    f"[[scan]]\nengine = \"md\"\nalpha = [{alpha}]\nn = {ns}\n")
            _, st, last, wall_t = run_sweep(a.bin, data, "target",
                head + f"target = {{ quantity = \"c_inf\", rel_error = {a.rel}, min_runs = 4, max_runs = {a.max_runs} }}\n")
            runs = {p["n"]: p["n_runs"] for p in last["points"]}
            cost_t = sum(runs[n] * n * a.tau for n in ns)
            t = st["targets"][0]

            def uniform(s):
                _, _, last, wall = run_sweep(a.bin, data, f"uniform{s}", head + f"seeds = {s}\n")
                x = last["extrapolations"][0]
                return abs(x["c_inf_err"]) <= a.rel * abs(x["c_inf"]), x, wall

            s, walls = 4, []
            while True:
                ok, x, w = uniform(s)
                walls.append(w)
                if ok or s >= a.max_runs:
                    break
                s *= 2
            lo, hi = s // 2, s
            while ok and hi - lo > 1:
                mid = (lo + hi) // 2
                ok_mid, x_mid, w = uniform(mid)
                walls.append(w)
                if ok_mid:
                    hi, x = mid, x_mid
                else:
                    lo = mid
            cost_u = len(ns) * hi * (sum(ns) / len(ns)) * a.tau
            r = {
                "alpha": alpha, "seed": seed, "rel_goal": a.rel,
                "target_state": t["state"], "target_c_inf": t["value"], "target_err": t["error"],
                "target_runs": runs, "target_cost": cost_t, "target_wall_s": round(wall_t, 2),
                "uniform_seeds": hi, "uniform_c_inf": x["c_inf"], "uniform_err": x["c_inf_err"],
                "uniform_cost": cost_u, "cost_ratio_target_over_uniform": cost_t / cost_u,
            }
            print(json.dumps(r), flush=True)
            results.append(r)
    for alpha in sorted({r["alpha"] for r in results}):
        rs = [r["cost_ratio_target_over_uniform"] for r in results if r["alpha"] == alpha]
        print(json.dumps({"alpha": alpha, "median_cost_ratio": statistics.median(rs), "ratios": rs}))


if __name__ == "__main__":
    main()
