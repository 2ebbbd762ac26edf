#!/usr/bin/env python3
"""Issue 14: mode pooling, estimators and design from stored runs.

    granflux run examples/estimators.toml --workers 2 --data DIR --json | tail -1 > both.json
    sed 's/^modes = "both"/modes = "x"/' examples/estimators.toml > single.toml
    granflux run single.toml --workers 2 --data DIR --json | tail -1 > single.json
    python3 examples/answer_cost.py both.json single.json --cpu CPU_SECONDS

`both.json` / `single.json`: the final line of `granflux run --json` (the
points and extrapolations tables) of the same runs analysed with both modes
and with the paper's single mode. CPU_SECONDS: user + system CPU of the run
that simulated them (the re-analysis is negligible; it is measured too).

Prints markdown:
  1. per point: pooled / single-mode error and the x-y correlation of the
     estimates (from the pooled analysis's mode comparison), for nu~ and
     each route's c;
  2. per group and route: c_inf +- err (both modes and x only), the elastic
     control, and CPU(+-0.01) = CPU x (err / 0.01)^2 (errors ~ 1/sqrt(runs):
     independent runs);
  3. the design: for each route, the split of CPU over the measured N that
     minimises the c_inf error (errors per run taken from the measurement,
     var ~ 1 / runs, cost of a run ~ N), and the CPU to +-0.01 with it.
No numpy: the weighted line fit is the crate's (analysis/src/extrapolate.rs).
"""
import argparse
import itertools
import json
import math

ROUTES = {
    "paper": ("nu_tilde_paper", "nu_tilde_prime_paper", "cov_nu_tilde_nu_tilde_prime_paper", "c_paper"),
    "raw": ("nu_tilde", "nu_tilde_prime_raw", "cov_nu_tilde_nu_tilde_prime_raw", "c_raw"),
    "weighted": ("nu_tilde_weighted", "nu_tilde_prime_weighted", "cov_nu_tilde_nu_tilde_prime_weighted", "c_weighted"),
    "integral": ("nu_tilde_integral", "nu_tilde_prime_integral", "cov_nu_tilde_nu_tilde_prime_integral", "c_integral"),
}


def line_fit(x, y, e):
    """Intercept, its error and coefficients u (intercept = sum u y)."""
    w = [1 / (ei * ei) for ei in e]
    s = sum(w)
    sx = sum(wi * xi for wi, xi in zip(w, x))
    sxx = sum(wi * xi * xi for wi, xi in zip(w, x))
    sy = sum(wi * yi for wi, yi in zip(w, y))
    sxy = sum(wi * xi * yi for wi, xi, yi in zip(w, x, y))
    d = s * sxx - sx * sx
    u = [wi * (sxx - sx * xi) / d for wi, xi in zip(w, x)]
    return (sxx * sy - sx * sxy) / d, math.sqrt(sxx / d), u


def c_inf(points, route, scale=None):
    """c_inf +- err of one group by one route; `scale[i]` multiplies point i's
    variances (a design with other run counts)."""
    nu_k, nup_k, cov_k, _ = ROUTES[route]
    scale = scale or [1.0] * len(points)
    x = [1 / p["n"] for p in points]
    a, ae, u = line_fit(x, [p[nu_k] for p in points], [p[nu_k + "_err"] * math.sqrt(s) for p, s in zip(points, scale)])
    b, be, v = line_fit(x, [p[nup_k] for p in points], [p[nup_k + "_err"] * math.sqrt(s) for p, s in zip(points, scale)])
    cov = sum(ui * vi * (p.get(cov_k) or 0.0) * s for ui, vi, p, s in zip(u, v, points, scale))
    r = b / a
    rel = (ae / a) ** 2 + (be / b) ** 2 - 2 * cov / (a * b)
    return r, abs(r) * math.sqrt(max(rel, 0.0)), a, ae


