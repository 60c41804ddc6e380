"""Plots: root loci (the paper's Figures 5 and 6) and task time histories."""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def _save(figure, path) -> Path:
    figure.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=120)
    plt.close(figure)
    return path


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
    return _save(figure, path)


def plot_task_results(results, path, title: str) -> Path:
    """Normal force, tangential position and joint angles against time, one
    line per scheme (the schemes side by side on the same task)."""
    figure, axes = plt.subplots(3, 1, figsize=(9, 8.5), sharex=True)
    for r in results:
        label = r.scheme + (" (diverged)" if r.diverged else "")
        axes[0].plot(r.time, r.normal_force, label=label, lw=1.1)
        axes[1].plot(r.time, 1e3 * r.tangential_position, label=label, lw=1.1)
        for j in range(r.joint_angles.shape[1]):
            axes[2].plot(r.time, np.degrees(r.joint_angles[:, j]), lw=1.0,
                         label=f"{r.scheme} θ{j + 1}")
    if results:
        r = results[0]
        axes[0].axhline(r.force, color="k", ls="--", lw=0.8, label="f_d")
        axes[1].plot(r.time, 1e3 * r.desired_tangential_position, "k--", lw=0.8, label="desired")
        for event in r.events:
            for ax in axes:
                ax.axvline(event["time"], color="0.5", ls=":", lw=0.8)
    force_limit = 3 * max(r.force for r in results) if results else None
    if force_limit:
        axes[0].set_ylim(-0.1 * force_limit, force_limit)
    axes[0].set_ylabel("normal force (N)")
    axes[1].set_ylabel("tangential position (mm)")
    axes[2].set_ylabel("joint angle (deg)")
    axes[2].set_xlabel("time (s)")
    axes[0].set_title(title, fontsize=10)
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="best", ncol=2)
    return _save(figure, path)
