#!/usr/bin/env python3
"""Designs of the limit k -> 0 from one sweep's run files (REPRODUCTION.md).

    granflux pull SWEEP --data DATA --table runs --out runs.csv
    python3 examples/klimit_designs.py runs.csv --data DATA --out OUT

For every alpha of the sweep: the shells equivalence (shell s of N against
shell 1 of N / s), three designs on disjoint thirds of the seeds, the whole
ensemble, and the total error against the number of runs (CPU). Each point
is `granflux analyze --shell S --json` over the chosen runs; each limit is
`granflux klimit --json`. Plain python (csv, json, subprocess).
"""
import argparse
import csv
import json
import math
import os
import pathlib
import subprocess
import sys

BIN = os.environ.get("GRANFLUX_BIN", "granflux")


def analyze(files, shell, cache):
    key = (tuple(files), shell)
    if key not in cache:
        out = subprocess.run([BIN, "analyze", *files, "--shell", str(shell), "--json"], capture_output=True, text=True)
        if out.returncode != 0:
            cache[key] = None
            print(f"analyze shell {shell} of {len(files)} runs: {out.stderr.strip()[:200]}", file=sys.stderr)
        else:
            cache[key] = json.loads(out.stdout.strip().splitlines()[-1])
    return cache[key]


def klimit(points, k2_max, tmp):
    path = tmp / "points.json"
    path.write_text("\n".join(json.dumps(p) for p in points) + "\n")
    out = subprocess.run([BIN, "klimit", str(path), "--k2-max", str(k2_max), "--json"], capture_output=True, text=True)
    if out.returncode != 0:
        return {"error": out.stderr.strip()}
    return json.loads(out.stdout)["series"][0]


def fmt(l):
    if "value" not in l:
        return "-"
    return f"{l['value']:.4f} +- {l['total_err']:.4f} ({l['stat_err']:.4f} stat, {l['model_err']:.4f} model; {l['chosen']})"


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("runs")
    ap.add_argument("--data", required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--k2-max", type=float, default=12.0)
    ap.add_argument("--shells", default="1,2,4,5,8")
    a = ap.parse_args()
    out = pathlib.Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    rows = [r for r in csv.DictReader(open(a.runs)) if r["state"] == "done" and r["run_path"]]
    shells = [int(s) for s in a.shells.split(",")]
    cache = {}
    report = {}
    for alpha in sorted({r["alpha"] for r in rows}):
        runs = {}
        for r in rows:
            if r["alpha"] == alpha:
                runs.setdefault(int(r["n"]), []).append((int(r["replica"]), os.path.join(a.data, r["run_path"])))
        for n in runs:
            runs[n].sort()
        sizes = sorted(runs)
        reps = min(len(v) for v in runs.values())
        files = lambda n, lo, hi: [f for (i, f) in runs[n] if lo <= i < hi]
        res = {"sizes": sizes, "replicas": reps}
        # Equivalence: shell s of N against shell 1 of N / s, every run.
        eq = []
        for n in sizes:
            for s in shells[1:]:
                if n % s == 0 and n // s in runs:
                    big, small = analyze(files(n, 0, reps), s, cache), analyze(files(n // s, 0, reps), 1, cache)
                    if big is None or small is None:
                        continue
                    row = {"n": n, "shell": s, "n_equivalent": n // s}
                    for q, e in [("c", "c_err"), ("nu_tilde", "nu_tilde_err"), ("nu_tilde_prime", "nu_tilde_prime_err")]:
                        d = big[q] - small[q]
                        se = math.hypot(big[e], small[e])
                        row[q] = {"shell": [big[q], big[e]], "first": [small[q], small[e]], "diff_sigma": d / se}
                    eq.append(row)
        res["equivalence"] = eq

        def design(ns, sh, lo, hi):
            pts = [p for n in ns for s in sh if (p := analyze(files(n, lo, hi), s, cache)) is not None]
            return klimit(pts, a.k2_max, out)

        third = reps // 3
        res["designs"] = {
            "A: N<=2000 shell 1": design([n for n in sizes if n <= 2000], [1], 0, third),
            "B: N>=1000 shell 1": design([n for n in sizes if n >= 1000], [1], third, 2 * third),
            "C: N>=2000 shells": design([n for n in sizes if n >= 2000], shells, 2 * third, 3 * third),
        }
        res["all"] = {
            "every size and shell": design(sizes, shells, 0, reps),
            "every size, shell 1": design(sizes, [1], 0, reps),
            "every size and shell, N<3000": design([n for n in sizes if n < 3000], shells, 0, reps),
        }
        # Total error against runs (all sizes and shells; runs = replicas x sizes).
        curve = []
        for r in sorted({max(4, reps // 8), reps // 4, reps // 2, reps}):
            l = design(sizes, shells, 0, r)
            l1 = design(sizes, [1], 0, r)
            curve.append({"replicas": r, "shells": l.get("c_inf"), "shell1": l1.get("c_inf")})
        res["curve"] = curve
        # Information per CPU against the largest shell sampled (every size, every run).
        res["by_max_shell"] = {str(m): design(sizes, [s for s in shells if s <= m], 0, reps).get("c_inf") for m in shells}
        report[alpha] = res
        print(f"alpha = {alpha}: sizes {sizes}, {reps} replicas")
        for e in eq:
            print(f"  N = {e['n']} shell {e['shell']} vs N = {e['n_equivalent']} shell 1: "
                  + ", ".join(f"{q} {v['diff_sigma']:+.2f} sigma ({100*v['shell'][1]/abs(v['shell'][0]):.2f}%, {100*v['first'][1]/abs(v['first'][0]):.2f}%)" for q, v in e.items() if isinstance(v, dict)))
        for name, d in list(res["designs"].items()) + list(res["all"].items()):
            if "error" in d:
                print(f"  {name}: {d['error'][:150]}")
                continue
            print(f"  {name} ({len(d['points'])} points): c_inf {fmt(d['c_inf'])}; nu~_inf {fmt(d['nu_tilde_inf'])}")
        for c in curve:
            print(f"  {c['replicas']} replicas: shells {fmt(c['shells'] or {})}; shell 1 {fmt(c['shell1'] or {})}")
        for m, l in res["by_max_shell"].items():
            print(f"  shells <= {m}: c_inf {fmt(l or {})}")
    (out / "designs.json").write_text(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()
