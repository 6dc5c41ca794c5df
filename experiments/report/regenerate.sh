#!/usr/bin/env bash
# The HTML report of the built-in default study with its sensitivity and reliability analyses
# (issue 26, Deliver 3), and a screenshot of it in headless Chromium at 1280 px.
# Commands as a new user types them; each analysis writes beside the run, in
# DIR_analyses/<command>/ with its record.json, where `jaxvib report` finds it (--out is
# given so that the script does not depend on the commands' default folders).
# Committed: report.html, report.png and the commands' text output (*.txt). The run and
# the analyses (minutes on 2 cores) stay in ../../runs/report, outside the repository.
set -euo pipefail
cd "$(dirname "$0")"
out=../../runs/report
run="$out/default"
mkdir -p "$out"
jaxvib run --out "$run" --no-progress > run.txt 2>&1
jaxvib sensitivity --out "${run}_analyses/sensitivity" > sensitivity.txt 2>&1
jaxvib reliability --out "${run}_analyses/reliability" > reliability.txt 2>&1
jaxvib report "$run" --below 0.3 --out report.html > report.txt 2>&1
python screenshot.py report.html report.png > screenshot.txt 2>&1
