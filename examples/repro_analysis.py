#!/usr/bin/env python3
"""Tables and plots of docs/reproduction-log.md (sections 1-5) and of the "Run time against error"
section of docs/benchmarks-log.md (summary in BENCHMARKS.md), from one sweep
of examples/paper-2h.toml.

    granflux coordinator --listen 127.0.0.1:7071 --data DATA &
    for t in points runs extrapolations correlations; do
        granflux pull SWEEP --coordinator http://127.0.0.1:7071 --table $t --out PULL/$t.parquet; done
    python3 examples/cpu_rates.py > cpu_rates.json      # CPU s per t* per setting
    python3 examples/repro_analysis.py PULL --data DATA --cpu cpu_rates.json --out OUT

Writes OUT/extrapolations.md (nu~_inf, nu~'_inf, c_inf per alpha and method
with errors, next to the first-Sonine theory; the crate's fits over all N
and a refit without the near-critical points, N / N_c >= 0.8),
OUT/points.md, OUT/study.md (CPU time to a given statistical error and the
offset from MD per setting) and OUT/runtime_error.png.

The plain columns it reads (`nu_tilde`, `c`, `nu_tilde_prime`, `c_inf`) are
the sweep's route (the tables' `estimator`); the log's numbers are the
paper's route, so analyse the sweep with `estimator = "paper"` (a
resubmission with that setting reuses every run) to reproduce them.

Statistical error per CPU second, two ways:
  (a) the jackknife over the R runs of a point (points table): with R = 4
      the error of the error is ~35%, so a CPU estimate from it is good to
      a factor ~2;
  (b) a block jackknife (16 blocks) of each run alone (`granflux analyze
      RUN --blocks 16`), combined as err_R = rms(err_run) / sqrt(R):
      4 x 16 blocks, a ~10% estimate of the error, biased low if a block is
      not much longer than tau0.
Both assume err ~ 1 / sqrt(measured time), i.e. independent runs (they are:
distinct seeds) and blocks much longer than tau0. CPU to reach eps:
  CPU(eps) = CPU_measured * (err / eps)^2,
  CPU_measured = R * cpu_per_tstar * tau (measurement only; the relaxation,
  20 t* per run, is a fixed cost per run that long runs amortise).
"""
import argparse
import json
import pathlib
import os
import subprocess

import numpy as np
import pandas as pd

# The granflux binary: $GRANFLUX_BIN, else `granflux` on the PATH.
BIN = os.environ.get("GRANFLUX_BIN", "granflux")
PAPER_GROUPS = {
    "MD": lambda p: p.engine == "md",
    "DSMC f=10 N~c=25": lambda p: (p.engine == "dsmc") & (p.f == 10) & (p.fictive_per_cell == 25)
    & (p.collisions_scheme == "paper") & (p.dt == 0.02),
    "DSMC f=15 N~c=25": lambda p: (p.engine == "dsmc") & (p.f == 15) & (p.fictive_per_cell == 25),
    "DSMC f=15 N~c=37.5": lambda p: (p.engine == "dsmc") & (p.f == 15) & (p.fictive_per_cell == 37.5),
}


def fictive_per_cell(group_key):
    for t in group_key.split():
        if t.startswith("fictive_per_cell="):
            return float(t.split("=")[1])
    return np.nan


def wls(x, y, e):
    """Weighted least squares y = a + b x; returns a, b, their covariance,
    chi2/dof and the weights vector of a (a = sum wa_i y_i)."""
    w = 1.0 / e**2
    X = np.vstack([np.ones_like(x), x]).T
    cov = np.linalg.inv(X.T @ (X * w[:, None]))
    coef = cov @ (X.T @ (w * y))
    res = y - X @ coef
    dof = len(x) - 2
    chi2 = float((w * res**2).sum() / dof) if dof > 0 else np.nan
    wa = (cov @ (X * w[:, None]).T)[0]
    return coef[0], coef[1], cov, chi2, wa


