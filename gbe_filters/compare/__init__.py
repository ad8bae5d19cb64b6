"""Estimator comparisons: ``compare_estimators`` on built-in scenarios (paper Fig. 6 and tracking tests).

:mod:`.scenarios` builds the segment streams with a known truth, :mod:`.run`
runs the estimators through the public :class:`~gbe_filters.filters.online.OnlineModel`
API, :mod:`.report` holds the metrics, table, JSON and plot.
"""

from gbe_filters.compare.report import ComparisonResult, EstimatorRun
from gbe_filters.compare.run import PAPER_ESTIMATOR, compare_estimators, comparison_names
from gbe_filters.compare.scenarios import FIG6_ENV, SCENARIOS, Scenario, make_scenario, reference_model

__all__ = [
    "FIG6_ENV",
    "PAPER_ESTIMATOR",
    "SCENARIOS",
    "ComparisonResult",
    "EstimatorRun",
    "Scenario",
    "compare_estimators",
    "comparison_names",
    "make_scenario",
    "reference_model",
]
