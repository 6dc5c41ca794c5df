#!/usr/bin/env bash
# Regenerate experiments/table3/ and the raw outputs behind experiments/sensitivity/NOTES.md
# under the model's CURRENT defaults (preset and formulation are read from the model, never
# written here). Run from the repository root: bash experiments/sensitivity/regenerate.sh
# NOTES.md itself is hand-written from these outputs: update its numbers and reading after
# a run (the script prints where each output went). Takes ~10 min on 2 CPU cores.
set -euo pipefail
cd "$(dirname "$0")/../.."
S=experiments/sensitivity
python3 - <<'PY'
from jaxvib.models import HOWITZER as m
print(f"howitzer defaults: preset {m.default_preset} = {m.presets[m.default_preset].rule}, "
      f"formulation {m.formulation}")
PY
python3 experiments/table3/run.py | tee experiments/table3/run.txt
# 1. the default study (rule and formulation from data/howitzer_study.toml), N = 4096
jaxvib sensitivity --out "$S/default" > "$S/default_run.txt" 2>&1
# ... grown to a 0.01 CI half-width target (or N = 32768)
jaxvib sensitivity --target-halfwidth 0.01 --max-n 32768 --out "$S/default_h001" \
  > "$S/default_h001_run.txt" 2>&1
# ... with the mixed rows dropped, to show what leaving them out does
jaxvib sensitivity --n 32768 --drop-mixed --out "$S/default_drop_mixed" \
  > "$S/default_drop_mixed_run.txt" 2>&1
# the default MLRF at the appendix design: gradient, FD check, tornado chart
jaxvib gradient --top 8 --fd --tornado "$S/tornado_appendix.png" > "$S/gradient_appendix.txt" 2>&1
# 2., 3. the same variables with the rules lowest and share:ph_Tg>=0.3
jaxvib sensitivity "$S/table3_lowest.toml" --out "$S/table3_lowest" > "$S/table3_lowest_run.txt" 2>&1
jaxvib sensitivity "$S/table3_tg_pitch.toml" --out "$S/table3_tg_pitch" \
  > "$S/table3_tg_pitch_run.txt" 2>&1
for f in default_run default_h001_run default_drop_mixed_run gradient_appendix table3_lowest_run table3_tg_pitch_run; do
  echo "== $S/$f.txt"; cat "$S/$f.txt"
done
