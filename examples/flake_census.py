#!/usr/bin/env python3
"""Flake census (issue 20): run every test binary of the workspace many times
on a clean tree and count the failures.

    python3 examples/flake_census.py [--runs 200] [--slow-runs 10]
        [--slow-after 20] [--only SUBSTRING] [--out census.json]

Builds the test binaries once (`cargo test --release --workspace --no-run`),
times one run of each, then runs each fast binary `--runs` times and each
slow one `--slow-runs` times. Slow: the end-to-end tests of the `granflux`
binary (its package's tests/, real processes on 127.0.0.1) and any binary
whose first run took more than `--slow-after` seconds (the MD and DSMC
physics binaries). Each run is the binary itself, as
`cargo test` runs it (working directory = its package's root). Prints one
line per binary and a table for RELIABILITY.md; exits 1 if anything failed.
Failed runs keep their output in census-failures/ for the post-mortem.
"""

import argparse
import json
import os
import subprocess
import sys
import time


def test_binaries():
    out = subprocess.run(
        ["cargo", "test", "--release", "--workspace", "--no-run", "--message-format=json"],
        check=True, capture_output=True, text=True,
    ).stdout
    found = []
    for line in out.splitlines():
        try:
            msg = json.loads(line)
        except json.JSONDecodeError:
            continue
        if msg.get("reason") != "compiler-artifact" or not msg.get("profile", {}).get("test"):
            continue
        exe = msg.get("executable")
        if not exe:
            continue
        target = msg["target"]
        pkg_root = os.path.dirname(msg["manifest_path"])
        # package_id: "path+file:///dir#name@version"
        pkg = msg["package_id"].rsplit("#", 1)[-1].split("@")[0]
        name = f"{pkg}::{target['name']}"
        kind = target["kind"][0]
        e2e = pkg == "granflux" and kind == "test"
        found.append({"name": f"{name} ({kind})", "exe": exe, "cwd": pkg_root, "e2e": e2e})
    return found


def run_once(b, log_dir, k):
    t0 = time.monotonic()
    p = subprocess.run([b["exe"]], cwd=b["cwd"], capture_output=True, text=True, env={**os.environ, "CI": "true"})
    dt = time.monotonic() - t0
    if p.returncode != 0:
        os.makedirs(log_dir, exist_ok=True)
        safe = "".join(c if c.isalnum() else "_" for c in b["name"])
        with open(os.path.join(log_dir, f"{safe}-{k}.log"), "w") as f:
            f.write(p.stdout + "\n--- stderr ---\n" + p.stderr)
    return p.returncode == 0, dt


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--runs", type=int, default=200, help="runs of each fast binary")
    ap.add_argument("--slow-runs", type=int, default=10, help="runs of each slow binary")
    ap.add_argument("--slow-after", type=float, default=5.0, help="seconds of the first run that make a binary slow")
    ap.add_argument("--only", default=None, help="only binaries whose name contains this")
    ap.add_argument("--out", default=None, help="write the results as JSON here")
    args = ap.parse_args()
    bins = [b for b in test_binaries() if args.only is None or args.only in b["name"]]
    results = []
    for b in bins:
        ok, first = run_once(b, "census-failures", 0)
        slow = b["e2e"] or first > args.slow_after
        runs = args.slow_runs if slow else args.runs
        fails = 0 if ok else 1
        times = [first]
        for k in range(1, runs):
            ok, dt = run_once(b, "census-failures", k)
            fails += 0 if ok else 1
            times.append(dt)
        times.sort()
        r = {"binary": b["name"], "runs": runs, "failures": fails, "median_s": times[len(times) // 2]}
        results.append(r)
        print(f"{r['binary']}: {fails} failed of {runs} (median {r['median_s']:.2f} s)", flush=True)
    print("\n| test binary | runs | failures | median s |\n| --- | --- | --- | --- |")
    for r in results:
        print(f"| {r['binary']} | {r['runs']} | {r['failures']} | {r['median_s']:.2f} |")
    total_fail = sum(r["failures"] for r in results)
    print(f"\ncensus: {sum(r['runs'] for r in results)} runs, {total_fail} failures")
    if args.out:
        with open(args.out, "w") as f:
            json.dump(results, f, indent=1)
    sys.exit(1 if total_fail else 0)


if __name__ == "__main__":
    main()
