"""Plots of a sweep: metric distributions per controller, and metrics against each parameter."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")  # files only, no display
import matplotlib.pyplot as plt

from afsmc_hil.sweep_spec import SweepSpec

PLOTTED = {
    "settle_time_s": "settling time [s]",
    "steady_max_error_m": "steady max error [m]",
    "torque_tv_per_s": "torque variation [N m/s]",
    "peak_torque_nm": "peak torque [N m]",
}


def _values(rows: Sequence[dict[str, Any]], controller: str, key: str) -> list[float]:
    return [
        float(r[key])
        for r in rows
        if r["controller"] == controller
        and isinstance(r.get(key), int | float)
        and math.isfinite(r[key])
    ]


def write_plots(out: Path, rows: Sequence[dict[str, Any]], spec: SweepSpec) -> list[Path]:
    """PNG files in `out/plots/`; returns their paths."""
    folder = out / "plots"
    folder.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    for metric, label in PLOTTED.items():
        fig, ax = plt.subplots(figsize=(6, 4))
        for controller in spec.controllers:
            values = _values(rows, controller, metric)
            if values:
                ax.hist(values, bins=20, alpha=0.5, label=f"{controller} ({len(values)} runs)")
        ax.set_xlabel(label)
        ax.set_ylabel("runs")
        ax.set_title(f"{metric} over the sweep")
        if ax.get_legend_handles_labels()[0]:
            ax.legend()
        path = folder / f"dist_{metric}.png"
        fig.tight_layout()
        fig.savefig(path, dpi=90)
        plt.close(fig)
        written.append(path)
        for vary in spec.vary:
            fig, ax = plt.subplots(figsize=(6, 4))
            for controller in spec.controllers:
                pairs = [
                    (float(r[vary.key]), float(r[metric]))
                    for r in rows
                    if r["controller"] == controller
                    and isinstance(r.get(metric), int | float)
                    and math.isfinite(r[metric])
                ]
                if pairs:
                    xs, ys = zip(*pairs, strict=True)
                    ax.scatter(xs, ys, s=10, alpha=0.7, label=controller)
            ax.set_xlabel(vary.key)
            ax.set_ylabel(label)
            ax.set_title(f"{metric} against {vary.key}")
            if ax.get_legend_handles_labels()[0]:
                ax.legend()
            path = folder / f"{metric}_vs_{vary.key.replace('.', '_')}.png"
            fig.tight_layout()
            fig.savefig(path, dpi=90)
            plt.close(fig)
            written.append(path)
    return written
