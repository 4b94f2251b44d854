#!/usr/bin/env python3
"""The twin's cost in the closed loop, per scenario, from the examples' summary.json.

    cargo build --release --example uav --example cstr
    python3 scripts/twin_cost.py --bin target/release/examples/uav [--base OTHER_BIN] [--seed 1]
    python3 scripts/twin_cost.py --bin target/release/examples/cstr --out out/twin-cost-cstr

Flies every scenario once with `--twin monitor` and once with `--twin adapt` (the default
policy), into OUT/<scenario>-<mode>-<label>/, and prints one markdown row per scenario and mode.
With --base, a second binary (e.g. built from an older commit) flies each case right before the
first, so that the machine's load affects both alike; --baseline makes both use one baseline
file (learned by the first run if missing).

Columns: the MPC's median solve time; the twin's update (channels, detection, diagnosis) and the
feedback stage's median times; `twin_overhead_ratio` (sums of both over the controller's, as
timed); from `twin_cost` the same per cycle with the clock's own cost removed, split into
update / feedback / total, the median ratio (robust to preemption), and the time spent applying
adjustments over the controller's. A binary without `twin_cost` (older) shows only what its
summary has.
"""
import argparse
import json
import os
import subprocess


def fly(binary, scenario, mode, seed, out, baseline):
    cmd = [binary, "--scenario", scenario, "--seed", str(seed), "--twin", mode, "--quiet", "--out", out]
    if baseline:
        cmd += ["--baseline", baseline]
    subprocess.run(cmd, check=True)
    with open(os.path.join(out, "summary.json")) as f:
        return json.load(f)


def cells(d):
    c = d.get("twin_cost") or {}
    fb = (d.get("feedback_update_us") or {}).get("median")
    med = c.get("median_ratio")
    if med is None:
        med = d["twin_update_us"]["median"] / d["mpc_solve_us"]["median"]
    corr = f"{c['twin_ratio']:.4f} / {c['feedback_ratio']:.4f} / {c['total_ratio']:.4f}" if c else "—"
    adj = f"{c['adjust_ratio']:.3f}" if c else "—"
    fbs = f"{fb:.2f}" if fb is not None else "(in update)"
    return (
        f"{d['mpc_solve_us']['median']:.0f} | {d['twin_update_us']['median']:.2f} | {fbs} | "
        f"{d['twin_overhead_ratio']:.4f} | {corr} | {med:.4f} | {adj}"
    )


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--bin", default="target/release/examples/uav")
    ap.add_argument("--base", help="a second binary flown before each case, labelled 'base'")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--baseline", help="baseline file for both binaries")
    ap.add_argument("--out", default="out/twin-cost")
    args = ap.parse_args()
    scenarios = subprocess.run([args.bin, "--list-scenarios"], check=True, capture_output=True, text=True).stdout.split()
    bins = ([("base", args.base)] if args.base else []) + [("new", args.bin)]
    print(f"seed {args.seed}; binaries: " + ", ".join(f"{l} = {b}" for l, b in bins))
    print()
    print("| scenario | mode | binary | MPC median (µs) | update median (µs) | feedback median (µs) | ratio as timed | update / feedback / total, clock removed | median ratio | adjust ratio |")
    print("|---|---|---|---:|---:|---:|---:|---|---:|---:|")
    for mode in ["monitor", "adapt"]:
        for sc in scenarios:
            for label, b in bins:
                out = os.path.join(args.out, f"{sc}-{mode}-{label}")
                d = fly(b, sc, mode, args.seed, out, args.baseline)
                print(f"| {sc} | {mode} | {label} | {cells(d)} |", flush=True)


if __name__ == "__main__":
    main()
