#!/usr/bin/env python3
"""Plot a sweep's pulled tables with pandas and matplotlib, for users who plot
themselves (`granflux figures DATA_DIR --out DIR` draws the same figures
without Python).

    granflux pull ID --coordinator URL --table points --out points.parquet
    granflux pull ID --coordinator URL --table correlations --out correlations.parquet
    granflux pull ID --coordinator URL --table extrapolations --out extrapolations.parquet
    granflux pull ID --coordinator URL --table timeseries --out timeseries.parquet   # Fig. 1 only
    pip install pandas pyarrow matplotlib
    python3 examples/plot.py points.parquet correlations.parquet extrapolations.parquet \\
        [--timeseries timeseries.parquet] [--alpha 0.8] [--n 1000] --out plots/

Writes fig1_temperature.png (T_g(tau), mean over runs with a +-1 s.e. band;
needs --timeseries), fig2_correlation.png (C_perp(tau) / C_perp(0) on a log
scale at one alpha and N), fig3_correlation_sizes.png (C_perp for several N of
one DSMC group, MD dashed), fig4_nu_tilde.png and fig5_nu_tilde_prime.png
(against 1/N with the stored linear fits) and fig6_c_inf.png (c_inf against
alpha per variant, with c = 1). Times are in t* = lambda0 / v_th; nu~, nu~'
and c are dimensionless. Error bars are one standard error.
"""
import argparse
import pathlib

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

TAU = r"$\tau$ [$t^*$]"
FLOOR = 0.01  # lowest C_perp / C_perp(0) shown


def label(row):
    """Legend text of a point: MD, or DSMC with its cells and f."""
    if row["engine"] == "md":
        return "MD"
    m = int(row["cells"])
    cells = "$m_c$ = 1 (homogeneous)" if m == 1 else f"$m_c$ = {m}x{m}"
    return f"DSMC {cells}, f = {row['f']:g}"


def variant(group_key):
    """A group key without its alpha: what stays fixed along Figs. 4-6."""
    return " ".join(t for t in group_key.split() if not t.startswith("alpha="))


def focus(points, alpha, n):
    """The (alpha, N) of Figs. 1-2: as asked, else (0.8, 1000), else the most common."""
    pairs = points.groupby(["alpha", "n"]).size().sort_values(ascending=False)
    if alpha is not None:
        pairs = pairs[pairs.index.get_level_values(0) == alpha]
    if n is not None:
        pairs = pairs[pairs.index.get_level_values(1) == n]
    if pairs.empty:
        raise SystemExit(f"no stored point at alpha={alpha} N={n}")
    return (0.8, 1000) if (0.8, 1000) in pairs.index else pairs.index[0]


def save(fig, out, name, written):
    fig.tight_layout()
    fig.savefig(out / name, dpi=150)
    plt.close(fig)
    written.append(out / name)


def correlation_axes(ax, curves):
    """Log axis up to a little past where the slowest curve reaches the floor."""
    ends = [c["lag_tau"].max() for c in curves if len(c)]
    ax.set_yscale("log")
    ax.set_ylim(FLOOR, 1.5)
    if ends:
        ax.set_xlim(0, 1.1 * max(ends))
    ax.set_xlabel(TAU)
    ax.set_ylabel(r"$C_\perp(\tau) / C_\perp(0)$")
    ax.legend(fontsize=7)


def normalized(corr, point_id):
    """C_perp / C_perp(0) of a point, until it first falls below the floor
    (the noise beyond says nothing)."""
    c = corr[corr["point_id"] == point_id].sort_values("lag_tau").copy()
    c0 = c["c"].iloc[0]
    c["y"], c["yerr"] = c["c"] / c0, c["c_err"] / c0
    below = np.flatnonzero(~(c["y"].to_numpy() >= FLOOR))
    return c.iloc[: below[0] if len(below) else len(c)]


