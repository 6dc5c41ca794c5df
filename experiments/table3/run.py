"""Regenerate everything under experiments/table3/ (same as ``jaxvib table3``).

Usage: python experiments/table3/run.py [extra jaxvib table3 options]
"""

import sys
from pathlib import Path

from jaxvib.cli import app

HERE = Path(__file__).resolve().parent

if __name__ == "__main__":
    args = ["table3", "--out", str(HERE), *sys.argv[1:]]
    app(args)
