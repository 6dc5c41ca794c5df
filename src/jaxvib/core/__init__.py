"""The physics of one design, bottom to top: M and K as Hessians of a model's energies
(``assemble.py``), the generalized eigenproblem and the mass verdict (``modal.py``), the MLRF
rules' grammar (``mlrf.py``, no JAX) and a rule applied to a solved design (``selection.py``).
The batch machinery over it lives in :mod:`jaxvib.evaluate`."""
