#!/usr/bin/env bash
# The paper's question on the flexible model: Sobol indices (and DGSM from the exact
# gradients) of the MLRF and of the frame-bending frequency over the Table III inputs plus EI,
# the rigid model's MLRF over the same Table III inputs beside them, the exact gradients at the
# calibrated design, and the comparison table compare.md (compare.py). Run from anywhere:
#   N=1024 nice -n 10 bash experiments/flexframe/study.sh
set -euo pipefail
cd "$(dirname "$0")/../.."
E=experiments/flexframe
N=${N:-1024}
EI=$(python3 -c "import json; print(json.load(open('$E/calibration.json'))['update_cli']['parameters'][0]['estimate'])")
jaxvib sensitivity --n "$N" --out "$E/sens_rigid" > "$E/sens_rigid.txt" 2>&1
jaxvib sensitivity data/flexframe_study.toml --n "$N" --out "$E/sens_mlrf" > "$E/sens_mlrf.txt" 2>&1
jaxvib sensitivity "$E/bending_study.toml" --n "$N" --out "$E/sens_bending" > "$E/sens_bending.txt" 2>&1
jaxvib gradient --top 12 --fd --json > "$E/gradient_rigid.json"
jaxvib gradient --model flexframe --set "EI_Tg=$EI" --top 12 --fd --json > "$E/gradient_mlrf.json"
jaxvib gradient --model flexframe --rule frame-bending --set "EI_Tg=$EI" --top 12 --fd --json \
  > "$E/gradient_bending.json"
python3 "$E/compare.py"
