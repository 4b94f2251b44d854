#!/usr/bin/env python3
"""Check the `infotwin metrics` CLI against an independent implementation (scipy + sklearn).

What a new user would do: generate random data, compute entropies with scipy.stats.entropy and
mutual informations with sklearn.metrics.mutual_info_score, and compare with the CLI's JSON
(plug-in for whole inputs, sliding windows and continuous mode; Miller-Madow for whole inputs,
as scipy's plug-in entropy plus (m - 1) / (2 n ln 2) bits, m occupied cells).

    cargo build --release --features cli --bin infotwin
    python3 scripts/reference_check.py [--bin target/release/infotwin]

Exits 0 when every value agrees to 1e-9 bits, 1 otherwise. Needs numpy, scipy, scikit-learn;
`bash scripts/ci_reference_check.sh` (the .ci/run step) installs them into a virtual environment
when they are missing, builds the CLI and runs this check.
"""
import argparse
import json
import math
import subprocess
import sys
import tempfile

import numpy as np
from scipy.stats import entropy
from sklearn.metrics import mutual_info_score

TOL = 1e-9
LN2 = math.log(2.0)


def h(*cols):
    """Plug-in joint entropy in bits of one or more integer columns (scipy)."""
    keys = np.stack(cols, axis=1)
    _, counts = np.unique(keys, axis=0, return_counts=True)
    return float(entropy(counts, base=2))


def pair_labels(x, y):
    _, lab = np.unique(np.stack([x, y], axis=1), axis=0, return_inverse=True)
    return lab.ravel()


def mi(x, y):
    """Mutual information in bits (sklearn works in nats)."""
    return float(mutual_info_score(x, y)) / LN2


def reference(s, a, sn):
    psi = mi(pair_labels(s, a), sn)
    memory = mi(s, sn)
    asymmetry = mi(a, sn) - mi(s, a)
    hs, ha, hsn = h(s), h(a), h(sn)
    return {
        "n": len(s),
        "h_s": hs,
        "h_a": ha,
        "h_s_next": hsn,
        "h_sa": h(s, a),
        "h_a_s_next": h(a, sn),
        "h_s_s_next": h(s, sn),
        "h_sa_s_next": h(s, a, sn),
        "psi": psi,
        "asymmetry": asymmetry,
        "memory": memory,
        "bipredictability": psi / (hs + ha + hsn) if hs + ha + hsn > 0 else 0.0,
    }


def h_mm(*cols):
    """Miller-Madow joint entropy in bits: plug-in (scipy) + (m - 1) / (2 n ln 2), m occupied
    cells, as the crate defines it (every entropy, marginal or joint, is corrected)."""
    keys = np.stack(cols, axis=1)
    _, counts = np.unique(keys, axis=0, return_counts=True)
    return float(entropy(counts, base=2)) + (len(counts) - 1) / (2 * len(keys) * LN2)


def reference_mm(s, a, sn):
    """The metrics under Miller-Madow: the same combinations of the corrected entropies."""
    e = {
        "h_s": h_mm(s),
        "h_a": h_mm(a),
        "h_s_next": h_mm(sn),
        "h_sa": h_mm(s, a),
        "h_a_s_next": h_mm(a, sn),
        "h_s_s_next": h_mm(s, sn),
        "h_sa_s_next": h_mm(s, a, sn),
    }
    psi = e["h_sa"] + e["h_s_next"] - e["h_sa_s_next"]
    i_a_sn = e["h_a"] + e["h_s_next"] - e["h_a_s_next"]
    i_s_a = e["h_s"] + e["h_a"] - e["h_sa"]
    denom = e["h_s"] + e["h_a"] + e["h_s_next"]
    return {
        "n": len(s),
        **e,
        "psi": psi,
        "asymmetry": i_a_sn - i_s_a,
        "memory": e["h_s"] + e["h_s_next"] - e["h_s_s_next"],
        "bipredictability": psi / denom if denom > 0 else 0.0,
    }


