#!/usr/bin/env bash
# Real output of the gradient-based analyses on the built-in default study (preset
# "longitudinal", formulation "absolute"); the README quotes these files.
set -euo pipefail
cd "$(dirname "$0")"
out=../../runs/analyses
mkdir -p "$out"
jaxvib modes -f absolute > modes_absolute.txt
jaxvib run --out "$out/default" --no-progress > run_default.txt 2>&1
jaxvib analyse "$out/default" --out "$out/default_analysis" > analyse_default.txt 2>&1
jaxvib reliability --out "$out/reliability" > reliability_default.txt 2>&1
jaxvib optimise -d zeta_fp -d zeta_rp -d m_dv -d m_rp --out "$out/robust" > optimise_default.txt 2>&1
jaxvib update -t longitudinal=10.86 --each --out "$out/update_l" > update_longitudinal.txt 2>&1 || true
jaxvib update -t paper-number=10.86 --each --out "$out/update_p" > update_paper_number.txt 2>&1
jaxvib update -t paper-number=9.94 --each --out "$out/update_p994" > update_paper_number_994.txt 2>&1
