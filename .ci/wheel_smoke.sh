#!/usr/bin/env bash
# Release check (`make wheel-smoke`; `make test` runs it after the test suite):
#   1. build the sdist and, from it, the wheel (python -m build), check both (twine check --strict)
#      and that the shipped model is in each;
#   2. install the wheel with its dependencies into a fresh venv in a temporary folder outside the
#      repository (CPU torch first, as the Makefile does; pip's cache is reused);
#   3. from a folder outside the repository, run .ci/wheel_smoke.py with that venv: the env API,
#      the baselines, the shipped model, the CLIs.
# PY: the interpreter that builds (default .venv/bin/python; it needs `build` and `twine`).
# KEEP=1 keeps the temporary folder.
set -euo pipefail
REPO="$(cd "$(dirname "$0")/.." && pwd)"
PY="${PY:-$REPO/.venv/bin/python}"
TORCH="${TORCH:-torch==2.13.0}"
WORK="$(mktemp -d "${TMPDIR:-/tmp}/formation_env_wheel.XXXXXX")"
case "$WORK" in "$REPO"/*) echo "wheel_smoke: temporary folder $WORK is inside the repository" >&2; exit 1 ;; esac
if [ "${KEEP:-0}" != 1 ]; then trap 'rm -rf "$WORK"' EXIT; fi
t0=$SECONDS
step() { echo "wheel_smoke [$((SECONDS - t0)) s] $*"; }

step "build sdist and wheel -> $WORK/dist"
if ! "$PY" -m build --outdir "$WORK/dist" "$REPO" > "$WORK/build.log" 2>&1; then
    cat "$WORK/build.log" >&2; exit 1
fi
"$PY" -m twine check --strict "$WORK"/dist/*
"$PY" - "$WORK/dist" <<'EOF'
import sys, tarfile, zipfile
from pathlib import Path
dist = Path(sys.argv[1])
(wheel,), (sdist,) = dist.glob("*.whl"), dist.glob("*.tar.gz")
models = ["ppo_apf_residual.zip", "ppo_apf_residual.json", "ppo_apf_residual.obs_norm.npz"]
in_wheel = set(zipfile.ZipFile(wheel).namelist())
in_sdist = {n.split("/", 1)[1] for n in tarfile.open(sdist).getnames() if "/" in n}
for f in models:
    for what, names in (("wheel", in_wheel), ("sdist", in_sdist)):
        if f"baselines/models/{f}" not in names:
            sys.exit(f"wheel_smoke: baselines/models/{f} is missing from the {what}")
print(f"wheel_smoke: {wheel.name} ({wheel.stat().st_size / 1e6:.2f} MB) and {sdist.name} hold the shipped model")
EOF

step "fresh venv $WORK/venv"
# From a venv's interpreter: a venv of its base, without its packages. No pip of its own: the
# builder's pip installs into it (--python), which saves bootstrapping one.
"$PY" -m venv --without-pip "$WORK/venv"
V="$WORK/venv/bin"
pipv() { "$PY" -m pip --python "$V/python" install -q "$@" 2> >(grep -v "^WARNING: Location" >&2); }
step "install $TORCH (CPU), then the wheel with its train and baselines extras"
pipv "$TORCH"
WHEEL="$(ls "$WORK"/dist/*.whl)"
pipv "${WHEEL}[train,baselines]"
"$PY" -m pip --python "$V/python" check

step "smoke test from $WORK/run"
mkdir -p "$WORK/run"
cp "$REPO/.ci/wheel_smoke.py" "$WORK/run/"
VERSION="$(basename "$WHEEL" | cut -d- -f2)"
inrun() { (cd "$WORK/run" && env -u PYTHONPATH "$V/python" "$@"); }  # the venv's python, outside the repository
inrun wheel_smoke.py --repo "$REPO" --version "$VERSION"
for mod in evaluate train_sb3 reproduce_paper reference_scores; do
    inrun -m "baselines.$mod" --help > /dev/null
done
MODEL="$(inrun -c "import baselines, pathlib; print(pathlib.Path(baselines.__file__).parent / 'models' / 'ppo_apf_residual.zip')")"
inrun -m baselines.evaluate --policy apf --scenario paper_obstacle --episodes 1 --json apf.json --no-progress > /dev/null
inrun -m baselines.evaluate --policy "$MODEL" --scenario paper_obstacle --episodes 1 --json model.json --no-progress \
    > /dev/null
"$V/python" - "$WORK/run" <<'EOF'
import json, sys
from pathlib import Path
for name in ("apf.json", "model.json"):
    data = json.loads(Path(sys.argv[1], name).read_text())
    success = data["summary"]["success"]["mean"]
    if success != 1.0:
        sys.exit(f"wheel_smoke: evaluate --policy ({name}) on paper_obstacle: success {success}, expected 1.0")
print("wheel_smoke: CLIs --help; evaluate (apf and the shipped model, 1 episode of paper_obstacle): success 1.0")
EOF
step "passed"
# A closing line in the form CI counts (any failure above has already stopped the script):
# build and checks, install, API smoke, CLIs' --help, the two evaluations.
echo "wheel_smoke: 5 passed, 0 failed"
