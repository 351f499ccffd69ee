"""The throw forecasts: what the operator is about to throw, from the arm's samples so far.

One module per forecast: :mod:`~throwopt.operator.forecast.chain` (the default: the operator's
arm as the robot's joint chain on one minimum-jerk clock, and on two coupled clocks,
:mod:`~throwopt.operator.forecast.lagged`, for a lagging elbow), :mod:`~throwopt.operator.forecast.arm`
(swing-twist coordinates, the chain's fallback), :mod:`~throwopt.operator.forecast.line` (the
hand on a straight line, tried before the arm), :mod:`~throwopt.operator.forecast.grid` (the
hand's speed bell, the fallback of both) and :mod:`~throwopt.operator.forecast.baseline`
(constant acceleration, the figure every forecast is compared with). The compiled kernel
(:mod:`~throwopt.operator.forecast.kernel`, C source ``kernel.c``) runs the chain forecast and
the baseline; :class:`Forecaster` chooses, falls back and calls the kernel for one detector;
:mod:`~throwopt.operator.forecast.bounds` gives every forecast its error bounds.
"""

from __future__ import annotations

from throwopt.operator.forecast.forecaster import Forecaster
from throwopt.operator.forecast.result import Forecast

__all__ = ["Forecast", "Forecaster"]