def plot_correlation(ax, c, name, **kw):
    every = max(1, len(c) // 20)
    ax.errorbar(c["lag_tau"], c["y"], yerr=c["yerr"], label=name, lw=1, errorevery=every, capsize=2, **kw)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("points")
    ap.add_argument("correlations")
    ap.add_argument("extrapolations")
    ap.add_argument("--timeseries", help="pulled timeseries table (for Fig. 1)")
    ap.add_argument("--alpha", type=float, help="alpha of Figs. 1-3 (default 0.8 when stored)")
    ap.add_argument("--n", type=int, help="N of Figs. 1-2 (default 1000 when stored)")
    ap.add_argument("--out", default=".")
    args = ap.parse_args()
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    points = pd.read_parquet(args.points)
    corr = pd.read_parquet(args.correlations)
    extra = pd.read_parquet(args.extrapolations)
    written = []
    alpha, n = focus(points, args.alpha, args.n)
    here = points[(points["alpha"] == alpha) & (points["n"] == n)].sort_values(["engine", "cells", "f"], na_position="first")
    title = rf"$\alpha$ = {alpha:g}, N = {n}"

    if args.timeseries:  # Fig. 1: bin each run, then mean and s.e. over runs.
        ts = pd.read_parquet(args.timeseries)
        fig, ax = plt.subplots(figsize=(8, 5))
        for _, p in here.iterrows():
            runs = ts[ts["point_id"] == p["point_id"]]
            if runs.empty:
                continue
            edges = np.linspace(0, runs.groupby("job_id")["tau"].max().min(), 101)
            runs = runs.assign(bin=pd.cut(runs["tau"], edges, labels=False, include_lowest=True)).dropna(subset=["bin"])
            per_run = runs.groupby(["bin", "job_id"])["temperature"].mean().unstack()
            mid = 0.5 * (edges[:-1] + edges[1:])[per_run.index.astype(int)]
            mean, sem = per_run.mean(axis=1), per_run.std(axis=1) / np.sqrt(per_run.shape[1])
            line = ax.plot(mid, mean, lw=1.2, label=f"{label(p)} ({per_run.shape[1]} runs)")[0]
            ax.fill_between(mid, mean - sem.fillna(0), mean + sem.fillna(0), color=line.get_color(), alpha=0.25)
        ax.axhline(1.0, color="k", ls="--", lw=1, label="$T_g = T_0$")
        ax.set_xlabel(TAU)
        ax.set_ylabel("$T_g / T_0$")
        ax.set_title(f"Fig. 1: granular temperature, {title}")
        ax.legend(fontsize=7)
        save(fig, out, "fig1_temperature.png", written)

    # Fig. 2: MD against homogeneous and inhomogeneous DSMC at (alpha, N).
    fig, ax = plt.subplots(figsize=(8, 5))
    curves = []
    for _, p in here.iterrows():
        c = normalized(corr, p["point_id"])
        if len(c):
            plot_correlation(ax, c, label(p))
            curves.append(c)
    ax.set_title(rf"Fig. 2: $C_\perp(\tau)$, {title}")
    correlation_axes(ax, curves)
    save(fig, out, "fig2_correlation.png", written)

    # Fig. 3: the DSMC group (fixed f, N~_c) with the most N at alpha, MD dashed.
    dsmc = points[(points["engine"] == "dsmc") & (points["alpha"] == alpha) & points["nu_tilde"].notna()]
    sizes = dsmc.groupby("group_key")["n"].nunique()
    if len(sizes) and sizes.max() >= 2:
        group = sizes.idxmax()
        fig, ax = plt.subplots(figsize=(8, 5))
        curves = []
        colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
        for k, (_, p) in enumerate(dsmc[dsmc["group_key"] == group].sort_values("n").iterrows()):
            color = colors[k % len(colors)]
            c = normalized(corr, p["point_id"])
            plot_correlation(ax, c, f"DSMC N = {p['n']}, $m_c$ = {int(p['cells'])}x{int(p['cells'])}", color=color)
            curves.append(c)
            md = points[(points["engine"] == "md") & (points["alpha"] == alpha) & (points["n"] == p["n"])]
            if len(md):
                plot_correlation(ax, normalized(corr, md["point_id"].iloc[0]), f"MD N = {p['n']}", color=color, ls="--")
        ax.set_title(rf"Fig. 3: $C_\perp(\tau)$ for several N, {variant(group)}", fontsize=9)
        correlation_axes(ax, curves)
        save(fig, out, "fig3_correlation_sizes.png", written)

    # Figs. 4, 5: nu~ and nu~' against 1/N per alpha, MD squares, DSMC circles:
    # MD and the DSMC variant with the most fits (the paper's f = 10, N~_c = 25 on ties).
    analysed = points.dropna(subset=["nu_tilde"]).assign(kind=lambda d: d["group_key"].map(variant))
    dsmc_kinds = analysed[analysed["engine"] == "dsmc"]["kind"]
    if len(dsmc_kinds):
        fits = extra["group_key"].map(variant).value_counts()
        score = {k: (fits.get(k, 0), (dsmc_kinds == k).sum(), " f=10 " in k and "fictive_per_cell=25 " in k)
                 for k in dsmc_kinds.unique()}
        main_dsmc = max(score, key=score.get)
        analysed = analysed[(analysed["engine"] == "md") | (analysed["kind"] == main_dsmc)]
    for col, name, fname in [("nu_tilde", r"$\tilde\nu$", "fig4_nu_tilde.png"),
                             ("nu_tilde_prime", r"$\tilde\nu' = c\,\tilde\nu$", "fig5_nu_tilde_prime.png")]:
        fig, ax = plt.subplots(figsize=(8, 5))
        colors = {a: plt.rcParams["axes.prop_cycle"].by_key()["color"][k % 10]
                  for k, a in enumerate(sorted(points["alpha"].unique()))}
        for key, g in analysed.dropna(subset=[col]).groupby("group_key"):
            g = g.sort_values("n")
            md = g["engine"].iloc[0] == "md"
            a = g["alpha"].iloc[0]
            x = 1.0 / g["n"]
            near = g["n_over_n_critical"] >= 0.8
            ax.errorbar(x, g[col], yerr=g[f"{col}_err"], marker="s" if md else "o", ls="none", capsize=3,
                        color=colors[a], mfc="white" if near.all() else colors[a],
                        label=f"{'MD' if md else 'DSMC'} $\\alpha$ = {a:g}")
            e = extra[extra["group_key"] == key]
            if len(e):
                xs = np.array([0.0, x.max() * 1.05])
                ax.plot(xs, e[f"{col}_inf"].iloc[0] + e[f"{col}_slope"].iloc[0] * xs,
                        color=colors[a], lw=1, ls="--" if md else "-")
        ax.set_xlabel("1/N")
        routes = ", ".join(sorted(points["estimator"].dropna().unique())) if "estimator" in points else "?"
        ax.set_ylabel(f"{name} ({routes} route)")
        ax.set_xlim(left=-0.00005)
        ax.set_title(f"Fig. {4 if col == 'nu_tilde' else 5}: {name} against 1/N (lines: linear fits, MD dashed)",
                     fontsize=9)
        ax.legend(fontsize=7)
        save(fig, out, fname, written)

    # Fig. 6: c_inf against alpha per variant, with the c theory and c = 1.
    fig, ax = plt.subplots(figsize=(7, 5))
    extra = extra.assign(kind=extra["group_key"].map(variant)).dropna(subset=["c_inf"])
    markers = iter(["o", "D", "^", "v", "p", "h"])
    for kind, g in sorted(extra.groupby("kind"), key=lambda kg: "engine=md" not in kg[0]):
        g = g.sort_values("alpha")
        md = "engine=md" in kind
        ax.errorbar(g["alpha"], g["c_inf"], yerr=g["c_inf_err"], marker="s" if md else next(markers, "o"),
                    capsize=3, ls="none", label="MD" if md else kind.replace("engine=dsmc ", "DSMC "))
    # Theory at each stored alpha (granflux_analysis::theory), when the table has it.
    if "c_theory" in extra.columns:
        th = extra.dropna(subset=["c_theory"]).drop_duplicates("alpha").sort_values("alpha")
        ax.plot(th["alpha"], th["c_theory"], "k-", lw=1, label="theory: coloured noise, N -> inf")
        ax.plot(th["alpha"], th["c_theory_white"], "k:", lw=1, label="theory: white-noise approximation")
    ax.axhline(1.0, color="k", lw=0.8, ls="--", label="c = 1 (FDR)")
    ax.set_xlabel(r"$\alpha$")
    ax.set_ylabel(r"$c_\infty = \tilde\nu'_\infty / \tilde\nu_\infty$")
    ax.set_title(r"Fig. 6: $c_\infty$ against $\alpha$")
    ax.legend(fontsize=7)
    save(fig, out, "fig6_c_inf.png", written)
    for path in written:
        print(path)


if __name__ == "__main__":
    main()