def run_cli(binary, path, extra):
    out = subprocess.run(
        [binary, "metrics", "--input", path, *extra], check=True, capture_output=True, text=True
    )
    return [json.loads(line) for line in out.stdout.splitlines()]


COMPARED = 0


def compare(tag, got, want):
    global COMPARED
    COMPARED += 1
    worst = 0.0
    for k, v in want.items():
        worst = max(worst, abs(got[k] - v))
    ok = worst <= TOL
    print(f"{'ok  ' if ok else 'FAIL'} {tag}: max |cli - reference| = {worst:.3e} bits")
    return ok, worst


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--bin", default="target/release/infotwin")
    ap.add_argument("--seed", type=int, default=2026)
    args = ap.parse_args()
    rng = np.random.default_rng(args.seed)
    all_ok = True
    worst = 0.0
    with tempfile.TemporaryDirectory() as d:
        # symbol mode, several alphabets, whole input and sliding windows
        for n, k in [(500, 2), (2000, 5), (5000, 16), (3000, 40)]:
            s, a = rng.integers(0, k, n), rng.integers(0, k, n)
            # a loop-like dependency so the informations are not all ~0
            sn = np.where(rng.random(n) < 0.6, (s + a) % k, rng.integers(0, k, n))
            path = f"{d}/sym_{n}_{k}.csv"
            with open(path, "w") as f:
                f.write("t,s,a,s_next\n")
                for i in range(n):
                    f.write(f"{i},{s[i]},{a[i]},{sn[i]}\n")
            (whole,) = run_cli(args.bin, path, [])
            ok, w = compare(f"symbols n={n} k={k} whole", whole, reference(s, a, sn))
            all_ok &= ok
            worst = max(worst, w)
            (mm,) = run_cli(args.bin, path, ["--estimator", "miller-madow"])
            ok, w = compare(f"symbols n={n} k={k} whole miller-madow", mm, reference_mm(s, a, sn))
            all_ok &= ok
            worst = max(worst, w)
            win, step = 256, 97
            windows = run_cli(args.bin, path, ["--window", str(win), "--step", str(step)])
            # one report per `step` rows once the window is full: a missing one is a failure
            if len(windows) < (n - win) // step:
                print(f"FAIL symbols n={n} k={k}: only {len(windows)} windows reported")
                all_ok = False
            for obj in windows:
                e = obj["index"] + 1
                ok, w = compare(
                    f"symbols n={n} k={k} window ending {obj['index']}",
                    obj,
                    reference(s[e - win : e], a[e - win : e], sn[e - win : e]),
                )
                all_ok &= ok
                worst = max(worst, w)
        # continuous mode: uniform bins over the observed range, S' = next row's S
        n, bins = 4000, 12
        x = np.cumsum(rng.normal(size=n)) * 0.1
        u = -0.5 * x + rng.normal(size=n) * 0.3
        path = f"{d}/cont.csv"
        with open(path, "w") as f:
            f.write("x,u\n")
            for i in range(n):
                f.write(f"{float(x[i])!r},{float(u[i])!r}\n")

        def binned(v):
            lo, hi = v.min(), v.max()
            return np.minimum(np.floor((v - lo) * (bins / (hi - lo))), bins - 1).astype(int)

        bx, bu = binned(x), binned(u)
        (cont,) = run_cli(args.bin, path, ["--s", "x", "--a", "u", "--bins", str(bins)])
        ok, w = compare("continuous x,u bins=12", cont, reference(bx[:-1], bu[:-1], bx[1:]))
        all_ok &= ok
        worst = max(worst, w)
    print(
        f"{'PASS' if all_ok else 'FAIL'}: {COMPARED} outputs compared, worst difference "
        f"{worst:.3e} bits (tolerance {TOL:g})"
    )
    return 0 if all_ok else 1


if __name__ == "__main__":
    sys.exit(main())
