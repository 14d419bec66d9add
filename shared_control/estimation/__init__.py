"""The online multi-rate estimator: sources publish their latest pose, a fixed-rate block compounds them."""

from shared_control.clock import CLOCK_HZ
from shared_control.estimation.estimator import ChainEstimator, Estimate, LinkSpec
from shared_control.estimation.sources import Flag, Sample, Source

__all__ = ["CLOCK_HZ", "ChainEstimator", "Estimate", "Flag", "LinkSpec", "Sample", "Source"]
