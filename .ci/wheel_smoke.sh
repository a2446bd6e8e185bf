#!/usr/bin/env bash
# The one abi3 wheel: built with maturin, installed in fresh virtual environments
# (this Python, and any other CPython >= 3.10 found on the machine) away from the
# source tree, and used there: fit, save, load through tme.runtime, predict, pickle.
# Called by the README test command (so by .ci/run).
set -euo pipefail
cd "$(dirname "$0")/.."
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
maturin build --release --quiet -o "$work/wheels"
wheel=$(ls "$work"/wheels/*.whl)
case "$(basename "$wheel")" in
    *-cp310-abi3-*) ;;
    *) echo "wheel_smoke: expected one cp310-abi3 wheel, found $(basename "$wheel")" >&2
       exit 1 ;;
esac
pythons=("$(command -v python3)")
for v in 3.10 3.12 3.13; do
    # a pyenv shim exists for every version but runs only the selected ones
    for p in "$HOME"/.pyenv/versions/"$v".*/bin/python3 "$(command -v "python$v" || true)"; do
        if [ -x "$p" ] && "$p" -c 'import venv' 2>/dev/null; then
            pythons+=("$p")
            break
        fi
    done
done
for py in "${pythons[@]}"; do
    venv="$work/venv-$("$py" -c 'import sys; print("%d.%d" % sys.version_info[:2])')"
    "$py" -m venv "$venv"
    "$venv/bin/pip" install --quiet --disable-pip-version-check "$wheel"
    (cd "$work" && "$venv/bin/python" - "$wheel" <<'PY'
import pickle
import sys
import tempfile
from pathlib import Path

import numpy as np
import tme
import tme.runtime

site = Path(tme.__file__).resolve()
assert "site-packages" in site.parts, f"tme imported from {site}, not the wheel"
rng = np.random.default_rng(0)
X = rng.normal(size=(120, 4, 5))
y = X[:, 0, 0] - 2 * X[:, 3, 4]
est = tme.TensorRidge(rank=2).fit(X, y)
path = est.save(Path(tempfile.mkdtemp()) / "m.tme")
p = tme.runtime.load(path)
assert np.allclose(p.predict(X)[:, 0], est.predict(X), rtol=1e-12, atol=1e-12)
q = pickle.loads(pickle.dumps(p))
assert np.array_equal(q.predict(X), p.predict(X))
print(f"wheel_smoke: Python {sys.version.split()[0]}: {Path(sys.argv[1]).name} OK")
PY
    )
done
