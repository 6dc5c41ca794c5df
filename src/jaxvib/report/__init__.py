"""Figures and markdown reports: everything jaxvib draws or writes for a person to read.

One module per report (``table3``: the Table III REPORT.md and Fig. 4; ``tornado``: the
elasticity tornado chart; ``sensitivity``: the Sobol/DGSM and local-sensitivity tables and the
sensitivity Parquet file; ``markdown``: GitHub tables). The report layer may import
``jaxvib.analysis``; analysis never imports it. Nothing is re-exported here, so a new report
module needs no change to this file: import it by its full name.
"""
