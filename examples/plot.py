#!/usr/bin/env python3
"""Plot a sweep's pulled tables with pandas and matplotlib.

    granflux pull ID --coordinator URL --table points --out points.parquet
    granflux pull ID --coordinator URL --table correlations --out correlations.parquet
    granflux pull ID --coordinator URL --table extrapolations --out extrapolations.parquet
    pip install pandas pyarrow matplotlib
    python3 examples/plot.py points.parquet correlations.parquet extrapolations.parquet --out plots/

Writes correlations.png (C_perp(tau) / C(0) on a log scale, one curve per
point), nu_vs_inv_n.png (nu~ and nu~' against 1/N with the weighted linear
fits' intercepts) and c_inf.png (c_inf against alpha per group, with c = 1).
Times are in t* = lambda0 / v_th.
"""
import argparse
import pathlib

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import pandas as pd  # noqa: E402


def label(row):
    if row["engine"] == "md":
        return f"MD alpha={row['alpha']:g} N={int(row['n'])}"
    return (f"DSMC alpha={row['alpha']:g} N={int(row['n'])} f={row['f']:g} "
            f"m_c={int(row['cells'])**2} {row['collisions_scheme']}")


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("points")
    ap.add_argument("correlations")
    ap.add_argument("extrapolations")
    ap.add_argument("--out", default=".")
    args = ap.parse_args()
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    points = pd.read_parquet(args.points)
    corr = pd.read_parquet(args.correlations)
    extra = pd.read_parquet(args.extrapolations)

    fig, ax = plt.subplots(figsize=(7, 5))
    for pid, c in corr.groupby("point_id"):
        c = c.sort_values("lag_tau")
        c0 = c["c"].iloc[0]
        ax.errorbar(c["lag_tau"], c["c"] / c0, yerr=c["c_err"] / c0, label=label(c.iloc[0]), lw=1, errorevery=10)
    ax.set_yscale("log")
    ax.set_ylim(1e-2, 1.2)
    # Show the decay, not the noise floor: up to where the slowest curve
    # first falls below 1% of C(0), with some margin.
    ends = [g.loc[g["c"] < 0.01 * g["c"].iloc[0], "lag_tau"].min() for _, g in corr.sort_values("lag_tau").groupby("point_id")]
    ends = [e for e in ends if pd.notna(e)]
    if ends:
        ax.set_xlim(0, 1.3 * max(ends))
    ax.set_xlabel(r"$\tau$ [$t^* = \lambda_0 / v_{th}$]")
    ax.set_ylabel(r"$C_\perp(\tau) / C_\perp(0)$")
    ax.legend(fontsize=6)
    fig.tight_layout()
    fig.savefig(out / "correlations.png", dpi=150)

    fig, axes = plt.subplots(1, 2, figsize=(10, 4), sharex=True)
    for key, g in points.dropna(subset=["nu_tilde"]).groupby("group_key"):
        g = g.sort_values("n")
        x = 1.0 / g["n"]
        for ax, col, name in [(axes[0], "nu_tilde", r"$\tilde\nu$"), (axes[1], "nu_tilde_prime", r"$\tilde\nu'$")]:
            line = ax.errorbar(x, g[col], yerr=g[f"{col}_err"], marker="o", ls="none", label=key)
            e = extra[extra["group_key"] == key]
            if len(e):
                inf, slope = e[f"{col}_inf"].iloc[0], e[f"{col}_slope"].iloc[0]
                xs = [0.0, x.max()]
                ax.plot(xs, [inf + slope * v for v in xs], color=line[0].get_color(), lw=1)
            ax.set_ylabel(name)
    for ax in axes:
        ax.set_xlabel("1/N")
        ax.set_xlim(left=0)
        ax.ticklabel_format(axis="x", style="sci", scilimits=(0, 0))
    axes[0].legend(fontsize=6)
    fig.tight_layout()
    fig.savefig(out / "nu_vs_inv_n.png", dpi=150)

    fig, ax = plt.subplots(figsize=(6, 4))
    extra = extra.assign(kind=extra["group_key"].str.replace(r"alpha=[0-9.]+ ?", "", regex=True))
    for kind, g in extra.dropna(subset=["c_inf"]).groupby("kind"):
        g = g.sort_values("alpha")
        ax.errorbar(g["alpha"], g["c_inf"], yerr=g["c_inf_err"], marker="o", capsize=3, label=kind)
    ax.axhline(1.0, color="k", lw=0.8, ls="--")
    ax.set_xlabel(r"$\alpha$")
    ax.set_ylabel(r"$c_\infty$")
    ax.legend(fontsize=6)
    fig.tight_layout()
    fig.savefig(out / "c_inf.png", dpi=150)
    print(f"wrote {out / 'correlations.png'}, {out / 'nu_vs_inv_n.png'}, {out / 'c_inf.png'}")


if __name__ == "__main__":
    main()
