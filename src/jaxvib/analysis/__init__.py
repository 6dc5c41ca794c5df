"""The studies: each samples a study's inputs, runs the model and hands the outputs to the
estimators of :mod:`jaxvib.estimators`. Nothing is re-exported here: import a module by its
full name (the user verbs are re-exported by :mod:`jaxvib`).

- ``local``: gradients and elasticities of every parameter at one design, with an FD check.
- ``sweep``: one-at-a-time sweeps of one input.
- ``table3``, ``table3_search``: the paper's Table III re-run and every rule searched.
- ``saltelli``: a Saltelli design from the one sample source, grown to a CI target.
- ``study_sensitivity``: Sobol, DGSM and linear shares of a study's MLRF.
- ``shapley``, ``morris``: Shapley effects and Morris screening of a study's MLRF.
- ``active``, ``given_data``: active subspace, DGSM and given-data indices of a finished run.
- ``reliability`` (a package): P(MLRF below or above F) by MC, FORM, IS, subset simulation,
  NAIS, SORM; its ``problem``, ``transform``, ``hessian``: the study as a
  limit state in standard-normal space, its Nataf map, its exact Hessian.
- ``robust``: robust design of a statistic of the MLRF.
- ``updating``: model updating to target frequencies.
- ``salib_export``: Sobol results as SALib's ``ResultDict``.
"""
