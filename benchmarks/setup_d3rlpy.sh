#!/usr/bin/env bash
# One command for the d3rlpy side of benchmarks/iql.py and benchmarks/iql_parity.py:
#   bash benchmarks/setup_d3rlpy.sh
# d3rlpy 2.8.1 pins gymnasium==1.0.0 while LeRobot needs >=1.1.1, so it lives in its own venv (.venv-bench,
# git-ignored). d3rlpy goes in with --no-deps plus its real requirements; torch is *shared* with the
# main venv through a .pth entry placed after .venv-bench's own site-packages, so both sides run the same torch.
set -euo pipefail
cd "$(dirname "$0")/.."
UV="${UV:-uv}"
"$UV" venv --quiet --allow-existing --python 3.12 .venv-bench
"$UV" pip install --quiet --python .venv-bench --no-deps "d3rlpy==2.8.1"
# d3rlpy's own requirements (with their dependencies), torch excluded: it comes from the main venv.
"$UV" pip install --quiet --python .venv-bench \
  "gymnasium==1.0.0" "gym>=0.26" "h5py" "tqdm" "click" "typing_extensions" "structlog" "colorama" \
  "dataclasses-json" "scikit-learn" "numpy>=2.0,<2.3"
SITE=".venv-bench/lib/python3.12/site-packages"
MAIN_SITE="$(cd .venv/lib/python3.12/site-packages && pwd)"
echo "$MAIN_SITE" > "$SITE/zz_main_venv.pth"
.venv-bench/bin/python -c "import d3rlpy, torch, gymnasium; print('d3rlpy', d3rlpy.__version__, 'torch', torch.__version__, 'gymnasium', gymnasium.__version__)"
