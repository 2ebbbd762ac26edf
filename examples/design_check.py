#!/usr/bin/env python3
"""Issue 14, item 3: the c_inf design's closed form against measured groups.

    python3 examples/design_check.py --db DATA/granflux.sqlite --sweep ID [--route raw] [--rate 1.75e-6]
    python3 examples/design_check.py --json final.json ...   # last line of `granflux run --json`

For every group (engine, alpha) of the sweep and the chosen route:
  - per size: runs, the per-run standard deviation s_i of the linearised
    c_inf (z_i = (nu~'_i - c_inf nu~_i) / nu~_inf, delta method; module docs
    of coordinator/src/target.rs), the CPU per run c_i (RATE x N x (tau +
    relax / sqrt(2 pi)), RATE in CPU-s per particle-t*: MD 1.75e-6 at
    n sigma^2 = 0.01, BENCHMARKS.md) and the CPU per unit of information
    s_i^2 c_i;
  - for every pair of sizes, the closed-form least CPU to +-GOAL,
    B = (x_j s_i sqrt(c_i) + x_i s_j sqrt(c_j))^2 / ((x_i - x_j)^2 GOAL^2),
    and the pair's CPU shares x_j s_i sqrt(c_i) : x_i s_j sqrt(c_j);
  - the full extrapolation's c_inf error at the measured runs, and the
    same with the runs of the best pair's closed form scaled to its B
    (other sizes at their measured runs), as the check that the
    linearisation holds: it should come out at GOAL.
No numpy: the line fit is examples/answer_cost.py's (the crate's WLS).
"""
import argparse
import json
import math
import sqlite3
import sys

sys.path.insert(0, __import__("os").path.dirname(__file__))
from answer_cost import ROUTES, c_inf  # noqa: E402


def load(args):
    if args.json:
        pts = json.load(open(args.json))["points"]
        return [dict(p, tau=p["tau"], relax=p["relax"]) for p in pts]
    con = sqlite3.connect(args.db)
    out = []
    for spec, analysis in con.execute("SELECT spec, analysis FROM points WHERE sweep_id = ? ORDER BY id", (args.sweep,)):
        if analysis is None:
            continue
        s, a = json.loads(spec), json.loads(analysis)
        a = {k: v for k, v in a.items() if not isinstance(v, (list, dict))}
        a.update(engine=s["engine"], alpha=s["alpha"], n=s["n"], tau=s["tau"], relax=s["relax"], f=(s.get("dsmc") or {}).get("f", 1.0))
        out.append(a)
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--db")
    ap.add_argument("--sweep", type=int)
    ap.add_argument("--json")
    ap.add_argument("--route", default="weighted", choices=list(ROUTES))
    ap.add_argument("--rate", type=float, default=1.75e-6, help="CPU-s per particle-t* (x f for DSMC)")
    ap.add_argument("--goal", type=float, default=0.01)
    args = ap.parse_args()
    groups = {}
    for p in load(args):
        groups.setdefault((p["engine"], p["alpha"]), []).append(p)
    nu_k, nup_k, cov_k, _ = ROUTES[args.route]
    for key, pts in sorted(groups.items()):
        pts.sort(key=lambda p: p["n"])
        c, err, a, _ = c_inf(pts, args.route)
        print(f"### {key[0]} alpha = {key[1]}, route {args.route}: c_inf = {c:.4f} +- {err:.4f}\n")
        print("| N | runs | s_i (per run) | CPU per run (s) | s_i^2 c_i (CPU-s) | CPU spent (s) |")
        print("| --- | --- | --- | --- | --- | --- |")
        rows = []
        for p in pts:
            n_runs = p["n_runs"]
            var = (p[nup_k + "_err"] ** 2 - 2 * c * (p.get(cov_k) or 0.0) + c * c * p[nu_k + "_err"] ** 2) / (a * a)
            s = math.sqrt(max(var, 0.0) * n_runs)
            cost = args.rate * p["n"] * (p.get("f") or 1.0) * (p["tau"] + p["relax"] / math.sqrt(2 * math.pi))
            rows.append((p["n"], n_runs, s, cost))
            print(f"| {p['n']} | {n_runs} | {s:.4f} | {cost:.2f} | {s * s * cost:.3f} | {n_runs * cost:.0f} |")
        spent = sum(r[1] * r[3] for r in rows)
        print(f"\nCPU spent {spent:.0f} s; CPU to +-{args.goal} at the measured split, by 1/err^2: {spent * (err / args.goal) ** 2:.0f} s\n")
        print(f"| pair | closed-form CPU to +-{args.goal} (s) | CPU shares | runs at that CPU |")
        print("| --- | --- | --- | --- |")
        best = None
        for i in range(len(rows)):
            for j in range(i + 1, len(rows)):
                (ni, _, si, ci), (nj, _, sj, cj) = rows[i], rows[j]
                xi, xj = 1 / ni, 1 / nj
                ai, aj = xj * si * math.sqrt(ci), xi * sj * math.sqrt(cj)
                b = (ai + aj) ** 2 / ((xi - xj) ** 2 * args.goal**2)
                runs = (b * ai / (ai + aj) / ci, b * aj / (ai + aj) / cj)
                print(f"| {ni}, {nj} | {b:.0f} | {ai / (ai + aj):.2f} : {aj / (ai + aj):.2f} | {runs[0]:.0f}, {runs[1]:.0f} |")
                if best is None or b < best[0]:
                    best = (b, i, j, runs)
        b, i, j, runs = best
        # Check with the full extrapolation: the best pair at its closed-form
        # runs, the other sizes at their measured runs.
        scale = [1.0] * len(rows)
        scale[i] = rows[i][1] / runs[0]
        scale[j] = rows[j][1] / runs[1]
        _, e_check, _, _ = c_inf(pts, args.route, scale)
        extra = sum(r[1] * r[3] for k, r in enumerate(rows) if k not in (i, j))
        print(
            f"\nBest pair {rows[i][0]}, {rows[j][0]}: {b:.0f} CPU-s ({b / 60:.1f} CPU-min); full extrapolation at those runs "
            f"(other sizes kept, {extra:.0f} CPU-s): err {e_check:.4f}\n"
        )


if __name__ == "__main__":
    main()
