#!/usr/bin/env python3
"""Post-fault RMSE of the adaptation policies on TUNING seeds (never the test seeds 1-50 or
1001-1050): the fixed MPC, the paper's laws on their own triggers and on any alarm, the
cause-routed policy and the always-on offset-free MPC, per scenario at severity 1, plus
nominal runs (the no-harm check: every policy within 2 % of the fixed MPC).

    cargo build --release --all-features --example uav --example cstr
    python3 scripts/adapt_tuning.py --plant uav  [--seeds 90001-90005] [--jobs 2]
    python3 scripts/adapt_tuning.py --plant cstr [--seeds 90001-90005] [--jobs 2]

Runs target/release/examples/<plant> into out/adapt-tuning/<plant>/<scenario>/<mode>/seed<N>/
(each run's summary.json) and prints one markdown table: mean post-fault RMSE over the seeds
(whole-run RMSE for nominal), its change against the fixed MPC, and the number of diverged
runs. The twin is the example's fitted one (out/<plant>/fitted_twin.json, fitted on the first
run if missing).
"""
import argparse
import concurrent.futures
import json
import os
import subprocess

MODES = {
    "fixed": ["--twin", "off"],
    "paper": ["--twin", "adapt", "--policy", "paper"],
    "paper-any-alarm": ["--twin", "adapt", "--policy", "paper-any-alarm"],
    "cause-routed": ["--twin", "adapt", "--policy", "cause-routed"],
    "offset-free": ["--twin", "off", "--offset-free"],
}
SCENARIOS = {
    "uav": ["nominal", "payload", "motor-fault", "battery-sag", "sensor-degradation", "wind-gust"],
    "cstr": ["nominal", "catalyst-decay", "fouling", "feed-temp", "feed-conc"],
}


def seeds(spec):
    lo, _, hi = spec.partition("-")
    lo, hi = int(lo), int(hi or lo)
    s = list(range(lo, hi + 1))
    bad = [x for x in s if 1 <= x <= 50 or 1001 <= x <= 1050]
    if bad:
        raise SystemExit(f"seeds {bad} are test seeds: use tuning seeds (e.g. 90001-90005)")
    return s


def run(binary, plant, sc, mode, seed, out_root):
    out = os.path.join(out_root, plant, sc, mode, f"seed{seed}")
    summary = os.path.join(out, "summary.json")
    if not os.path.exists(summary):
        cmd = [binary, "--scenario", sc, "--seed", str(seed), "--quiet", "--out", out] + MODES[mode]
        subprocess.run(cmd, check=True)
    with open(summary) as f:
        return json.load(f)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--plant", choices=sorted(SCENARIOS), required=True)
    ap.add_argument("--seeds", default="90001-90005")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--out", default="out/adapt-tuning")
    ap.add_argument("--scenarios", default=None, help="comma-separated subset")
    args = ap.parse_args()
    binary = f"target/release/examples/{args.plant}"
    scs = args.scenarios.split(",") if args.scenarios else SCENARIOS[args.plant]
    ss = seeds(args.seeds)
    # the first run fits the twin if needed: run one adapting run alone first
    run(binary, args.plant, scs[0], "paper", ss[0], args.out)
    jobs = [(sc, m, s) for sc in scs for m in MODES for s in ss]
    with concurrent.futures.ThreadPoolExecutor(args.jobs) as ex:
        res = list(ex.map(lambda j: run(binary, args.plant, *j, args.out), jobs))
    table = {}
    for (sc, m, s), r in zip(jobs, res):
        table.setdefault((sc, m), []).append(r)
    print(f"{args.plant}, seeds {args.seeds}, severity 1: mean RMSE after the fault "
          f"(whole run for nominal), change vs fixed, diverged runs")
    print()
    print("| scenario | " + " | ".join(MODES) + " |")
    print("|---|" + "---|" * len(MODES))
    for sc in scs:
        cells = []
        base = None
        for m in MODES:
            rs = table[(sc, m)]
            key = "rmse_tracking" if sc == "nominal" else "rmse_tracking_after_fault"
            vals = [r[key] for r in rs if r.get(key) is not None and not r["diverged"]]
            div = sum(r["diverged"] for r in rs)
            mean = sum(vals) / len(vals) if vals else float("nan")
            if m == "fixed":
                base = mean
                cells.append(f"{mean:.4g}" + (f" ({div} div)" if div else ""))
            else:
                ch = 100.0 * (mean / base - 1.0) if base else float("nan")
                cells.append(f"{mean:.4g} ({ch:+.1f} %)" + (f", {div} div" if div else ""))
        print(f"| {sc} | " + " | ".join(cells) + " |")
    # sampling-time adaptations recorded (eq. 11)
    ts = sum(
        1
        for rs in table.values()
        for r in rs
        for a in r.get("adaptations", [])
        if a.get("parameter") == "sampling_time_s"
    )
    print()
    print(f"sampling_time_s adaptations recorded over all runs: {ts}")


if __name__ == "__main__":
    main()
