"""Study-file pieces several test modules share: [vary] tables; each test adds its own [study]
and [outputs] tables (the size, seed and outputs it is built on)."""


def _uniform(name: str, low: str, high: str) -> str:
    """The [vary] table of ``name`` uniform over low..high, the numbers written as given."""
    return f'[vary.{name}]\ndistribution = "uniform"\nlow = {low}\nhigh = {high}\n'


# K_t uniform over 1.5e5..3.5e5 N/m (a width of 2e5) about its nominal 2.4e5, and m_t a normal
# of sd 5 kg about its nominal 95.8 kg cut to 80..110: the two inputs of the small sensitivity
# studies, whose closed forms (tests/test_sobol.py, tests/test_morris.py) use these numbers.
K_T_NEAR = _uniform("K_t", "1.5e5", "3.5e5")
M_T = """\
[vary.m_t]
distribution = "truncnormal"
mean = 95.8
sd = 5.0
low = 80.0
high = 110.0
"""
# K_t over 1e5..5e5 N/m, and over 5e4..5e5 (down to a fifth of its nominal 2.4e5); the cab mass
# m_dv over Table III's 500..1500 kg.
K_T_WIDE = _uniform("K_t", "1.0e5", "5.0e5")
K_T_SOFT = _uniform("K_t", "5.0e4", "5.0e5")
M_DV = _uniform("m_dv", "500.0", "1500.0")


def cli_study(n_samples: int, chunk_size: int) -> str:
    """The study file of the CLI sensitivity tests: Sobol over K_t and m_t, seed 7, the paper's
    numbering rule, two frequencies and no gradients; each test module sizes it."""
    head = f"""
[study]
model = "howitzer"
design = "sobol"
n_samples = {n_samples}
seed = 7
chunk_size = {chunk_size}
rule = "paper-number"
[outputs]
n_frequencies = 2
gradients = false
"""
    return head + K_T_NEAR + M_T


def wheel_hop_head(design: str, n_samples: int, seed: int, chunk_size: int) -> str:
    """[study] and [outputs] of a run whose MLRF the checks know in closed form (the wheel hop:
    the paper formulation and numbering rule), four frequencies and their gradients."""
    return f"""
[study]
formulation = "paper"
rule = "paper-number"  # the wheel hop these checks know in closed form
design = "{design}"
n_samples = {n_samples}
seed = {seed}
chunk_size = {chunk_size}
[outputs]
n_frequencies = 4
gradients = true
"""


# Three inputs of the howitzer over Table III's stiffness and cab-mass ranges: the cheap study
# the driver, pool and Dask tests run (each adds its own [study] and [outputs] tables).
THREE_INPUTS = (
    """\
[vary.K_S]
same = ["K_SM", "K_SB"]
distribution = "uniform"
low = 5.0e3
high = 5.0e5
[vary.K_t]
distribution = "uniform"
low = 5.0e3
high = 5.0e5
"""
    + M_DV
)
