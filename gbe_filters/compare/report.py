"""Results of :func:`~gbe_filters.compare.run.compare_estimators`: metrics, table, JSON and plot.

Metrics per estimator: the mean relative error on the grid over the stream,
``final_rel_error`` (after the last segment), ``segments_to_1pct`` (segments
after which the error stays <= 1%; None if it is above 1% at the end), the
same for the scenario's target, and ``update_us`` (mean cost of one segment's
update, including the noise model).  Ramp scenarios also report the lag: the
final error divided by the frozen model's error growth per segment.
Estimators run once per regime: the forgetting or random walk applies per
update of *that* regime, so the tail regime (w < -10 m/s, a quarter of the
random segments) remembers four times as many stream segments.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.figure import Figure


@dataclass
class EstimatorRun:
    """Metrics of one estimator on one scenario (see :class:`ComparisonResult`)."""

    name: str
    errors: np.ndarray
    max_errors: np.ndarray
    tracked: dict[str, np.ndarray]
    update_us: float
    stats: dict[str, Any]
    eval_at: np.ndarray
    target: float
    n_segments: int

    def _stays_below(self, level: float) -> int | None:
        above = np.flatnonzero(self.errors > level)
        if above.size == 0:
            return int(self.eval_at[0])
        last = int(above[-1])
        return None if last == len(self.errors) - 1 else int(self.eval_at[last + 1])

    @property
    def final_rel_error(self) -> float:
        """Mean relative error on the test grid after the last segment."""
        return float(self.errors[-1])

    @property
    def segments_to_1pct(self) -> int | None:
        """Segments until the error stays <= 1% (None: not at the end)."""
        return self._stays_below(0.01)

    @property
    def segments_to_target(self) -> int | None:
        """Segments until the error stays <= the scenario's target."""
        return self._stays_below(self.target)

    def metrics(self) -> dict[str, Any]:
        return {
            "final_rel_error": self.final_rel_error,
            "final_max_rel_error": float(self.max_errors[-1]),
            "mean_rel_error": float(self.errors[1:].mean())
            if len(self.errors) > 1
            else float(self.errors[0]),
            "segments_to_1pct": self.segments_to_1pct,
            "segments_to_target": self.segments_to_target,
            "update_us": self.update_us,
            "n_updated": self.stats["n_updated"],
            "n_skipped": self.stats["n_skipped"],
            "n_rejected": sum(e["n_rejected"] for e in self.stats["estimators"].values()),
            "n_saturated": sum(e["n_saturated"] for e in self.stats["estimators"].values()),
            "final_tracked_rel_change": {k: float(v[-1]) for k, v in self.tracked.items()},
        }


@dataclass
class ComparisonResult:
    """Per-estimator errors over the stream; ``.table()``, ``.to_dict()``, ``.plot(path)``."""

    scenario: str
    description: str
    n_segments: int
    seed: int
    noise: float
    target: float
    eval_at: np.ndarray
    frozen_errors: np.ndarray
    runs: dict[str, EstimatorRun] = field(default_factory=dict)
    ramp: bool = False

    def lag_segments(self, name: str) -> float | None:
        """Ramp scenarios: final error over the frozen model's error growth per segment."""
        if not self.ramp or self.frozen_errors[-1] <= 0:
            return None
        return float(self.runs[name].final_rel_error / (self.frozen_errors[-1] / self.n_segments))

    def to_dict(self, curves: bool = True) -> dict[str, Any]:
        """JSON-ready dict: ``estimators`` -> name -> metrics (and the error curves)."""
        out: dict[str, Any] = {
            "scenario": self.scenario,
            "description": self.description,
            "n_segments": self.n_segments,
            "seed": self.seed,
            "noise": self.noise,
            "target_rel_error": self.target,
            "frozen_final_rel_error": float(self.frozen_errors[-1]),
            "estimators": {},
        }
        for name, run in self.runs.items():
            m = run.metrics()
            m["lag_segments"] = self.lag_segments(name)
            if curves:
                m["curve"] = {"segments": self.eval_at.tolist(), "mean_rel_error": run.errors.tolist()}
            out["estimators"][name] = m
        if curves:
            out["frozen_curve"] = self.frozen_errors.tolist()
        return out

    def table(self) -> str:
        """Plain-text table of the metrics."""

        def pct(x: float) -> str:
            return f"{100 * x:.3f}%"

        def seg(x: int | None) -> str:
            return "never" if x is None else str(x)

        own_target = abs(self.target - 0.01) > 1e-12  # a target of 1 % is the "to 1%" column itself
        target_head = f" {'to ' + pct(self.target):>9}" if own_target else ""
        w = max(10, *(len(name) for name in self.runs))  # the name column fits the longest label
        lines = [
            f"scenario {self.scenario}: {self.description}",
            f"{self.n_segments} segments, noise {pct(self.noise)}, seed {self.seed}; "
            f"offline model without updating ends at {pct(self.frozen_errors[-1])}",
            "",
            f"{'estimator':<{w}} {'final err':>10} {'max err':>9} {'mean err':>9} {'to 1%':>7}"
            f"{target_head} {'us/upd':>7} {'sat':>6} {'rej':>4}",
        ]
        for name, run in self.runs.items():
            m = run.metrics()
            to_target = f" {seg(m['segments_to_target']):>9}" if own_target else ""
            lines.append(
                f"{name:<{w}} {pct(m['final_rel_error']):>10} {pct(m['final_max_rel_error']):>9} "
                f"{pct(m['mean_rel_error']):>9} {seg(m['segments_to_1pct']):>7}{to_target} "
                f"{m['update_us']:>7.1f} {m['n_saturated']:>6} {m['n_rejected']:>4}"
            )
        if self.ramp:
            lags = ", ".join(f"{k} {self.lag_segments(k):.0f}" for k in self.runs)
            lines.append(f"lag behind the ramp (segments): {lags}")
        return "\n".join(lines)

    def figure(self) -> Figure:
        """Error over segments (and the frozen model), tracked sub-parameters: a matplotlib Figure.

        Built with :class:`matplotlib.figure.Figure` directly: no pyplot, the
        user's backend is left alone.
        """
        from matplotlib.figure import Figure

        fig = Figure(figsize=(11, 4))
        ax1, ax2 = fig.subplots(1, 2)
        ax1.plot(self.eval_at, 100 * self.frozen_errors, "k--", lw=1, label="offline model (no update)")
        for name, run in self.runs.items():
            ax1.plot(self.eval_at, 100 * run.errors, label=name)
        ax1.axhline(100 * self.target, color="grey", lw=0.5)
        ax1.set_xlabel("segments")
        ax1.set_ylabel("mean relative error on test grid (%)")
        ax1.set_title(f"{self.scenario}: prediction error")
        ax1.legend(fontsize=8)
        styles = ["-", "--", ":", "-."]
        for ci, (name, run) in enumerate(self.runs.items()):
            for si, (pname, vals) in enumerate(run.tracked.items()):
                ax2.plot(self.eval_at, 100 * vals, styles[si % 4], color=f"C{ci}", label=f"{name} {pname}")
        ax2.set_xlabel("segments")
        ax2.set_ylabel("change of sub-parameter vs prior (%)")
        ax2.set_title("tracked sub-parameters (main regime)")
        ax2.legend(fontsize=7)
        fig.tight_layout()
        return fig

    def plot(self, path: str | Path) -> Path:
        """Write :meth:`figure` as a PNG; returns the path."""
        path = Path(path)
        from gbe_filters.files.atomic import save_figure

        save_figure(self.figure(), path)
        return path
