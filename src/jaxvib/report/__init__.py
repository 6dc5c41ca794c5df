"""Figures and reports: everything jaxvib draws or writes for a person to read. The report
layer may import ``jaxvib.analysis`` and ``jaxvib.estimators``; neither imports it. Nothing is
re-exported here: import a module by its full name.

- ``summary``: a results directory's summary as text lines and a histogram.
- ``record``: the ``record.json`` every analysis writes beside its outputs, read back checked.
- ``html``, ``html_analysis``: ``jaxvib report RUN_DIR``, one self-contained HTML page of a
  run and of the analyses recorded beside it (one section per record).
- ``sensitivity``, ``convergence``, ``sobol_chart``: the Sobol/DGSM and local tables, JSON and
  Parquet; the convergence of a grown design; the Sobol bar chart.
- ``tornado``: the elasticity tornado chart of one design.
- ``shapley``, ``morris``: the Shapley-effect and Morris-screening reports.
- ``active``, ``given_data``: a run's active subspace and given-data indices (``jaxvib analyse``).
- ``reliability`` (a package: ``tables``, ``to_json``, ``files``): the reliability tables and
  figure; its JSON object; everything its command writes (with the record).
- ``robust``, ``updating``: the robust-design and model-updating reports.
- ``sweep``: the text table of a one-at-a-time sweep.
- ``table3``, ``fig4``: the Table III report and REPORT.md; Fig. 4 of the paper.
- ``figure``, ``markdown``, ``table_file``: saving a figure; GitHub markdown tables; a table
  as Parquet or CSV.
"""
