#!/usr/bin/env bash
# Opt-in check of `mv-bench export --format lerobot` by LeRobot itself (not part of CI).
#
#   scripts/check_lerobot_export.sh DATASET.hdf5 [DATASET.hdf5 ...]
#
# Exports each dataset with mv_bench's Python into a fresh folder, then loads it with
# LeRobot's LeRobotDataset (offline: HF_HUB_OFFLINE=1) in a separate Python 3.12 venv and
# compares every frame with the HDF5 (scripts/check_lerobot_export.py).
#
# Environment:
#   MV_PYTHON      the Python that has mv_bench (default: python)
#   LEROBOT_PY     a Python >= 3.12 to build the venv from (default: pyenv's newest 3.12)
#   LEROBOT_VENV   the venv (default ~/.cache/mv_bench/lerobot-venv; made once, reused;
#                  its first build downloads torch and more, several GB)
#   LEROBOT_SPEC   what to install (default "lerobot[dataset]==0.7.1")
#   EXPORT_ROOT    where the exports go (default: a new temporary folder)
set -euo pipefail
[ $# -ge 1 ] || { echo "usage: $0 DATASET.hdf5 [DATASET.hdf5 ...]" >&2; exit 2; }
here="$(cd "$(dirname "$0")" && pwd)"
MV_PYTHON="${MV_PYTHON:-python}"
LEROBOT_VENV="${LEROBOT_VENV:-$HOME/.cache/mv_bench/lerobot-venv}"
LEROBOT_SPEC="${LEROBOT_SPEC:-lerobot[dataset]==0.7.1}"
if [ ! -x "$LEROBOT_VENV/bin/python" ]; then
  if [ -z "${LEROBOT_PY:-}" ]; then
    LEROBOT_PY="$(ls -d "$HOME"/.pyenv/versions/3.12* 2>/dev/null | sort -V | tail -1)/bin/python"
  fi
  [ -x "$LEROBOT_PY" ] || { echo "error: no Python 3.12 found; set LEROBOT_PY" >&2; exit 2; }
  echo "making $LEROBOT_VENV with $LEROBOT_PY and $LEROBOT_SPEC"
  "$LEROBOT_PY" -m venv "$LEROBOT_VENV"
fi
"$LEROBOT_VENV/bin/python" -m pip install -q "$LEROBOT_SPEC" h5py
"$LEROBOT_VENV/bin/python" -c "import importlib.metadata as m; print('lerobot', m.version('lerobot'), 'torch', m.version('torch'), 'av', m.version('av'), 'datasets', m.version('datasets'))"
export HF_HUB_OFFLINE=1
EXPORT_ROOT="${EXPORT_ROOT:-$(mktemp -d)}"
status=0
for dataset in "$@"; do
  out="$EXPORT_ROOT/$(basename "${dataset%.hdf5}")"
  "$MV_PYTHON" -m mv_bench.cli export "$dataset" --format lerobot --out "$out" --no-progress
  if "$LEROBOT_VENV/bin/python" "$here/check_lerobot_export.py" --export "$out" --hdf5 "$dataset"; then
    echo "PASS $dataset"
  else
    echo "FAIL $dataset"; status=1
  fi
done
exit $status
