"""Evaluation: success statistics with intervals; closed-loop evaluation and reports follow."""

from vbes.stats import Rate, wilson_interval

__all__ = ["Rate", "wilson_interval"]
