"""Run a small Monte-Carlo study of the howitzer and read its rows with pandas.

    python examples/run_and_read.py [OUT_DIR]      (default: runs/example_run)

A run directory is a folder of Parquet parts: jaxvib.read_results gives the verified rows
(checksums and study metadata checked); plain pandas (pyarrow) reads the same folder too.
Running it again resumes: nothing is recomputed.
"""

import sys
from pathlib import Path

import pandas as pd

import jaxvib
from jaxvib.status import usable

out = Path(sys.argv[1] if len(sys.argv) > 1 else "runs/example_run")

# The built-in study (the six Table III inputs), made small: 512 samples in two chunks, no
# gradient columns (they cost a reverse pass per sample).
study = jaxvib.default_study().replace(n_samples=512, chunk_size=256, design="mc", gradients=False)
info = jaxvib.run_study(study, out)
print(f"computed {info.computed} chunk(s) in {info.seconds:.1f} s")

rows = jaxvib.read_results(out)  # verified read: a pandas DataFrame, one row per sample
print(rows[["sample_id", "K_t", "m_dv", "mlrf_hz", "status"]].head())

# Plain pandas reads the same folder (pyarrow skips the store's _jaxvib folder).
plain = pd.read_parquet(out)
assert len(plain) == len(rows)

# Statistics over the rows whose MLRF is usable (ok, and mixed: see jaxvib.status).
keep = usable(rows["status"].astype(str))
print(f"{int(keep.sum())} of {len(rows)} rows usable; left out: "
      f"{rows.loc[~keep, 'status'].astype(str).value_counts().to_dict()}")  # fmt: skip
print(rows.loc[keep, "mlrf_hz"].describe())
# the MLRF by tyre stiffness quartile: how much the tyres move it
quartile = pd.qcut(rows.loc[keep, "K_t"], 4)
print(rows.loc[keep].groupby(quartile, observed=True)["mlrf_hz"].mean())
