#!/usr/bin/env bash
# CI step: the `infotwin metrics` CLI against scipy and scikit-learn (scripts/reference_check.py).
#
# Uses the system python3 when numpy, scipy and scikit-learn import there. Otherwise it creates
# a virtual environment in "${CARGO_TARGET_DIR:-target}/ci-venv" (reused by later runs) and
# installs them into it with pip from its default package index, the way cargo fetches crates.
# The step fails if the environment cannot be made, the install fails, or the check fails; it
# never skips. Run from anywhere: `bash scripts/ci_reference_check.sh`.
set -euo pipefail
cd "$(dirname "$0")/.."

target="${CARGO_TARGET_DIR:-target}"
have() { "$1" -c "import numpy, scipy, sklearn" 2>/dev/null; }

if have python3; then
  py=python3
  echo "numpy, scipy, scikit-learn: system python3"
else
  venv="$target/ci-venv"
  if ! "$venv/bin/python" -c "" 2>/dev/null; then
    echo "creating virtual environment $venv"
    python3 -m venv --clear "$venv"
  fi
  py="$venv/bin/python"
  if ! have "$py"; then
    echo "installing numpy, scipy, scikit-learn into $venv"
    "$py" -m pip install --quiet --disable-pip-version-check numpy scipy scikit-learn
  fi
  # the install must have produced importable packages (prints the error if not)
  "$py" -c "import numpy, scipy, sklearn"
  echo "numpy, scipy, scikit-learn: $venv"
fi
"$py" -c "import numpy, scipy, sklearn; print('numpy', numpy.__version__, 'scipy', scipy.__version__, 'scikit-learn', sklearn.__version__)"

cargo build --release --features cli --bin infotwin

# Every comparison is printed to the log; the console gets the failures and the verdict.
log="$target/reference_check.log"
status=0
"$py" scripts/reference_check.py --bin "$target/release/infotwin" >"$log" 2>&1 || status=$?
grep -v '^ok ' "$log" || true
if [ "$status" -ne 0 ]; then
  echo "reference check failed (exit $status); full output in $log"
  exit "$status"
fi
