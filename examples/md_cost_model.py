#!/usr/bin/env python3
"""The MD event loop's cost model against measured counts (BENCHMARKS.md, "MD cost model").

    MD_COST_BIN=target/release/examples/md_cost python3 examples/md_cost_model.py counts OUT.jsonl
    MD_COST_BIN=... python3 examples/md_cost_model.py callgrind OUT.jsonl     # instructions too (slow)
    MD_COST_BIN=... python3 examples/md_cost_model.py rescan OUT.jsonl        # both collision rescans, callgrind
    python3 examples/md_cost_model.py table OUT.jsonl [more.jsonl ...]        # model vs counts, fit, optimum
    RESCAN=shared python3 examples/md_cost_model.py table OUT.jsonl           # the same for one collision rescan
    python3 examples/md_cost_model.py compare OUT.jsonl                       # Ir per collision, separate vs shared

`counts` runs md_cost over the grid of N, density and cell occupancy below;
`callgrind` runs the N = 1000 and N = 1e4 points under
`valgrind --tool=callgrind`, counting only the measured phase (`measure` in
md_cost); `table` prints the markdown tables and the least-squares fit
Ir / collision = c0 + c_x crossings + c_p predictions.

Kinetic theory (hard disks, d = 2, Maxwellian, Enskog chi at contact):
    collision rate per disk  w = 2 n sigma chi sqrt(pi T / m)
    crossing rate per disk   2 <|v_x|> / l,  <|v_x|> = sqrt(2 T / (pi m))
so crossings per collision (two disks each) X = 2 sqrt(2) / (pi chi n l);
predictions per collision P = 3 q X (newly adjacent 3 cells per crossing)
    + 2 (1 + 9 q) (both disks rescan 3 x 3; the partner is always there)
    + 9 q S (a stale event rescans 3 x 3) + 9 q / (collisions per disk per rebase),
with q = n l^2 the mean occupancy of a cell.
"""
import json
import math
import os
import re
import subprocess
import sys

DENSITIES = [0.005, 0.01, 0.02, 0.05]
OCCUPANCIES = [0.25, 0.5, 1.0, 2.0, 4.0]
# (N, measured t*): 2.6e4, 6.9e4 and 6.9e5 collisions at n sigma^2 = 0.01, each window holding whole rebases.
SIZES = [(1000, 20.5), (10000, 5.5), (100000, 5.5)]
REBASE_INTERVAL = 5.0


def chi(n):
    phi = math.pi * n / 4
    return (1 - 7 * phi / 16) / (1 - phi) ** 2


def model(n, l, stale, t_g):
    q = n * l * l
    c = chi(n)
    x = 2 * math.sqrt(2) / (math.pi * c * n * l)
    coll_per_disk_per_rebase = c * math.sqrt(2 * math.pi * t_g) * REBASE_INTERVAL / 2
    p = 3 * q * x + 2 * (1 + 9 * q) + 9 * q * stale + 9 * q / coll_per_disk_per_rebase
    return x, p


def run(n, density, occ, tau, callgrind=False, rescan="separate"):
    exe = os.environ.get("MD_COST_BIN", "target/release/examples/md_cost")
    cmd = [exe, str(n), str(density), str(occ), str(tau), "0.8", rescan]
    rec = {}
    if callgrind:
        out = "/dev/null"
        cmd = [
            "valgrind", "--tool=callgrind", f"--callgrind-out-file={out}", "--collect-atstart=no",
            "--toggle-collect=*md_cost*measure*",
        ] + cmd
    p = subprocess.run(cmd, capture_output=True, text=True, check=True)
    line = [x for x in p.stdout.splitlines() if x.startswith("rescan=")][0]
    for kv in line.split():
        k, v = kv.split("=")
        rec[k] = v if k == "rescan" else float(v)
    if callgrind:
        m = re.search(r"Collected : (\d+)", p.stderr)
        rec["ir"] = float(m.group(1))
    return rec