def refit(g):
    """N -> infinity fit of nu~ and nu~' over the rows of g; c_inf with the
    covariance of the two intercepts from the per-point covariances."""
    g = g.dropna(subset=["nu_tilde", "nu_tilde_prime"]).sort_values("n")
    if len(g) < 2:
        return None
    x = 1.0 / g.n.values
    a1, _, c1, chi1, w1 = wls(x, g.nu_tilde.values, g.nu_tilde_err.values)
    a2, _, c2, chi2, w2 = wls(x, g.nu_tilde_prime.values, g.nu_tilde_prime_err.values)
    cov12 = float((w1 * w2 * g.cov_nu_tilde_nu_tilde_prime.fillna(0).values).sum())
    v1, v2 = c1[0, 0], c2[0, 0]
    c = a2 / a1
    ce = abs(c) * np.sqrt(v2 / a2**2 + v1 / a1**2 - 2 * cov12 / (a1 * a2))
    return dict(n_points=len(g), nu_inf=a1, nu_inf_err=np.sqrt(v1), nup_inf=a2, nup_inf_err=np.sqrt(v2),
                c_inf=c, c_inf_err=ce, chi2_nu=chi1, chi2_nup=chi2)


def pm(v, e, digits=3):
    if pd.isna(v):
        return "-"
    if pd.isna(e):
        return f"{v:.{digits}f}"
    return f"{v:.{digits}f} ± {e:.{digits}f}"


def md_table(df, cols, header):
    lines = ["| " + " | ".join(header) + " |", "| " + " | ".join("---" for _ in header) + " |"]
    for _, r in df.iterrows():
        lines.append("| " + " | ".join(str(r[c]) for c in cols) + " |")
    return "\n".join(lines) + "\n"


def block_errors(data, run_paths, blocks=16):
    """Per-run block-jackknife errors of nu~ and c (granflux analyze)."""
    out = []
    for rp in run_paths:
        p = subprocess.run(["nice", "-n", "5", BIN, "analyze", str(data / rp), "--blocks", str(blocks), "--json"],
                           capture_output=True, text=True)
        if p.returncode != 0:
            out.append(dict(nu=np.nan, nu_err=np.nan, c=np.nan, c_err=np.nan))
            continue
        d = json.loads(p.stdout)
        out.append(dict(nu=d["nu_tilde"], nu_err=d["nu_tilde_err"], c=d["c"], c_err=d["c_err"]))
    return pd.DataFrame(out)


def setting_label(r):
    if r.engine == "md":
        return "MD"
    return f"DSMC f={r.f:g} M={int(r.cells)} dt={r['dt']:g} {r.collisions_scheme}"


