"""Linearity of c(N) and nu~(N) in 1/N, on a points table (CSV) pulled
from a sweep such as examples/linearity.toml: for each alpha and each
route (c fitted, raw, integral; nu~ fitted, integral), weighted least
squares in x = 1000 / N over all sizes, N >= 1000 and N <= 1000 (linear:
intercept, slope, chi2 and its p-value), and over all sizes a quadratic
(its intercept and curvature). Weights are 1 / err^2 with the points'
jackknife errors; points are independent runs, so chi2 is a test of the
line.

    python3 examples/linearity_check.py points.csv
"""
import csv, math, sys

rows = list(csv.DictReader(open(sys.argv[1])))

def wls(xs, ys, es, deg):
    # weighted least squares polynomial of degree deg; returns coefs, cov, chi2
    m = deg + 1
    A = [[0.0] * m for _ in range(m)]
    b = [0.0] * m
    for x, y, e in zip(xs, ys, es):
        w = 1 / e**2
        p = [x**k for k in range(m)]
        for i in range(m):
            b[i] += w * p[i] * y
            for j in range(m):
                A[i][j] += w * p[i] * p[j]
    # invert A (small)
    n = m
    M = [row[:] + [1.0 if i == j else 0.0 for j in range(n)] for i, row in enumerate(A)]
    for c in range(n):
        piv = max(range(c, n), key=lambda r: abs(M[r][c]))
        M[c], M[piv] = M[piv], M[c]
        f = M[c][c]
        M[c] = [v / f for v in M[c]]
        for r in range(n):
            if r != c:
                g = M[r][c]
                M[r] = [vr - g * vc for vr, vc in zip(M[r], M[c])]
    inv = [row[n:] for row in M]
    coef = [sum(inv[i][j] * b[j] for j in range(n)) for i in range(n)]
    chi2 = sum(((y - sum(coef[k] * x**k for k in range(m))) / e) ** 2 for x, y, e in zip(xs, ys, es))
    return coef, inv, chi2

def pval(chi2, dof):
    # upper tail of chi2 by series (regularised gamma), fine for small dof
    if dof <= 0:
        return float("nan")
    a, x = dof / 2, chi2 / 2
    # lower incomplete gamma series
    s, t, k = 0.0, 1.0 / a, 0
    while t > 1e-15 * s or k < 5:
        s += t; k += 1; t *= x / (a + k)
        if k > 1000: break
    lower = s * math.exp(-x + a * math.log(x) - math.lgamma(a)) if x > 0 else 0.0
    return 1 - lower

for alpha in sorted({r["alpha"] for r in rows}):
    pts = sorted((r for r in rows if r["alpha"] == alpha), key=lambda r: int(r["n"]))
    print(f"\nalpha = {alpha}")
    print("  N     runs  tau0     tau_int  c(paper)        c(raw)          c(int)          nu~(paper)        nu~(int)        N/N_c")
    for r in pts:
        f = lambda k: f"{float(r[k]):.4f}+-{float(r[k+'_err']):.4f}"
        print(f"  {r['n']:>5} {r['n_runs']:>4}  {float(r['tau0']):7.3f}  {float(r['tau_int']):7.3f}  {f('c_paper')}  {f('c_raw')}  {f('c_integral')}  {f('nu_tilde_paper')}  {f('nu_tilde_integral')}  {float(r['n_over_n_critical']):.3f}")
    for q in ["c_paper", "c_raw", "c_integral", "nu_tilde_paper", "nu_tilde_integral"]:
        for label, sel in [("all N", lambda n: True), ("N>=1000", lambda n: n >= 1000), ("N<=1000", lambda n: n <= 1000)]:
            s = [r for r in pts if sel(int(r["n"]))]
            if len(s) < 3 and label != "N>=1000":
                continue
            xs = [1000 / int(r["n"]) for r in s]
            ys = [float(r[q]) for r in s]
            es = [float(r[q + "_err"]) for r in s]
            if len(s) < 2:
                continue
            c1, cov1, chi1 = wls(xs, ys, es, 1)
            line = f"  {q:13s} {label:8s} linear: inf {c1[0]:.4f}+-{math.sqrt(cov1[0][0]):.4f} slope {c1[1]:+.4f} chi2 {chi1:.2f}/{len(s)-2} p={pval(chi1, len(s)-2):.3f}"
            if len(s) >= 4:
                c2, cov2, chi2 = wls(xs, ys, es, 2)
                line += f" | quad: inf {c2[0]:.4f}+-{math.sqrt(cov2[0][0]):.4f} curv {c2[2]:+.4f}+-{math.sqrt(cov2[2][2]):.4f} chi2 {chi2:.2f}/{len(s)-3}"
            print(line)
