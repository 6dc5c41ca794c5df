"""Exact answers several test modules check the estimators against."""

from __future__ import annotations

import numpy as np
from scipy import integrate, special, stats


def parabola_exact(b0: float, k: float) -> float:
    """P(b0 - u1 + k u2^2 <= 0), u standard normal: E Phi(-(b0 + k T^2)), T ~ N(0, 1), a 1-D
    integral quad gives to about 1e-12 relative (epsrel)."""
    return integrate.quad(
        lambda t: stats.norm.pdf(t) * special.ndtr(-(b0 + k * t * t)),
        -np.inf,
        np.inf,
        epsabs=0,
        epsrel=1e-12,
    )[0]
