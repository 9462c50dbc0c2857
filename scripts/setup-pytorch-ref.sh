#!/usr/bin/env bash
# Creates python/.venv with the PyTorch reference's requirements (python/requirements.txt)
# from the package registry pip is configured for. Only the side-by-side benchmarks
# (`lsdppo bench train|infer --against-pytorch`) and the parity check need it; building and
# testing the Rust workspace do not. Usage: scripts/setup-pytorch-ref.sh [PYTHON]
set -euo pipefail
here="$(cd "$(dirname "$0")/.." && pwd)"
py="${1:-python3}"
venv="$here/python/.venv"
if [ ! -x "$venv/bin/python" ]; then
  "$py" -m venv "$venv"
fi
"$venv/bin/python" -m pip install --upgrade pip >/dev/null
"$venv/bin/python" -m pip install -r "$here/python/requirements.txt"
"$venv/bin/python" -c 'import torch, safetensors; print("torch", torch.__version__, "threads", torch.get_num_threads())'
echo "ready: $venv/bin/python -m lsdppo_ref.bench --help (run from $here/python)"
