"""The analysis layer: MODEL.md §7 metrics (``metrics``), the closed-loop
cases (``cases``) and the monolithic reference simulations every
co-simulation result is compared with (``monolithic``)."""
from .cases import Case
from .metrics import METRIC_KEYS, compute_metrics, metrics_from_result
from .monolithic import simulate_continuous, simulate_fixed_step, simulate_zoh

__all__ = ["Case", "METRIC_KEYS", "compute_metrics", "metrics_from_result",
           "simulate_continuous", "simulate_fixed_step", "simulate_zoh"]
