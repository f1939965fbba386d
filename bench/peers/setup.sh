#!/usr/bin/env bash
# Create bench/.peers, the venv in which bench/peers/run_peers.py runs the peer IK solvers
# (roboticstoolbox-python, pytorch_kinematics), kept apart from the jaxkin venv.
#
# Usage: bash bench/peers/setup.sh        (from anywhere; idempotent: skips when installed)
#        PEERS_FORCE=1 bash bench/peers/setup.sh   (rebuild from scratch)
#
# torch: only 2.13.0 is allowed, and it is installed first, offline, from a local wheel
# (find-links dir, /opt/wheels here): any other torch build would download several GB.
set -euo pipefail

here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
venv="$(cd "$here/.." && pwd)/.peers"
cons="$here/constraints.txt"
stamp="$venv/.installed"
want="$(sha256sum "$cons" | cut -d' ' -f1)"
py="$venv/bin/python"

check() {
    "$py" - <<'PY'
import importlib.metadata as md
import pytorch_kinematics, roboticstoolbox, scipy, torch  # noqa: F401
assert torch.__version__.startswith("2.13.0"), torch.__version__
print("peers venv ok:", ", ".join(
    f"{p} {md.version(p)}"
    for p in ("torch", "pytorch_kinematics", "roboticstoolbox-python", "numpy", "scipy")))
PY
}

if [[ "${PEERS_FORCE:-0}" != 1 && -x "$py" && -f "$stamp" && "$(cat "$stamp")" == "$want" ]]; then
    if check; then
        echo "bench/.peers already installed; skipping (PEERS_FORCE=1 to rebuild)"
        exit 0
    fi
fi

wheel=""
for d in ${PIP_FIND_LINKS:-} /opt/wheels; do
    for f in "$d"/torch-2.13.0*-cp311-*.whl; do
        [[ -f "$f" ]] && wheel="$f" && break 2
    done
done
if [[ -z "$wheel" ]]; then
    echo "setup.sh: no local torch-2.13.0 cp311 wheel found (looked in \$PIP_FIND_LINKS and" \
        "/opt/wheels); refusing to let pip download torch (several GB)." >&2
    exit 1
fi

start=$(date +%s)
rm -rf "$venv"
python3.11 -m venv "$venv"
log="$venv/pip-install.log"
# torch alone, offline, from the local wheel; then the rest against the pinned versions.
"$py" -m pip install --no-index --no-deps "$wheel" 2>&1 | tee "$log"
(cd "$here" && "$py" -m pip install -c constraints.txt numpy scipy torch==2.13.0 \
    pytorch-kinematics roboticstoolbox-python setuptools) 2>&1 | tee -a "$log"
if grep -Eiq "Downloading torch-|Collecting torch([^-_a-z]|$)" "$log"; then
    echo "setup.sh: pip tried to fetch torch from an index; see $log" >&2
    exit 1
fi
check
echo "$want" > "$stamp"
echo "bench/.peers installed in $(( $(date +%s) - start )) s"