def cpu_rate(rates, r):
    for q in rates:
        if q["engine"] != r.engine or q["n"] != r.n:
            continue
        if r.engine == "md" or (q["f"] == r.f and q["cells"] == r.cells and abs(q["dt"] - r["dt"]) < 1e-12
                                and q["collisions"] == r.collisions_scheme):
            return q["cpu_per_tstar"]
    return np.nan


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("pull", help="directory with points/runs/extrapolations.parquet")
    ap.add_argument("--data", required=True, help="the sweep's data directory (run files)")
    ap.add_argument("--cpu", required=True, help="cpu_rates.json: list of {engine, n, f, cells, dt, collisions, cpu_per_tstar}")
    ap.add_argument("--out", default=".")
    ap.add_argument("--eps", type=float, default=0.01, help="target relative statistical error (default 1%%)")
    ap.add_argument("--no-blocks", action="store_true", help="skip the per-run block jackknife")
    args = ap.parse_args()
    pull, data, out = pathlib.Path(args.pull), pathlib.Path(args.data), pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    points = pd.read_parquet(pull / "points.parquet")
    runs = pd.read_parquet(pull / "runs.parquet")
    extra = pd.read_parquet(pull / "extrapolations.parquet")
    rates = json.load(open(args.cpu))
    points["fictive_per_cell"] = points.group_key.map(fictive_per_cell)
    points = points[points.n_runs > 0].copy()

    # --- points table (paper groups) ---
    rows = []
    for name, sel in PAPER_GROUPS.items():
        g = points[sel(points)].sort_values(["alpha", "n"])
        for _, r in g.iterrows():
            rows.append(dict(method=name, alpha=r.alpha, N=r.n, M=("-" if r.engine == "md" else int(r.cells)),
                             runs=int(r.n_runs), tau=int(r.tau), N_over_Nc=f"{r.n_over_n_critical:.2f}",
                             tau0=pm(r.tau0, r.tau0_err, 2), nu=pm(r.nu_tilde, r.nu_tilde_err, 4),
                             c=pm(r.c, r.c_err, 3), c_raw=pm(r.c_raw, r.c_raw_err, 3),
                             Tg=pm(r.temperature_mean, r.temperature_mean_err, 4)))
    pt = pd.DataFrame(rows)
    (out / "points.md").write_text(md_table(pt, list(pt.columns),
                                            ["method", "alpha", "N", "M", "runs", "tau [t*]", "N/N_c", "tau0 [t*]",
                                             "nu~", "c (fit C(0))", "c (raw C(0))", "T_g/T0"]))

    # --- extrapolations: the crate's (all N) and a refit without near-critical points ---
    rows = []
    for name, sel in PAPER_GROUPS.items():
        g = points[sel(points)]
        for a, ga in g.groupby("alpha"):
            th = ga.iloc[0]
            e = extra[extra.group_key == ga.group_key.iloc[0]]
            e = e.iloc[0] if len(e) else None
            far = refit(ga[ga.n_over_n_critical < 0.8])
            gr = ga.dropna(subset=["c_raw"])
            if len(gr) >= 2:
                craw, _, ccov, craw_chi, _ = wls(1.0 / gr.n.values, gr.c_raw.values, gr.c_raw_err.values)
                craw_s = pm(craw, np.sqrt(ccov[0, 0]), 3)
            else:
                craw, craw_s = np.nan, "-"
            bend = (ga.c / ga.c_raw).mean()
            rows.append(dict(
                method=name, alpha=a, Ns=len(ga),
                nu_inf=pm(e.nu_tilde_inf, e.nu_tilde_inf_err, 4) if e is not None else "-",
                nup_inf=pm(e.nu_tilde_prime_inf, e.nu_tilde_prime_inf_err, 4) if e is not None else "-",
                c_inf=pm(e.c_inf, e.c_inf_err, 3) if e is not None else "-",
                chi2=(f"{e.nu_tilde_chi2_per_dof:.1f} / {e.nu_tilde_prime_chi2_per_dof:.1f}" if e is not None else "-"),
                c_inf_far=(pm(far["c_inf"], far["c_inf_err"], 3) + f" ({far['n_points']} N)") if far else "-",
                c_raw_inf=craw_s, bend=f"{bend:.3f}",
                nu_th=f"{th.nu_tilde_theory:.4f}", nu_th_mod=f"{th.nu_tilde_theory_modified:.4f}",
                c_inf_v=(e.c_inf if e is not None else np.nan), c_inf_e=(e.c_inf_err if e is not None else np.nan),
                nu_v=(e.nu_tilde_inf if e is not None else np.nan), nu_e=(e.nu_tilde_inf_err if e is not None else np.nan),
                nup_v=(e.nu_tilde_prime_inf if e is not None else np.nan),
                nup_e=(e.nu_tilde_prime_inf_err if e is not None else np.nan)))
    et = pd.DataFrame(rows)
    # CPU spent per group and alpha (rates of cpu_rates.json, linear in N for
    # MD and in f N for DSMC at dt = 0.02, paper scheme), and what 1% on
    # c_inf (an absolute 0.01) would cost at the measured error scaling.
    md_r = sorted((q["n"], q["cpu_per_tstar"]) for q in rates if q["engine"] == "md")
    ds_r = sorted((q["n"] * q["f"], q["cpu_per_tstar"]) for q in rates if q["engine"] == "dsmc"
                  and q["collisions"] == "paper" and abs(q["dt"] - 0.02) < 1e-12 and q["f"] == 10)

    def rate_of(r):
        pts = md_r if r.engine == "md" else ds_r
        x = r.n if r.engine == "md" else r.n * r.f
        (x0, y0), (x1, y1) = pts[0], pts[-1]
        return x * (y0 / x0 + (y1 / x1 - y0 / x0) * (x - x0) / (x1 - x0))

    cpu = []
    for name, sel in PAPER_GROUPS.items():
        g = points[sel(points)]
        for a, ga in g.groupby("alpha"):
            cpu.append(sum(r.n_runs * rate_of(r) * r.tau for _, r in ga.iterrows()))
    et["cpu_s"] = cpu
    et["cpu_h_1pc_c_inf"] = et.cpu_s / 3600 * (et.c_inf_e / 0.01) ** 2
    et["cpu_h_1pc_nu_inf"] = et.cpu_s / 3600 * (et.nu_e / (0.01 * et.nu_v)) ** 2
    et["cpu_s_str"] = et.cpu_s.map(lambda v: f"{v:.0f}")
    et["c1"] = et.cpu_h_1pc_c_inf.map(lambda v: "-" if pd.isna(v) else f"{v:.1f}")
    et["n1"] = et.cpu_h_1pc_nu_inf.map(lambda v: "-" if pd.isna(v) else f"{v:.2f}")
    (out / "cost.md").write_text(md_table(
        et, ["method", "alpha", "cpu_s_str", "c_inf", "n1", "c1"],
        ["method", "alpha", "CPU-s spent (model)", "c_inf", "CPU-h to 1% on nu~_inf", "CPU-h to ±0.01 on c_inf"]))
    et.to_csv(out / "extrapolations.csv", index=False)
    (out / "extrapolations.md").write_text(md_table(
        et, ["method", "alpha", "Ns", "nu_inf", "nup_inf", "c_inf", "chi2", "c_inf_far", "c_raw_inf", "bend",
             "nu_th", "nu_th_mod"],
        ["method", "alpha", "N values", "nu~_inf", "nu~'_inf", "c_inf", "chi2/dof (nu~ / nu~')",
         "c_inf without N/N_c >= 0.8", "c_raw linear in 1/N, N -> inf", "mean C0_fit / C0_raw",
         "nu~ theory (standard)", "nu~ theory (modified)"]))

    # --- DSMC minus MD at each (alpha, N), and the weighted mean over N ---
    rows = []
    md_all = points[PAPER_GROUPS["MD"](points)]
    for name, sel in list(PAPER_GROUPS.items())[1:]:
        g = points[sel(points)]
        for a, ga in g.groupby("alpha"):
            acc = {q: [] for q in ["nu_tilde", "c", "c_raw", "temperature_mean"]}
            cells = {}
            for _, r in ga.sort_values("n").iterrows():
                m = md_all[(md_all.alpha == a) & (md_all.n == r.n)]
                if not len(m):
                    continue
                m = m.iloc[0]
                for q in acc:
                    d, e = r[q] - m[q], np.hypot(r[f"{q}_err"], m[f"{q}_err"])
                    if r.n_over_n_critical < 0.5:
                        acc[q].append((d, e))
                    if q == "c_raw":
                        cells[int(r.n)] = pm(d, e, 3)
            row = dict(method=name, alpha=a)
            for q, v in acc.items():
                if v:
                    d, e = np.array(v).T
                    w = 1 / e**2
                    row[q] = pm((w * d).sum() / w.sum(), 1 / np.sqrt(w.sum()), 4 if q in ("nu_tilde", "temperature_mean") else 3)
                    row[q + "_n"] = len(v)
                else:
                    row[q] = "-"
            for n in [1000, 1500, 2000, 2500, 3000]:
                row[f"craw_{n}"] = cells.get(n, "-")
            rows.append(row)
    dt_ = pd.DataFrame(rows)
    if len(dt_):
        (out / "offsets.md").write_text(md_table(
            dt_, ["method", "alpha", "nu_tilde", "c", "c_raw", "temperature_mean",
                  "craw_1000", "craw_1500", "craw_2000", "craw_2500", "craw_3000"],
            ["method", "alpha", "nu~ - MD (mean over N/N_c < 0.5)", "c - MD (same)", "c_raw - MD (same)",
             "T_g - MD (same)", "c_raw - MD, N = 1000", "1500", "2000", "2500", "3000"]))

    # --- run time against error: alpha = 0.8, N = 1000 and 3000 ---
    study = points[(points.alpha == 0.8) & points.n.isin([1000, 3000])].copy()
    rows = []
    for _, r in study.iterrows():
        rate = cpu_rate(rates, r)
        jobs = runs[(runs.point_id == r.point_id) & (runs.state == "done")]
        R = len(jobs)
        cpu_meas = R * rate * r.tau
        row = dict(setting=setting_label(r), n=r.n, runs=R, tau=r.tau, f=r.f, cells=r.cells, dt=r["dt"],
                   scheme=r.collisions_scheme, engine=r.engine, cpu_per_tstar=rate,
                   cpu_run=rate * (r.tau + jobs.tau_relax.mean()), wall_run=jobs.wall_seconds.median(),
                   nu=r.nu_tilde, nu_err=r.nu_tilde_err, c=r.c, c_err=r.c_err, Tg=r.temperature_mean,
                   Tg_err=r.temperature_mean_err, cpu_meas=cpu_meas)
        if not args.no_blocks and R:
            b = block_errors(data, jobs.run_path.tolist())
            row["nu_err_blk"] = np.sqrt((b.nu_err**2).mean() / R)
            row["c_err_blk"] = np.sqrt((b.c_err**2).mean() / R)
        rows.append(row)
    st = pd.DataFrame(rows)
    for n in st.n.unique():
        md = st[(st.n == n) & (st.engine == "md")]
        if not len(md):
            continue
        m = md.iloc[0]
        k = st.n == n
        for q in ["nu", "c", "Tg"]:
            st.loc[k, f"d_{q}"] = st.loc[k, q] - m[q]
            st.loc[k, f"d_{q}_err"] = np.sqrt(st.loc[k, f"{q}_err"] ** 2 + (m[f"{q}_err"] ** 2 if st is not None else 0))
        st.loc[k & (st.engine == "md"), ["d_nu", "d_nu_err", "d_c", "d_c_err", "d_Tg", "d_Tg_err"]] = 0.0
    for q in ["nu", "c"]:
        eps = args.eps * st[q].abs()
        st[f"cpu_{q}_1pc"] = st.cpu_meas * (st[f"{q}_err"] / eps) ** 2
        if f"{q}_err_blk" in st:
            st[f"cpu_{q}_1pc_blk"] = st.cpu_meas * (st[f"{q}_err_blk"] / eps) ** 2
    st.to_csv(out / "study.csv", index=False)

    def fmt_cpu(s):
        return "-" if pd.isna(s) else (f"{s:.0f}" if s < 1e4 else f"{s:.2e}")

    view = st.sort_values(["n", "engine", "f", "cells", "dt", "scheme"], ascending=[True, False, True, True, True, True])
    view = view.assign(
        cpu_tstar=view.cpu_per_tstar.map(lambda v: f"{1e3 * v:.2f}"),
        nu_s=[pm(a, b, 4) for a, b in zip(view.nu, view.nu_err)],
        c_s=[pm(a, b, 3) for a, b in zip(view.c, view.c_err)],
        dnu=[pm(a, b, 4) for a, b in zip(view.d_nu, view.d_nu_err)],
        dc=[pm(a, b, 3) for a, b in zip(view.d_c, view.d_c_err)],
        dT=[pm(a, b, 4) for a, b in zip(view.d_Tg, view.d_Tg_err)],
        cnu=[f"{fmt_cpu(a)} / {fmt_cpu(b)}" for a, b in zip(view.cpu_nu_1pc, view.get("cpu_nu_1pc_blk", view.cpu_nu_1pc))],
        cc=[f"{fmt_cpu(a)} / {fmt_cpu(b)}" for a, b in zip(view.cpu_c_1pc, view.get("cpu_c_1pc_blk", view.cpu_c_1pc))],
        runs_tau=[f"{int(a)} x {b:g}" for a, b in zip(view.runs, view.tau)])
    (out / "study.md").write_text(md_table(
        view, ["n", "setting", "runs_tau", "cpu_tstar", "nu_s", "c_s", "dnu", "dc", "dT", "cnu", "cc"],
        ["N", "setting", "runs x t*", "CPU ms per t*", "nu~", "c", "nu~ - MD", "c - MD", "T_g - MD",
         "CPU-s to 1% on nu~ (a / b)", "CPU-s to 1% on c (a / b)"]))

    # --- plot: CPU to 1% against |offset from MD| ---
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker
    fig, axes = plt.subplots(1, 2, figsize=(13, 5.5))
    for ax, q, name in [(axes[0], "nu", r"$\tilde\nu$"), (axes[1], "c", "c")]:
        col = f"cpu_{q}_1pc_blk" if f"cpu_{q}_1pc_blk" in st else f"cpu_{q}_1pc"
        for _, r in st.iterrows():
            marker = "s" if r.engine == "md" else ("o" if r.scheme == "paper" else "^")
            color = "k" if r.engine == "md" else {1: "C0", 3: "C1", 10: "C2", 15: "C3", 100: "C4"}.get(int(r.f), "C5")
            mfc = color if r.n == 1000 else "white"
            y, ye = 100 * r[f"d_{q}"] / r[q], 100 * r[f"d_{q}_err"] / abs(r[q])
            ax.errorbar(r[col] / 3600, y, yerr=ye, marker=marker, color=color, mfc=mfc, ls="none", capsize=2)
            ax.annotate(("MD" if r.engine == "md" else f"f{r.f:g} M{int(r.cells)} dt{r['dt']:g} {r.scheme}")
                        + f" N{r.n}", (r[col] / 3600, y), fontsize=5, xytext=(3, 3), textcoords="offset points")
        ax.axhline(0, color="k", lw=0.8)
        ax.set_xscale("log")
        ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
        if q == "c":
            ax.set_ylim(-45, 45)
        ax.set_xlabel(f"CPU-hours to a 1% statistical error on {name} (block jackknife)")
        ax.set_ylabel(f"offset of {name} from MD at the same N [%]")
        ax.set_title(rf"{name}: $\alpha$ = 0.8; filled N = 1000, open N = 3000; "
                     "squares MD, circles paper, triangles ntc", fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "runtime_error.png", dpi=130)
    # --- nu~_inf and c_inf against alpha, with the first-Sonine nu~ ---
    fig, axes = plt.subplots(1, 3, figsize=(16, 5))
    offs = {name: 0.006 * (k - 1.5) for k, name in enumerate(PAPER_GROUPS)}
    marks = {"MD": "s", "DSMC f=10 N~c=25": "o", "DSMC f=15 N~c=25": "D", "DSMC f=15 N~c=37.5": "^"}
    for name, g in et.groupby("method", sort=False):
        x = g.alpha + offs[name]
        axes[0].errorbar(x, g.nu_v, yerr=g.nu_e, marker=marks[name], ls="none", capsize=3, label=name)
        axes[1].errorbar(x, g.c_inf_v, yerr=g.c_inf_e, marker=marks[name], ls="none", capsize=3, label=name)
        cr = [float(v.split(" ± ")[0]) if v != "-" else np.nan for v in g.c_raw_inf]
        cre = [float(v.split(" ± ")[1]) if v != "-" else np.nan for v in g.c_raw_inf]
        axes[2].errorbar(x, cr, yerr=cre, marker=marks[name], ls="none", capsize=3, label=name)
    th = points.drop_duplicates("alpha").sort_values("alpha")
    axes[0].plot(th.alpha, th.nu_tilde_theory, "k-", lw=1, label="first Sonine (standard)")
    axes[0].plot(th.alpha, th.nu_tilde_theory_modified, "k--", lw=1, label="first Sonine (modified)")
    axes[0].set_ylabel(r"$\tilde\nu_\infty$")
    axes[1].set_ylabel(r"$c_\infty = \tilde\nu'_\infty / \tilde\nu_\infty$ (fitted C(0))")
    axes[2].set_ylabel(r"$c$ from the raw C(0), linear in 1/N, N $\to\infty$")
    for ax in axes:
        ax.set_xlabel(r"$\alpha$")
        ax.legend(fontsize=7)
    for ax in axes[1:]:
        ax.axhline(1.0, color="k", lw=0.8, ls=":")
    axes[0].set_title(r"$\tilde\nu_\infty$ (weighted linear fits in 1/N, all N)", fontsize=9)
    axes[1].set_title(r"Fig. 6: $c_\infty$ (crate's fits, all N)", fontsize=9)
    axes[2].set_title("c from the raw C(0) (no exponential fit)", fontsize=9)
    fig.tight_layout()
    fig.savefig(out / "inf_vs_alpha.png", dpi=130)
    print((out / "study.md").read_text())
    print((out / "extrapolations.md").read_text())
    print((out / "cost.md").read_text())
    if (out / "offsets.md").exists():
        print((out / "offsets.md").read_text())


if __name__ == "__main__":
    main()
