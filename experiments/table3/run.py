"""Regenerate everything under experiments/table3/ (same as ``jaxvib table3``).

Usage: python experiments/table3/run.py [extra jaxvib table3 options]
"""

import os
import sys
from pathlib import Path

from jaxvib.cli import app

HERE = Path(__file__).resolve().parent

if __name__ == "__main__":
    # relative, so the outputs that print it carry no path of the machine that made them
    args = ["table3", "--out", os.path.relpath(HERE), *sys.argv[1:]]
    app(args)
