#!/usr/bin/env python3
"""Run every scenario of an example once and print a markdown table of tracking and twin results.

    cargo build --release --example uav
    python3 scripts/uav_table.py [--seed 1] [--twin monitor|adapt] [--policy paper|reident] [--parallel]
    python3 scripts/uav_table.py --bin target/release/examples/cstr --out out/cstr-table ...   # the reactor

Runs target/release/examples/uav (override with --bin) into out/uav-table/<scenario>/ and
reads each summary.json. The first run learns the twin's baseline if out/uav/baseline.json is
missing (about 21 one-minute nominal flights).
"""
import argparse
import json
import os
import subprocess
import sys


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--bin", default="target/release/examples/uav")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--twin", default="monitor")
    ap.add_argument("--policy", default="paper")
    ap.add_argument("--parallel", action="store_true")
    ap.add_argument("--out", default="out/uav-table")
    args = ap.parse_args()
    scenarios = subprocess.run([args.bin, "--list-scenarios"], check=True, capture_output=True, text=True).stdout.split()
    rows = []
    for sc in scenarios:
        out = os.path.join(args.out, f"{sc}-{args.twin}-{args.policy}")
        cmd = [args.bin, "--scenario", sc, "--seed", str(args.seed), "--twin", args.twin, "--quiet", "--out", out]
        if args.twin == "adapt":
            cmd += ["--policy", args.policy]
        if args.parallel:
            cmd.append("--parallel")
        subprocess.run(cmd, check=True)
        with open(os.path.join(out, "summary.json")) as f:
            rows.append(json.load(f))
    print(f"seed {args.seed}, twin {args.twin}" + (f", policy {args.policy}" if args.twin == "adapt" else "") + (", parallel" if args.parallel else ""))
    print()
    u = rows[0]["tracking_units"].split()[0] if rows else "m"
    print(f"| scenario | fault at (s) | RMSE ({u}) | RMSE after fault ({u}) | max ({u}) | diverged | first detection after the fault | delay (s) | detections before the fault | adaptations | MPC solve median (µs) | twin update median (µs) | overhead ratio |")
    print("|---|---:|---:|---:|---:|---|---|---:|---:|---:|---:|---:|---:|")
    for d in rows:
        fault = d["fault_time_s"]
        dets = d["detections"]
        before = [x for x in dets if fault is None or x["time_s"] < fault]
        after = [x for x in dets if fault is not None and x["time_s"] >= fault]
        if after:
            x = after[0]
            first = f"{x['channel']}: {x['metric']} {x['direction']} (z {x['z']:.1f}), {x['cause']}"
            delay = f"{x['time_s'] - fault:.2f}"
        else:
            first, delay = ("none" if fault is not None else "—"), "—"
        raf = d["rmse_tracking_after_fault"]
        print(
            f"| {d['scenario']} | {fault if fault is not None else '—'} | {d['rmse_tracking']:.4f} | "
            f"{raf:.4f} | " if raf is not None else f"| {d['scenario']} | — | {d['rmse_tracking']:.4f} | — | ",
            end="",
        )
        print(
            f"{d['max_tracking_error']:.4f} | {d['diverged']} | {first} | {delay} | {len(before)} | {len(d['adaptations'])} | "
            f"{d['mpc_solve_us']['median']:.0f} | {d['twin_update_us']['median']:.2f} | {d['twin_overhead_ratio']:.4f} |"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