def main():
    mode, out = sys.argv[1], sys.argv[2]
    if mode == "rescan":
        with open(out, "a") as f:
            for n, tau in SIZES[:2]:
                for density in DENSITIES:
                    for occ in (0.5, 1.0, 2.0):
                        for rescan in ("separate", "shared"):
                            rec = run(n, density, occ, tau, True, rescan)
                            f.write(json.dumps(rec) + "\n")
                            f.flush()
        return
    if mode == "compare":
        # Instructions per collision, separate against shared, per point.
        rows = [json.loads(x) for x in open(out) if x.strip()]
        key = lambda r: (r["n"], r["density"], r["occ"])
        by = {}
        for r in rows:
            by.setdefault(key(r), {})[r["rescan"]] = r
        print("| N | n sigma^2 | occupancy | Ir / collision, separate | shared | shared / separate | same counts |")
        print("| --- | --- | --- | --- | --- | --- | --- |")
        for k in sorted(by):
            a, b = by[k].get("separate"), by[k].get("shared")
            if not (a and b):
                continue
            ia, ib = a["ir"] / a["collisions"], b["ir"] / b["collisions"]
            same = all(a[f] == b[f] for f in ("collisions", "cross/coll", "stale/coll", "pred/coll"))
            print(f"| {int(k[0])} | {k[1]} | {k[2]} | {ia:.0f} | {ib:.0f} | {ib / ia:.3f} | {'yes' if same else 'no'} |")
        return
    if mode in ("counts", "callgrind"):
        cg = mode == "callgrind"
        with open(out, "a") as f:
            for n, tau in SIZES:
                if cg and n > 10000:
                    continue
                for density in DENSITIES:
                    for occ in OCCUPANCIES:
                        if n == 100000 and density != 0.01:
                            continue
                        if cg and n == 10000 and occ not in (0.5, 1.0, 2.0):
                            continue
                        rec = run(n, density, occ, tau, cg)
                        f.write(json.dumps(rec) + "\n")
                        f.flush()
                        print(rec, flush=True)
        return
    # One row per (N, density, occupancy): a record with instructions wins.
    merged = {}
    for path in sys.argv[2:]:
        for x in open(path):
            if x.strip():
                r = json.loads(x)
                if os.environ.get("RESCAN", r.get("rescan", "separate")) != r.get("rescan", "separate"):
                    continue
                k = (r["n"], r["density"], r["occ"])
                if k not in merged or "ir" in r:
                    merged[k] = r
    rows = list(merged.values())
    print("| N | n sigma^2 | occupancy (target / actual) | cells per side | cell side l / sigma | crossings / coll (model / counted) | stale / coll | predictions / coll (model / counted) | queue sets / coll | Ir / coll | Ir / event |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    fit = []
    for r in sorted(rows, key=lambda r: (r["n"], r["density"], r["occ"])):
        x, p = model(r["density"], r["cell_side"], r["stale/coll"], r["T"])
        ir = r.get("ir")
        events = 1 + r["cross/coll"] + r["stale/coll"]
        irs = f"{ir / r['collisions']:.0f} | {ir / r['collisions'] / events:.0f}" if ir else "- | -"
        print(
            f"| {int(r['n'])} | {r['density']} | {r['occ']} / {r['occ_actual']:.2f} | {int(r['cells'])} | {r['cell_side']:.2f} "
            f"| {x:.2f} / {r['cross/coll']:.2f} | {r['stale/coll']:.3f} | {p:.1f} / {r['pred/coll']:.1f} | {r['qset/coll']:.1f} | {irs} |"
        )
        if ir:
            fit.append((r["cross/coll"], r["pred/coll"], ir / r["collisions"], r))
    if len(fit) >= 3:
        # Least squares Ir = c0 + cx X + cp P (normal equations, 3 x 3).
        a = [[0.0] * 3 for _ in range(3)]
        b = [0.0] * 3
        for x, p, y, _ in fit:
            v = [1.0, x, p]
            for i in range(3):
                b[i] += v[i] * y
                for j in range(3):
                    a[i][j] += v[i] * v[j]
        c = solve(a, b)
        print(f"\nfit: Ir/coll = {c[0]:.0f} + {c[1]:.1f} X + {c[2]:.2f} P over {len(fit)} points")
        worst = max(abs(c[0] + c[1] * x + c[2] * p - y) / y for x, p, y, _ in fit)
        print(f"largest relative residual {worst:.3f}")
        for density in DENSITIES:
            sub = [r for _, _, _, r in fit if r["density"] == density and r["n"] == 1000]
            if len(sub) < 2:
                continue
            # Stale events against occupancy: a power law through the counted points.
            lq = [math.log(r["occ_actual"]) for r in sub]
            ls = [math.log(r["stale/coll"]) for r in sub]
            mq, ms = sum(lq) / len(lq), sum(ls) / len(ls)
            beta = sum((u - mq) * (v - ms) for u, v in zip(lq, ls)) / sum((u - mq) ** 2 for u in lq)
            s0 = math.exp(ms - beta * mq)
            t_g = sub[0]["T"]

            def cost(q):
                l = math.sqrt(q / density)
                x, p = model(density, l, s0 * q**beta, t_g)
                return c[0] + c[1] * x + c[2] * p

            qs = [0.1 * 1.02**k for k in range(300)]
            qbest = min(qs, key=cost)
            print(
                f"n = {density}: stale ~ {s0:.3f} q^{beta:.2f}; model optimum q = {qbest:.2f} "
                f"(l = {math.sqrt(qbest / density):.1f} sigma), Ir/coll {cost(qbest):.0f} vs {cost(1.0):.0f} at q = 1 "
                f"({cost(1.0) / cost(qbest):.3f}x)"
            )


def solve(a, b):
    n = len(b)
    m = [row[:] + [b[i]] for i, row in enumerate(a)]
    for i in range(n):
        piv = max(range(i, n), key=lambda r: abs(m[r][i]))
        m[i], m[piv] = m[piv], m[i]
        for r in range(n):
            if r != i:
                f = m[r][i] / m[i][i]
                for k in range(i, n + 1):
                    m[r][k] -= f * m[i][k]
    return [m[i][n] / m[i][i] for i in range(n)]


if __name__ == "__main__":
    main()
