#!/usr/bin/env python3
"""Fig. 1 of the paper from the start of the run (no relaxation): T_g(tau)
for N = 1000, alpha = 0.8, MD against DSMC (m_c, f) = (1, 1), (1, 10),
(225, 1), (225, 10), (400, 10), (400, 100). The sweep's stored runs start
after the relaxation period, so this figure gets its own short runs.

    python3 examples/repro_fig1.py --bin granflux --work DIR --out fig1_temperature.png [--tau 40] [--seeds 2]
"""
import argparse
import pathlib
import subprocess

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

SETTINGS = [("md", None, None), ("dsmc", 1, 1), ("dsmc", 1, 10), ("dsmc", 15, 1), ("dsmc", 15, 10),
            ("dsmc", 20, 10), ("dsmc", 20, 100)]


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--bin", default="granflux")
    ap.add_argument("--work", required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--tau", type=float, default=40.0)
    ap.add_argument("--seeds", type=int, default=2)
    args = ap.parse_args()
    work = pathlib.Path(args.work)
    work.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(8, 5))
    summary = []
    for eng, m, f in SETTINGS:
        series = []
        for seed in range(1, args.seeds + 1):
            name = "md" if eng == "md" else f"dsmc_M{m}_f{f}"
            path = work / f"{name}_s{seed}.parquet"
            if not path.exists():
                cmd = ["nice", "-n", "5", args.bin, "simulate", "--engine", eng, "--alpha", "0.8", "--n", "1000",
                       "--tau", str(args.tau), "--relax", "0", "--seed", str(seed), "--out", str(path)]
                if eng == "dsmc":
                    cmd += ["--f", str(f), "--cells", str(m), "--dt", "0.02"]
                subprocess.run(cmd, check=True, capture_output=True)
            series.append(pd.read_parquet(path, columns=["tau", "temperature"]))
        t = series[0]["tau"].values
        temps = np.vstack([s["temperature"].values[: len(t)] for s in series])
        mean = temps.mean(axis=0)
        label = "MD" if eng == "md" else f"DSMC $m_c$ = {m * m}, f = {f}"
        ax.plot(t, mean, lw=1, label=label)
        late = t > args.tau / 2
        summary.append((label, temps[:, late].mean(), temps[:, late].mean(axis=1).std(ddof=1) / np.sqrt(len(series))))
    ax.axhline(1.0, color="k", ls="--", lw=1, label="$T_g = T_0$")
    ax.set_xlabel(r"$\tau$ [$t^*$]")
    ax.set_ylabel("$T_g / T_0$")
    ax.set_title(rf"Fig. 1: $T_g(\tau)$ from the start, N = 1000, $\alpha$ = 0.8 (mean of {args.seeds} runs)")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(args.out, dpi=150)
    for label, mu, se in summary:
        print(f"{label:30s} T_g(tau > {args.tau / 2:g}) = {mu:.4f} ± {se:.4f}")


if __name__ == "__main__":
    main()
