"""CMA-ES's default strategy parameters (Hansen's tutorial, 2016) for one dimension and population.

The static numbers of a search distribution of :mod:`rfqd_jax.qd.cma_es`: hashable, so that
they are a jit static argument.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class CMAHyperparameters:
    """Default strategy parameters of Hansen's tutorial for dimension n and population lambda.

    Attributes:
        dim: n, the genotype dimension.
        population: lambda, samples per generation.
        sigma0: step size at every (re)start.
        weights: (mu,) positive recombination weights, decreasing, summing to 1.
        mu_eff: variance-effective selection mass 1 / sum(w^2).
        c_sigma: learning rate of the step-size path.
        d_sigma: step-size damping.
        c_c: learning rate of the rank-one path.
        c_1: rank-one learning rate.
        c_mu: rank-mu learning rate.
        chi_n: E||N(0, I_n)||.
    """

    dim: int
    population: int
    sigma0: float
    weights: tuple[float, ...]
    mu_eff: float
    c_sigma: float
    d_sigma: float
    c_c: float
    c_1: float
    c_mu: float
    chi_n: float

    @property
    def mu(self) -> int:
        """Number of parents."""
        return len(self.weights)


def cma_hyperparameters(dim: int, population: int, sigma0: float) -> CMAHyperparameters:
    """Default CMA-ES parameters for n = ``dim``, lambda = ``population`` (>= 2)."""
    if population < 2:
        raise ValueError(f"CMA-ES needs a population of at least 2, got {population}")
    mu = population // 2
    raw = [math.log((population + 1) / 2) - math.log(i + 1) for i in range(mu)]
    weights = tuple(w / sum(raw) for w in raw)
    mu_eff = 1.0 / sum(w * w for w in weights)
    n = float(dim)
    c_sigma = (mu_eff + 2) / (n + mu_eff + 5)
    c_1 = 2 / ((n + 1.3) ** 2 + mu_eff)
    return CMAHyperparameters(
        dim=dim,
        population=population,
        sigma0=sigma0,
        weights=weights,
        mu_eff=mu_eff,
        c_sigma=c_sigma,
        d_sigma=1 + 2 * max(0.0, math.sqrt((mu_eff - 1) / (n + 1)) - 1) + c_sigma,
        c_c=(4 + mu_eff / n) / (n + 4 + 2 * mu_eff / n),
        c_1=c_1,
        c_mu=min(1 - c_1, 2 * (mu_eff - 2 + 1 / mu_eff) / ((n + 2) ** 2 + mu_eff)),
        chi_n=math.sqrt(n) * (1 - 1 / (4 * n) + 1 / (21 * n * n)),
    )
