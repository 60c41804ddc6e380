"""Plots: root loci (the paper's Figures 5 and 6) and time histories."""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def plot_root_locus(locus, parameter_deg: Sequence[float], path, title: str,
                    parameter_name: str = "θ2 (deg)") -> Path:
    """Root locus (roots coloured by the swept parameter, structural zeros as
    grey crosses) beside the largest real part against the parameter."""
    parameter_deg = np.asarray(parameter_deg, dtype=float)
    figure, (ax_locus, ax_max) = plt.subplots(1, 2, figsize=(11, 4.5), gridspec_kw={"width_ratios": [1.4, 1]})
    roots = [a.roots for a in locus.analyses]
    colours = np.concatenate([np.full(r.size, p) for r, p in zip(roots, parameter_deg)])
    points = np.concatenate(roots)
    scatter = ax_locus.scatter(points.real, points.imag, c=colours, cmap="viridis", s=9)
    structural = np.concatenate([a.structural for a in locus.analyses])
    if structural.size:
        ax_locus.scatter(structural.real, structural.imag, marker="x", color="0.6", s=14,
                         label="structural zeros")
        ax_locus.legend(loc="lower left", fontsize=8)
    ax_locus.axvline(0.0, color="k", lw=0.8)
    right = max(points.real.max(), 1.0) * 1.1
    ax_locus.axvspan(0.0, right, color="tab:red", alpha=0.08)
    ax_locus.set_xlim(min(points.real.min() * 1.05, -1.0), right)
    ax_locus.set_xlabel("Re λ (1/s)")
    ax_locus.set_ylabel("Im λ (1/s)")
    ax_locus.set_title(title, fontsize=10)
    figure.colorbar(scatter, ax=ax_locus, label=parameter_name)
    ax_max.plot(parameter_deg, locus.max_real_parts, color="tab:blue")
    ax_max.axhline(0.0, color="k", lw=0.8)
    ax_max.set_xlabel(parameter_name)
    ax_max.set_ylabel("largest Re λ (1/s)")
    ax_max.set_title("largest real part (structural zeros excluded)", fontsize=10)
    ax_max.grid(alpha=0.3)
    figure.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=120)
    plt.close(figure)
    return path


def plot_time_series(time, panels: Sequence[tuple[str, dict]], path, title: str) -> Path:
    """Stacked panels sharing the time axis; each panel is (y label,
    {legend label: series})."""
    figure, axes = plt.subplots(len(panels), 1, figsize=(9, 2.6 * len(panels)), sharex=True)
    axes = np.atleast_1d(axes)
    for ax, (label, series) in zip(axes, panels):
        for name, values in series.items():
            ax.plot(time, values, label=name, lw=1.2)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="best")
    axes[-1].set_xlabel("time (s)")
    axes[0].set_title(title, fontsize=10)
    figure.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=120)
    plt.close(figure)
    return path
