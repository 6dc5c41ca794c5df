"""The estimators: pure functions of arrays (and of plain callables where an algorithm needs a
function, a limit state g(u) for FORM, subset simulation and NAIS) that return typed, frozen
results. No model, no study, no JAX: every one runs on data from anywhere. Nothing is
re-exported here: import a module by its full name.

- ``sobol``: Saltelli designs from unit points, Sobol S1, ST, S2 with bootstrap intervals.
- ``sobol_memory``: the memory a Saltelli design needs, refused before allocation.
- ``dgsm``: DGSM, the Sobol-Kucherenko bounds on ST and linear variance shares.
- ``shapley``: Shapley effects of Gaussian-copula inputs (random permutations).
- ``morris``: Morris trajectories, mu, mu*, sigma and their exact-gradient counterparts.
- ``given_data``: first-order indices, Borgonovo's delta and HSIC from any sample.
- ``active``: the active subspace of a function from its gradients.
- ``summary``: MLRF summary statistics by status, quantiles, P(MLRF < x) (Wilson).
- ``reliability`` (a package, its entry points re-exported): ``form`` FORM (iHL-RF),
  importance sampling and inverse FORM; ``sorm`` SORM (Breitung, Tvedt); ``series``
  multi-start FORM and series bounds; ``subset``, ``nais``, ``regions`` subset simulation,
  NAIS and the failure regions their samples cover.
"""
