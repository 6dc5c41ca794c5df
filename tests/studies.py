"""Study-file pieces several test modules share."""

# Three inputs of the howitzer over Table III's stiffness and cab-mass ranges: the cheap study
# the driver, pool and Dask tests run (each adds its own [study] and [outputs] tables).
THREE_INPUTS = """\
[vary.K_S]
same = ["K_SM", "K_SB"]
distribution = "uniform"
low = 5.0e3
high = 5.0e5
[vary.K_t]
distribution = "uniform"
low = 5.0e3
high = 5.0e5
[vary.m_dv]
distribution = "uniform"
low = 500.0
high = 1500.0
"""
