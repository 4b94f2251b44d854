#!/usr/bin/env python3
"""Side-by-side cost of one window update: infotwin's streaming push against recomputing the
window with pyinform and with scipy, on the same stream of (s, a, s') symbols, in one run.

For each window length W, every update slides the window by one triple and produces psi,
asymmetry and memory (psi = I(S,A;S'), asymmetry = I(A;S') - I(S;A), memory = I(S;S'), bits):

* ``pyinform/psi``      - ``pyinform.mutual_info`` of the window's (S,A) and S' (psi only);
* ``pyinform/metrics``  - the four ``mutual_info`` calls psi, asymmetry and memory need;
* ``scipy/metrics``     - the window's seven histograms (``numpy.bincount``) and
  ``scipy.stats.entropy`` of each, combined into psi, asymmetry and memory;
* ``numpy/metrics``     - the same seven histograms with the plug-in entropy written directly
  in numpy (``-sum(p log2 p)``): recomputation without scipy's per-call overhead;
* ``infotwin/metrics``  - ``WindowedEntropies::push`` plus ``metrics`` per update, timed inside
  the release binary ``examples/stream_push`` (reads the same stream from a file).

The peers are timed over the first ``--peer-updates`` windows (they recompute everything, so
a short run suffices), the crate over the whole stream. The final window's metrics of each
implementation are compared (they must agree to 1e-9 bits).

Setup (once)::

    python3 -m venv target/peer-venv
    target/peer-venv/bin/pip install pyinform numpy scipy
    cargo build --release --example stream_push

Run::

    target/peer-venv/bin/python scripts/peer_bench.py [--bins 16] [--windows 256 1024]
        [--updates 2000000] [--peer-updates 2000] [--seed 1] [--json out.json]
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

import numpy as np
import scipy
import scipy.stats

try:
    import pyinform
    from pyinform import mutual_info

    PYINFORM_ERROR = None
except Exception as e:  # the package ships a C library; report if it does not load
    PYINFORM_ERROR = f"{type(e).__name__}: {e}"


def entropy_scipy(codes, size):
    return scipy.stats.entropy(np.bincount(codes, minlength=size), base=2)


def entropy_numpy(codes, size):
    c = np.bincount(codes, minlength=size)
    p = c[c > 0] / len(codes)
    return float(-(p * np.log2(p)).sum())


def metrics_hist(s, a, sn, bins, h):
    """psi, asymmetry, memory of one window from the seven histograms, entropies by h."""
    n2, n3 = bins * bins, bins * bins * bins

    h_s, h_a, h_sn = h(s, bins), h(a, bins), h(sn, bins)
    sa = s * bins + a
    h_sa = h(sa, n2)
    h_asn = h(a * bins + sn, n2)
    h_ssn = h(s * bins + sn, n2)
    h_sasn = h(sa * bins + sn, n3)
    psi = h_sa + h_sn - h_sasn
    asym = (h_a + h_sn - h_asn) - (h_s + h_a - h_sa)
    memory = h_s + h_sn - h_ssn
    return psi, asym, memory


def metrics_pyinform(s, a, sn, bins):
    """psi, asymmetry, memory of one window from four pyinform mutual informations."""
    psi = mutual_info(s * bins + a, sn)
    asym = mutual_info(a, sn) - mutual_info(s, a)
    memory = mutual_info(s, sn)
    return psi, asym, memory


def time_per_window(fn, s, a, sn, w, updates):
    """Mean ns of fn over the windows [t, t + w) for t = 1 .. updates (a sliding window)."""
    acc = 0.0
    t0 = time.perf_counter_ns()
    for t in range(1, updates + 1):
        acc += fn(s[t : t + w], a[t : t + w], sn[t : t + w])
    dt = time.perf_counter_ns() - t0
    return dt / updates, acc


def run_crate(binary, path, bins, w):
    out = subprocess.run(
        [binary, "--bins", str(bins), "--window", str(w), "--input", path],
        check=True,
        capture_output=True,
        text=True,
    ).stdout
    return json.loads(out.strip().splitlines()[-1])


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--bins", type=int, default=16)
    ap.add_argument("--windows", type=int, nargs="+", default=[256, 1024])
    ap.add_argument("--updates", type=int, default=2_000_000, help="triples in the stream")
    ap.add_argument("--peer-updates", type=int, default=2_000, help="windows timed per peer")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--bin", default="target/release/examples/stream_push")
    ap.add_argument("--json", help="also write the results to this file")
    args = ap.parse_args()

    if not os.path.exists(args.bin):
        sys.exit(f"{args.bin} not found: run `cargo build --release --example stream_push`")
    if args.updates < max(args.windows) + args.peer_updates + 1:
        sys.exit("--updates must exceed the longest window plus --peer-updates")
    rng = np.random.default_rng(args.seed)
    stream = rng.integers(0, args.bins, size=(args.updates, 3), dtype=np.int64)
    s, a, sn = (np.ascontiguousarray(stream[:, i]) for i in range(3))

    versions = {"python": sys.version.split()[0], "numpy": np.__version__, "scipy": scipy.__version__}
    if PYINFORM_ERROR is None:
        try:
            from importlib.metadata import version

            versions["pyinform"] = version("pyinform")
        except Exception:
            versions["pyinform"] = getattr(pyinform, "__version__", "installed")
    print("versions:", json.dumps(versions))
    if PYINFORM_ERROR is not None:
        print(f"pyinform unavailable: {PYINFORM_ERROR}")

    results = []
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "triples.u32")
        stream.astype("<u4").tofile(path)
        for w in args.windows:
            row = {"bins": args.bins, "window": w}
            crate = run_crate(args.bin, path, args.bins, w)
            row["infotwin_ns"] = crate["ns_per_update"]
            row["infotwin_updates"] = crate["updates"]
            last = slice(args.updates - w, args.updates)
            final = {"infotwin": (crate["final_psi"], crate["final_asymmetry"], crate["final_memory"])}

            b = args.bins
            for name, h in [("scipy", entropy_scipy), ("numpy", entropy_numpy)]:
                row[f"{name}_ns"], _ = time_per_window(
                    lambda x, y, z: metrics_hist(x, y, z, b, h)[0], s, a, sn, w, args.peer_updates
                )
                final[name] = metrics_hist(s[last], a[last], sn[last], b, h)
            if PYINFORM_ERROR is None:
                row["pyinform_psi_ns"], _ = time_per_window(
                    lambda x, y, z: mutual_info(x * b + y, z), s, a, sn, w, args.peer_updates
                )
                row["pyinform_ns"], _ = time_per_window(
                    lambda x, y, z: metrics_pyinform(x, y, z, b)[0], s, a, sn, w, args.peer_updates
                )
                final["pyinform"] = metrics_pyinform(s[last], a[last], sn[last], b)
            worst = max(
                abs(x - y) for v in final.values() for x, y in zip(v, final["infotwin"])
            )
            row["final_window_max_diff_bits"] = worst
            row["final_psi"] = {k: v[0] for k, v in final.items()}
            results.append(row)

    print()
    print(f"{'W':>5} {'implementation':<18} {'ns/update':>12} {'/ infotwin':>11}")
    for r in results:
        base = r["infotwin_ns"]
        lines = [("infotwin/metrics", base)]
        if "pyinform_ns" in r:
            lines += [("pyinform/psi", r["pyinform_psi_ns"]), ("pyinform/metrics", r["pyinform_ns"])]
        lines += [("scipy/metrics", r["scipy_ns"]), ("numpy/metrics", r["numpy_ns"])]
        for name, ns in lines:
            print(f"{r['window']:>5} {name:<18} {ns:>12.1f} {ns / base:>10.0f}x")
        print(f"      final window: largest |difference| from infotwin {r['final_window_max_diff_bits']:.2e} bits")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"versions": versions, "results": results}, f, indent=2)
    bad = [r for r in results if not r["final_window_max_diff_bits"] < 1e-9]
    if bad:
        sys.exit("implementations disagree on the final window")


if __name__ == "__main__":
    main()