def groups(result):
    out = {}
    for p in result["points"]:
        out.setdefault((p["engine"], p["alpha"]), []).append(p)
    return {k: sorted(v, key=lambda p: p["n"]) for k, v in out.items()}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("both")
    ap.add_argument("single")
    ap.add_argument("--cpu", type=float, required=True, help="CPU seconds that simulated the runs")
    ap.add_argument("--goal", type=float, default=0.01)
    args = ap.parse_args()
    both = json.load(open(args.both))
    single = json.load(open(args.single))
    gb, gs = groups(both), groups(single)
    total_particle_runs = sum(p["n"] * p["n_runs"] for p in both["points"])

    print("### Pooled / single-mode error and mode correlation, per point\n")
    print("| alpha | N | runs | quantity | pooled | x only | ratio | x-y correlation |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    ratios = {}
    for key in sorted(gb):
        for p in gb[key]:
            for q, name in [("nu_tilde_paper", "nu~"), ("c_paper", "c paper"), ("c_raw", "c raw"), ("c_integral", "c integral")]:
                r = p[q + "_err"] / p[q + "_x_err"]
                ratios.setdefault(q, []).append(r)
                print(
                    f"| {key[1]} | {p['n']} | {p['n_runs']} | {name} | {p[q]:.4f} +- {p[q + '_err']:.4f} | "
                    f"{p[q + '_x']:.4f} +- {p[q + '_x_err']:.4f} | {r:.3f} | {p['mode_correlation_' + q]:+.3f} |"
                )
    print()
    for q, rs in ratios.items():
        m = sum(rs) / len(rs)
        rms = math.sqrt(sum(r * r for r in rs) / len(rs))
        print(f"- {q}: mean pooled / single error {m:.3f} (rms {rms:.3f}) over {len(rs)} points; 1/sqrt(2) = 0.707")
    print()

    print("### c_inf by route, same runs\n")
    print(f"CPU of the runs: {args.cpu:.0f} CPU-s; CPU(+-{args.goal}) = CPU_group x (err / {args.goal})^2, CPU_group the group's share (by N x runs).\n")
    print("| alpha | route | c_inf (both modes) | CPU to +-0.01 (both) | c_inf (x only) | CPU to +-0.01 (x) | nu~_inf (both) |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for key in sorted(gb):
        share = sum(p["n"] * p["n_runs"] for p in gb[key]) / total_particle_runs * args.cpu
        for route in ROUTES:
            cb, eb, nb, neb = c_inf(gb[key], route)
            cs, es, _, _ = c_inf(gs[key], route)
            print(
                f"| {key[1]} | {route} | {cb:.4f} +- {eb:.4f} | {share * (eb / args.goal) ** 2 / 60:.1f} min | "
                f"{cs:.4f} +- {es:.4f} | {share * (es / args.goal) ** 2 / 60:.1f} min | {nb:.4f} +- {neb:.4f} |"
            )
    print()

    print("### Design: CPU split over N minimising the c_inf error (both modes)\n")
    print("| alpha | route | measured split (CPU share per N) | optimal split | err at measured CPU, measured / optimal split | CPU to +-0.01, optimal |")
    print("| --- | --- | --- | --- | --- | --- |")
    for key in sorted(gb):
        pts = gb[key]
        cpu_g = sum(p["n"] * p["n_runs"] for p in pts) / total_particle_runs * args.cpu
        measured = [p["n"] * p["n_runs"] for p in pts]
        measured = [m / sum(measured) for m in measured]
        for route in ROUTES:
            _, e0, _, _ = c_inf(pts, route)
            best = None
            steps = 20
            for combo in itertools.product(range(steps + 1), repeat=len(pts)):
                if sum(combo) != steps or min(combo) == 0 and sum(1 for c in combo if c > 0) < 2:
                    continue
                frac = [c / steps for c in combo]
                if sum(1 for f in frac if f > 0) < 2:
                    continue
                # Variance of point i scales as (its measured CPU share / new share).
                scale = [m / f if f > 0 else 1e12 for m, f in zip(measured, frac)]
                _, e, _, _ = c_inf(pts, route, scale)
                if best is None or e < best[0]:
                    best = (e, frac)
            e_opt, frac = best
            split = lambda fs: ", ".join(f"{p['n']}: {f:.2f}" for p, f in zip(pts, fs))
            print(
                f"| {key[1]} | {route} | {split(measured)} | {split(frac)} | {e0:.4f} / {e_opt:.4f} | "
                f"{cpu_g * (e_opt / args.goal) ** 2 / 60:.1f} min |"
            )


if __name__ == "__main__":
    main()
