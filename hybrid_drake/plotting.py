"""Plots: root loci (the paper's Figures 5 and 6, continuous or discrete)
and task time histories.

Every scheme has one style in every panel and figure (``scheme_style``):
``stable`` is a wide solid line and ``generalized`` a dashed one drawn on
top of it, so that the two stay visible where their curves coincide (with
z = 0 they are the same loop).
"""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.colors import Normalize  # noqa: E402

from hybrid_drake.schemes import SCHEMES  # noqa: E402

MISSING_COLOUR = "0.3"          # heat-map cells without a value (no equilibrium in contact)
ERROR_COLOUR = "#00a651"        # heat-map cells whose analysis failed with an error (not "no equilibrium")
MARGINAL_COLOUR = "#f2c500"     # heat-map cells on the stability boundary to round-off (``stability_verdict``)

_OTHER_COLOURS = ("tab:purple", "tab:brown", "tab:pink", "tab:olive", "tab:cyan", "0.35")
UNSTABLE_COLOUR = "tab:red"
UNSTABLE_ALPHA = 0.08
FORCE_AXIS_FACTOR = 3.0      # the force axis shows up to this many times f_d
MAX_MARKED_SAMPLES = 30      # sweeps this short get a marker per sample


def scheme_style(scheme: str) -> dict:
    """Line colour, style, width and z-order of ``scheme`` in every plot; a
    label that is not a scheme's name (e.g. "stable, damped") gets a colour
    of its own, the same one every time."""
    if scheme in SCHEMES:
        color, ls, lw, zorder = SCHEMES[scheme].style
        return {"color": color, "ls": ls, "lw": lw, "zorder": zorder}
    index = sum(ord(c) for c in scheme) % len(_OTHER_COLOURS)
    return {"color": _OTHER_COLOURS[index], "ls": "-", "lw": 1.3, "zorder": 3}


def _save(figure, path) -> Path:
    if figure.get_layout_engine() is None:
        figure.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=120)
    plt.close(figure)
    return path


# Root loci.

def plot_root_locus(locus, parameter: Sequence[float], path, title: str,
                    parameter_name: str = "θ2 (deg)", onset: float | None = None, mirror: bool = True) -> Path:
    """``root_locus_figure`` written to ``path``."""
    return _save(root_locus_figure(locus, parameter, title, parameter_name, onset, mirror), path)


def root_locus_figure(locus, parameter: Sequence[float], title: str, parameter_name: str = "θ2 (deg)",
                      onset: float | None = None, mirror: bool = True):
    """Root locus beside its worst root against the swept parameter.

    ``locus``: anything with ``analyses`` (``Eigenanalysis`` per sample) and
    ``scheme``.  Continuous analyses: the s plane, the right half plane
    shaded unstable, and the largest Re λ against the parameter.  Discrete
    ones: the z plane with the unit circle, outside it shaded unstable; where
    the roots near z = 1 (the slow modes of a fast-sampled loop) are lost in
    the whole plane, a second panel zoomed on them; and the largest |z| − 1
    against the parameter.  In that panel the band within round-off of the
    boundary (``stability_verdict``'s marginal tolerance) is grey and only
    beyond it is shaded unstable, the axis at least a few tolerances wide,
    so that a |z| of 1 + 1e-9 reads as on the circle, not as unstable.
    Roots are coloured by the parameter; a sweep over both signs (θ2 from
    −90° to 90°) is coloured by its magnitude, positive values as dots and
    negative ones as rings around them (thinned to rings that can be told
    apart), so that mirror-image configurations, which have the same roots,
    both show (``mirror``; False: one colour scale over the values, for
    sweeps without that symmetry).  Structural roots are grey crosses.
    ``onset``: a parameter value where the loop turns unstable, marked in
    both panels.
    """
    parameter = np.asarray(parameter, dtype=float)
    analyses = list(locus.analyses)
    discrete = bool(analyses) and bool(analyses[0].discrete)
    scheme = getattr(locus, "scheme", "")
    roots = np.concatenate([np.asarray(a.roots, dtype=complex) for a in analyses]) if analyses else np.zeros(0, complex)
    zoom = _z_zoom(roots) if discrete else None
    panels = 3 if zoom is not None else 2
    figure, axes = plt.subplots(1, panels, figsize=(11.5 + 4.6 * (panels - 2), 4.8), layout="constrained",
                                gridspec_kw={"width_ratios": [1.4, 1.1, 1][:panels] if panels == 3 else [1.4, 1]})
    ax_roots, ax_worst = axes[0], axes[-1]
    points = _draw_roots(figure, ax_roots, analyses, parameter, parameter_name, mirror,
                         colorbar_ax=axes[1] if zoom is not None else None)
    if discrete:
        _z_plane(ax_roots, points)
        if zoom is not None:
            _draw_roots(figure, axes[1], analyses, parameter, parameter_name, mirror, colorbar=False)
            _z_plane(axes[1], points, view=zoom)
            axes[1].set_title("zoomed on the roots near z = 1", fontsize=10)
            ax_roots.add_patch(matplotlib.patches.Rectangle((zoom[0], zoom[2]), zoom[1] - zoom[0], zoom[3] - zoom[2],
                                                            fill=False, ec="k", lw=0.8, ls="--", zorder=6))
    else:
        _s_plane(ax_roots, points)
    worst = np.array([a.max_abs_z if discrete else a.max_real_part for a in analyses])
    _draw_worst(ax_worst, parameter, worst, discrete, parameter_name, scheme)
    if onset is not None:
        _mark_onset(ax_roots, ax_worst, analyses, parameter, onset, parameter_name)
    ax_roots.set_title(title, fontsize=10)
    ax_roots.legend(loc="best", fontsize=7, framealpha=0.9)
    return figure


ZOOM_RADIUS = 0.25          # the z-plane's zoom: roots within this of z = 1 ...
ZOOM_WHEN = 0.2             # ... when their extent is under this share of the whole view's


def _z_zoom(roots: np.ndarray):
    """(x0, x1, y0, y1) of a square view on the roots near z = 1, or None
    when they already fill the plane's view (or there are none)."""
    if roots.size == 0:
        return None
    near = roots[np.abs(roots - 1.0) <= ZOOM_RADIUS]
    if near.size == 0:
        return None
    near = np.concatenate([near, [1.0 + 0j]])
    whole = max(np.ptp(np.concatenate([roots.real, [1.0]])), 2 * np.max(np.abs(roots.imag)), 1e-12)
    extent = max(np.ptp(near.real), 2 * np.max(np.abs(near.imag)))
    if extent > ZOOM_WHEN * whole:
        return None
    half = 0.5 * max(extent, 1e-6) * 1.25
    centre = 0.5 * (near.real.min() + near.real.max())
    return (centre - half, centre + half, -half, half)


def _draw_roots(figure, ax, analyses, parameter, parameter_name, mirror: bool = True, colorbar: bool = True,
                colorbar_ax=None) -> np.ndarray:
    """Scatters the roots coloured by the parameter (its colour bar beside
    ``colorbar_ax``, default ``ax``); returns them all."""
    bar_ax = colorbar_ax if colorbar_ax is not None else ax
    roots = [np.asarray(a.roots, dtype=complex) for a in analyses]
    points = np.concatenate(roots) if roots else np.zeros(0, dtype=complex)
    values = np.concatenate([np.full(r.size, p) for r, p in zip(roots, parameter)]) if roots else np.zeros(0)
    name = parameter_name.split(" (")[0]
    if np.unique(parameter).size <= 1:         # one sample: no colour scale to read
        label = f"roots, {name} = {parameter[0]:g}" if parameter.size else "roots"
        ax.scatter(points.real, points.imag, s=22, color="tab:blue", zorder=3, label=label)
    elif mirror and parameter.min() < 0 < parameter.max():
        norm = Normalize(0.0, float(np.max(np.abs(parameter))))
        cmap = plt.get_cmap("viridis")
        negative = np.flatnonzero(values < 0)
        negative = negative[_thinning(parameter < 0, roots)]       # rings that can be told apart
        ax.scatter(points.real[negative], points.imag[negative], s=34, facecolors="none",
                   edgecolors=cmap(norm(-values[negative])), linewidths=0.8, zorder=4,
                   label=f"{name} < 0 (rings: the same roots as at −{name})")
        negative = values < 0
        ax.scatter(points.real[~negative], points.imag[~negative], s=3, c=cmap(norm(values[~negative])),
                   zorder=3, label=f"{name} ≥ 0 (dots)")
        unit = parameter_name[len(name):]
        if colorbar:
            figure.colorbar(plt.cm.ScalarMappable(norm=norm, cmap=cmap), ax=bar_ax, label=f"|{name}|{unit}")
    else:
        scatter = ax.scatter(points.real, points.imag, c=values, cmap="viridis", s=7, alpha=0.85, zorder=3,
                             label="roots")
        if colorbar:
            figure.colorbar(scatter, ax=bar_ax, label=parameter_name)
    structural = np.concatenate([np.asarray(a.structural, dtype=complex) for a in analyses]) if analyses else []
    if len(structural):
        ax.scatter(np.real(structural), np.imag(structural), marker="x", color="0.55", s=16, zorder=2,
                   label="structural roots")
    return points


def _thinning(selected: np.ndarray, roots: list, spacing: float = 0.03) -> np.ndarray:
    """Which roots of the ``selected`` samples to draw as rings: those of
    samples whose roots have moved ``spacing`` (of the locus's extent) since
    the last one drawn, so that the rings can be told apart."""
    samples = np.flatnonzero(selected)
    every = np.concatenate(roots) if roots else np.zeros(0, dtype=complex)
    extent = max(np.ptp(every.real), np.ptp(every.imag), 1e-12) if every.size else 1.0
    keep, last = [], None
    for i in samples:
        r = np.sort_complex(roots[i])
        moved = last is None or r.size != last.size or np.max(np.abs(r - last), initial=0.0) >= spacing * extent
        keep.append(np.full(r.size, moved))
        last = r if moved else last
    return np.concatenate(keep) if keep else np.zeros(0, dtype=bool)


def _s_plane(ax, points) -> None:
    real = points.real if points.size else np.zeros(1)
    right = max(real.max(), 1.0) * 1.1
    ax.axvline(0.0, color="k", lw=0.8)
    ax.axvspan(0.0, right, color=UNSTABLE_COLOUR, alpha=UNSTABLE_ALPHA, label="unstable: Re λ > 0")
    ax.set_xlim(min(real.min() * 1.05, -1.0), right)
    ax.text(0.98, 0.97, "unstable\n(Re λ > 0)", transform=ax.transAxes, ha="right", va="top",
            color=UNSTABLE_COLOUR, fontsize=8)
    ax.set_xlabel("Re λ (1/s)")
    ax.set_ylabel("Im λ (1/s)")


def _z_plane(ax, points, view=None) -> None:
    """Unit circle; everything outside it shaded unstable.  The view spans
    the roots and z = 1 (where the roots of a fast-sampled loop crowd), or
    ``view`` (x0, x1, y0, y1)."""
    ax.set_facecolor((*matplotlib.colors.to_rgb(UNSTABLE_COLOUR), UNSTABLE_ALPHA))
    angle = np.linspace(-np.pi, np.pi, 20001)       # a polygon, exact to 1e-8 however close the zoom
    ax.fill(np.cos(angle), np.sin(angle), facecolor="white", edgecolor="k", lw=0.9, zorder=1)
    ax.plot([], [], color="k", lw=0.9, label="unit circle |z| = 1")
    ax.fill([], [], color=UNSTABLE_COLOUR, alpha=2 * UNSTABLE_ALPHA, label="unstable: |z| > 1 (outside)")
    span = np.concatenate([points, [1.0 + 0j]]) if points.size else np.array([1.0 + 0j, -1.0 + 0j])
    low, high = span.real.min(), span.real.max()
    top = np.abs(span.imag).max()
    half = 0.5 * max(high - low, 2 * top) * 1.15 + 2e-3      # a square view, the real axis in the middle
    centre = 0.5 * (low + high) + 0.1 * half                   # room outside the circle at z = 1
    if view is None:
        ax.set_xlim(centre - half, centre + half)
        ax.set_ylim(-half, half)
    else:
        ax.set_xlim(view[0], view[1])
        ax.set_ylim(view[2], view[3])
    ax.set_aspect("equal", adjustable="box")
    ax.text(0.98, 0.97, "unstable\n(|z| > 1)", transform=ax.transAxes, ha="right", va="top",
            color=UNSTABLE_COLOUR, fontsize=8, zorder=5)
    ax.ticklabel_format(useOffset=False)
    ax.set_xlabel("Re z")
    ax.set_ylabel("Im z")


def _draw_worst(ax, parameter, worst, discrete: bool, parameter_name: str, scheme: str) -> None:
    """The worst root against the parameter: largest |z| − 1 (discrete) or
    largest Re λ, with the boundary at 0, the marginal band (round-off,
    ``stability_verdict``) grey and the unstable side shaded beyond it; the
    axis spans at least MARGINAL_VIEW tolerances, so round-off stays flat."""
    from hybrid_drake.analysis.eigenanalysis import MARGINAL_ABS_Z, MARGINAL_RATE

    style = scheme_style(scheme)
    marker = "o" if parameter.size <= MAX_MARKED_SAMPLES else None
    tolerance = MARGINAL_ABS_Z if discrete else MARGINAL_RATE
    shown = worst - 1.0 if discrete else worst
    ax.plot(parameter, shown, color=style["color"], lw=1.3, marker=marker, ms=4, label=scheme or None)
    ax.axhline(0.0, color="k", lw=0.8, label="|z| = 1" if discrete else "Re λ = 0")
    finite = shown[np.isfinite(shown)]
    low, high = (min(finite.min(), 0.0), max(finite.max(), 0.0)) if finite.size else (-1.0, 1.0)
    low, high = min(low, -MARGINAL_VIEW * tolerance), max(high, MARGINAL_VIEW * tolerance)
    pad = 0.08 * (high - low)
    ax.set_ylim(low - pad, high + pad)
    ax.axhspan(-tolerance, tolerance, color="0.6", alpha=0.35, lw=0,
               label=f"marginal: within {tolerance:g}{'' if discrete else ' 1/s'} of the boundary (round-off)")
    if finite.size and finite.max() > tolerance:       # shaded only where a root is beyond round-off
        ax.axhspan(tolerance, high + pad, color=UNSTABLE_COLOUR, alpha=UNSTABLE_ALPHA, lw=0, label="unstable")
    if parameter.size == 1 and finite.size:      # one sample: say its value
        text = f"|z| = {worst[0]:.10g}" if discrete else f"{worst[0]:.6g} 1/s"
        ax.annotate(text, (parameter[0], shown[0]), textcoords="offset points", xytext=(8, 6), fontsize=8)
    ax.ticklabel_format(axis="y", useOffset=False, style="sci", scilimits=(-3, 4))
    ax.set_xlabel(parameter_name)
    ax.set_ylabel("largest |z| − 1" if discrete else "largest Re λ (1/s)")
    ax.set_title(f"largest {'|z| − 1' if discrete else 'real part'} (structural roots excluded)", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="best")


MARGINAL_VIEW = 5.0         # the worst-root axis spans at least ± this many marginal tolerances


def _mark_onset(ax_roots, ax_worst, analyses, parameter, onset: float, parameter_name: str) -> None:
    """A vertical line at the onset in the right panel; in the root locus,
    where the worst root crosses the boundary (interpolated between the two
    samples around the onset)."""
    name = parameter_name.split(" (")[0]
    unit = "°" if "deg" in parameter_name else ""
    label = f"turns unstable at {name} = {onset:.2f}{unit}"
    ax_worst.axvline(onset, color=UNSTABLE_COLOUR, ls=":", lw=1.2, label=label)
    ax_worst.legend(fontsize=7, loc="best")
    order = np.argsort(parameter)
    p = parameter[order]
    k = int(np.searchsorted(p, onset))
    if not 0 < k < p.size:
        return
    before, after = analyses[order[k - 1]], analyses[order[k]]
    r0 = before.roots[np.argmax(np.asarray(before.s_plane_roots).real)]
    r1 = after.roots[np.argmax(np.asarray(after.s_plane_roots).real)]
    w = (onset - p[k - 1]) / (p[k] - p[k - 1])
    crossing = r0 + w * (r1 - r0)
    ax_roots.scatter([crossing.real] * 2, [crossing.imag, -crossing.imag], s=70, marker="*",
                     color=UNSTABLE_COLOUR, edgecolors="k", linewidths=0.5, zorder=6, label=label)


# Task time histories.

MAX_JOINT_PANELS = 3          # more joints than this: one panel per scheme, a line per joint
MARGIN_TOLERANCE = 1e-9       # as the monitor's ``conditions_met_fraction``
MARGIN_GAP = 0.05             # of the margin axis' span: white between zero and the "fails" shading
PLANAR_PATH_EXTENT = 1e-3     # m: a path wider than this across the tangent is drawn in the surface's plane
JOINT_COLOURS = plt.get_cmap("tab10").colors


def plot_task_results(results, path, title: str) -> Path:
    """``task_figure`` written to ``path``."""
    return _save(task_figure(results, title), path)


def _planar_path(results) -> bool:
    """Whether the desired path leaves the tangent's line (a circle on the
    table): then it is drawn in the surface's plane."""
    for r in results:
        desired = np.asarray(getattr(r, "desired_surface_path", np.zeros((0, 2))), dtype=float)
        if desired.ndim == 2 and desired.shape[0] and np.ptp(desired[:, 1]) > PLANAR_PATH_EXTENT:
            return True
    return False


def task_figure(results, title: str):
    """Time histories of a task run, one style per scheme (``scheme_style``):

    * the normal force, the true one (Drake's contact results) solid, what
      the sensor measured dashed and thin; the axis shows up to
      FORCE_AXIS_FACTOR · f_d, a run beyond it marked at the edge and its
      peak written beside the panel; task events (the wall taken away) are
      dotted lines in every panel, contact losses crosses, regains dots;
    * the path: along a line (wall-slide), the tangential position against
      time, desired dashed; in the surface's plane (table-circle), the
      path itself, desired vs actual (mm, equal axes), beside the panels,
      and the path error (the in-surface distance to the desired point,
      mm) against time;
    * the joints: up to MAX_JOINT_PANELS, one panel per joint (deg); more
      (the Panda's 7), one panel per scheme with a line per joint, its
      motion from the start (deg);
    * the smallest margin of Conditions I and II, the passing schemes
      clear of the "a condition fails" shading.

    Legends sit outside the panels, so that they cover no trace."""
    joints = results[0].joint_angles.shape[1] if results else 0
    per_scheme = joints > MAX_JOINT_PANELS
    joint_rows = len(results) if per_scheme else joints
    margins = any(getattr(r, "kinematic_margins", np.zeros((0, 3))).size for r in results)
    planar = _planar_path(results)
    heights = [2.8, 2.2] + [1.9 if per_scheme else 2.0] * joint_rows + [2.0] * int(margins)
    rows = len(heights)
    figure = plt.figure(figsize=(13.0 if planar else 12.0, sum(heights) + 0.6), layout="constrained")
    grid = figure.add_gridspec(rows, 2, height_ratios=heights, width_ratios=[2.3, 1] if planar else [3.2, 1])
    axes = [figure.add_subplot(grid[0, 0])]
    for row in range(1, rows):
        axes.append(figure.add_subplot(grid[row, 0], sharex=axes[0]))
    for ax in axes[:-1]:
        ax.tick_params(labelbottom=False)
    force_ax, position_ax, joint_axes = axes[0], axes[1], axes[2:2 + joint_rows]
    path_ax = figure.add_subplot(grid[0:2, 1]) if planar else None
    # The legends' column: the right-hand cells below the path (a planar one)
    # or all of them, one axis holding the schemes' legend at its top, the
    # joints' in its middle and the Conditions' at its bottom, so that they
    # never overlap however few rows there are.
    legend_ax = figure.add_subplot(grid[2 if planar else 0:rows, 1])
    legend_ax.axis("off")
    for r in results:
        style = scheme_style(r.scheme)
        label = r.scheme + (" (diverged)" if r.diverged else "")
        force_ax.plot(r.time, r.normal_force, label=label, **style)
        measured = np.asarray(getattr(r, "measured_normal_force", np.zeros(0)), dtype=float)
        if measured.size == np.size(r.time):
            force_ax.plot(r.time, measured, **{**style, "ls": "--", "lw": 0.8, "alpha": 0.7})
        if planar:
            error = np.asarray(getattr(r, "path_error", np.zeros(0)), dtype=float)
            if error.size == np.size(r.time):
                position_ax.plot(r.time, 1e3 * error, **style)
            actual = np.asarray(r.surface_path, dtype=float)
            if actual.size:
                path_ax.plot(1e3 * actual[:, 0], 1e3 * actual[:, 1], **style)
        else:
            position_ax.plot(r.time, 1e3 * r.tangential_position, **style)
    _draw_joints(joint_axes, results, per_scheme, legend_ax)
    if margins:
        _plot_margins(axes[-1], results, legend_ax)
    if results:
        r = results[0]
        force_ax.axhline(r.force, color="k", ls="--", lw=0.8, label="f_d")
        if planar:
            desired = 1e3 * np.asarray(r.desired_surface_path, dtype=float)
            path_ax.plot(desired[:, 0], desired[:, 1], "k--", lw=1.0, zorder=6, label="desired")
            path_ax.plot(desired[:1, 0], desired[:1, 1], "ko", ms=4, zorder=6, label="start")
        else:
            position_ax.plot(r.time, 1e3 * r.desired_tangential_position, "k--", lw=0.8, label="desired")
        _draw_events(axes, results)
        _draw_contact_losses(force_ax, results)
        clipped = _limit_force_axis(force_ax, results)
    else:
        clipped = []
    force_ax.set_ylabel("normal force (N)\ntrue; dashed: measured")
    if planar:
        position_ax.set_ylabel("path error (mm)\nin the surface")
        position_ax.set_ylim(bottom=0.0)
        path_ax.set_aspect("equal", adjustable="datalim")
        path_ax.set_xlabel("along the tangent (mm)")
        path_ax.set_ylabel("across, n × t (mm)")
        path_ax.set_title("path in the surface's plane", fontsize=9)
        path_ax.grid(alpha=0.3)
        path_ax.legend(fontsize=7, loc="upper right", framealpha=0.8)
    else:
        position_ax.set_ylabel("tangential position (mm)")
    axes[-1].set_xlabel("time (s)")
    figure.suptitle(title, fontsize=11)
    for ax in axes:
        ax.grid(alpha=0.3)
    handles, labels = [], []
    for ax in (force_ax, position_ax):
        for handle, label in zip(*ax.get_legend_handles_labels()):
            if label not in labels:
                handles.append(handle)
                labels.append(label)
    for handle, label in clipped:
        handles.append(handle)
        labels.append(label)
    legend_ax.legend(handles, labels, fontsize=7, loc="upper left", borderaxespad=0.0, frameon=False)
    return figure


def _draw_joints(joint_axes, results, per_scheme: bool, legend_ax) -> None:
    """One panel per joint (its angle), or, per_scheme, one per scheme with
    each joint's motion from the start, a colour per joint (its legend in
    ``legend_ax``)."""
    if not per_scheme:
        for r in results:
            style = scheme_style(r.scheme)
            for j, ax in enumerate(joint_axes):
                ax.plot(r.time, np.degrees(r.joint_angles[:, j]), **style)
        for j, ax in enumerate(joint_axes):
            ax.set_ylabel(f"joint {j + 1} (deg)")
        return
    for ax, r in zip(joint_axes, results):
        if r.joint_angles.size:
            motion = np.degrees(r.joint_angles - r.joint_angles[0])
            for j in range(motion.shape[1]):
                ax.plot(r.time, motion[:, j], color=JOINT_COLOURS[j % len(JOINT_COLOURS)], lw=1.1,
                        label=f"joint {j + 1}")
        ax.text(0.005, 0.95, r.scheme + (" (diverged)" if r.diverged else ""), transform=ax.transAxes,
                ha="left", va="top", fontsize=8, color=scheme_style(r.scheme)["color"], fontweight="bold",
                bbox={"facecolor": "white", "alpha": 0.8, "edgecolor": "none", "pad": 1.0})
        ax.set_ylabel("joint − start\n(deg)")
    if joint_axes and legend_ax is not None:
        handles, labels = joint_axes[0].get_legend_handles_labels()
        legend = legend_ax.legend(handles, [f"{label} − start" for label in labels], fontsize=7, loc="center left",
                                  borderaxespad=0.0, frameon=False, title="joint panels, one per scheme",
                                  title_fontsize=7)
        legend_ax.add_artist(legend)


def _plot_margins(ax, results, legend_ax=None) -> None:
    """The smallest margin of Conditions I and II (the monitor's three) per
    scheme, labelled with the share of the run where both hold: below zero
    a sufficient condition for kinematic stability fails.  The axis keeps
    room above zero, so that a scheme whose margin is zero throughout (a
    redundant arm's null space) is seen clear of the shading."""
    low, high = 0.0, 0.0
    for r in results:
        if r.kinematic_margins.size:
            margin = np.min(r.kinematic_margins, axis=1)
            margin = np.where(np.abs(margin) < MARGIN_TOLERANCE, 0.0, margin)    # round-off of a zero margin
            low, high = min(low, float(np.min(margin))), max(high, float(np.max(margin)))
            met = float(r.conditions_met_fraction)            # the monitor's share, as the JSON's
            ax.plot(r.margin_time, margin, **scheme_style(r.scheme),
                    label=f"{r.scheme}: {'met throughout' if met == 1.0 else f'met {100 * met:.0f} % of the run'}")
    span = max(high - low, 1e-3) if (high > 0 or low < 0) else 1.0
    bottom = low - 0.08 * span
    ax.set_ylim(bottom, max(high, 0.0) + 0.35 * span)
    ax.axhline(0.0, color="k", lw=0.6, ls=":")
    # The shading stops short of zero: a margin of zero (the condition holding with equality) reads as met.
    ax.axhspan(bottom, -MARGIN_GAP * span, color=UNSTABLE_COLOUR, alpha=UNSTABLE_ALPHA,
               label="a condition fails (margin < 0)")
    ax.text(0.995, 0.97, "met (margin ≥ 0)", transform=ax.transAxes, ha="right", va="top", fontsize=7, color="0.3")
    ax.set_ylabel("Conditions I, II\nsmallest margin")
    if legend_ax is None:
        ax.legend(fontsize=7, loc="lower left")
    else:
        legend = legend_ax.legend(*ax.get_legend_handles_labels(), fontsize=7, loc="lower left", borderaxespad=0.0,
                                  frameon=False, title="Conditions I and II", title_fontsize=7)
        legend_ax.add_artist(legend)


def _draw_events(axes, results) -> None:
    """A dotted line per task event in every panel, labelled in the first."""
    events = sorted({(float(e["time"]), str(e["event"])) for r in results for e in r.events})
    for time, name in events:
        for i, ax in enumerate(axes):
            ax.axvline(time, color="0.4", ls=":", lw=1.0, label=f"{name} ({time:g} s)" if i == 0 else None)


def _draw_contact_losses(ax, results) -> None:
    """A cross at each run's first contact loss, a dot where contact was
    regained (every episode); later runs' marks smaller, so that
    simultaneous losses all show."""
    lost = [r for r in results if r.contact_lost is not None]
    sizes = np.linspace(11.0, 5.0, len(lost)) if len(lost) > 1 else [9.0]
    for r, size in zip(lost, sizes):
        color = scheme_style(r.scheme)["color"]
        ax.plot([r.contact_lost], [0.0], marker="X", ms=size, ls="none", color=color,
                markeredgecolor="k", markeredgewidth=0.5, zorder=6,
                label=f"{r.scheme}: contact lost{', back' if r.contact_regained else ''}")
        episodes = getattr(r, "contact_episodes", [])
        later = [lost_at for lost_at, _ in episodes[1:]]
        back = [back_at for _, back_at in episodes if back_at is not None]
        if later:
            ax.plot(later, np.zeros(len(later)), marker="X", ms=0.7 * size, ls="none", color=color,
                    markeredgecolor="k", markeredgewidth=0.5, zorder=6)
        if back:
            ax.plot(back, np.full(len(back), r.force), marker="o", ms=0.6 * size, ls="none", color=color,
                    markeredgecolor="k", markeredgewidth=0.5, zorder=6)


def _limit_force_axis(ax, results) -> None:
    """Shows up to FORCE_AXIS_FACTOR · f_d; marks each clipped run's peak at
    the edge and returns [(handle, label)] that say it, for the legend."""
    from matplotlib.lines import Line2D

    top = FORCE_AXIS_FACTOR * max(r.force for r in results)
    bottom = -0.1 * top
    ax.set_ylim(bottom, top)
    notes = []
    for r in results:
        force = np.asarray(r.normal_force, dtype=float)
        if not force.size:
            continue
        k = int(np.nanargmax(np.abs(force))) if np.isfinite(force).any() else 0
        peak = force[k]
        if bottom <= peak <= top:
            continue
        edge = top if peak > top else bottom
        ax.plot([r.time[k]], [edge], marker="^" if peak > top else "v", ms=8, ls="none", clip_on=False,
                color=scheme_style(r.scheme)["color"], zorder=7)
        handle = Line2D([], [], marker="^" if peak > top else "v", ms=7, ls="none",
                        color=scheme_style(r.scheme)["color"])
        notes.append((handle, f"{r.scheme}: peak {peak:.4g} N at {r.time[k]:.3g} s, beyond the axis "
                              f"({bottom:g}…{top:g} N)"))
    return notes


# Stability maps.

CASE2_ONSET_DEG = 79.68      # θ2 where J⁻¹SJ turns unstable at θ1 = 0 (Case 2)


def plot_stability_maps(maps, path, title: str) -> Path:
    """One heat map per scheme of the largest Re λ (or |z|) over the grid,
    diverging about the stability boundary (0, or 1 for |z|), whose contour
    is drawn in black; cells on it to round-off (marginal) yellow, cells
    without an equilibrium (in contact) dark grey, cells whose analysis
    failed with an error green, each in the
    legend and counted in the title; on the two-link free-space map Case 2's
    onset (θ1 = 0, θ2 = 79.68°) is marked."""
    from matplotlib.colors import ListedColormap, TwoSlopeNorm
    from matplotlib.patches import Patch

    columns = min(len(maps), 2)
    rows = -(-len(maps) // columns)
    figure, axes = plt.subplots(rows, columns, figsize=(6.0 * columns, 4.8 * rows), squeeze=False)
    for ax in axes.flat[len(maps):]:
        ax.set_visible(False)
    for ax, m in zip(axes.flat, maps):
        a, b = np.degrees(m.grid_a), np.degrees(m.grid_b)
        values = np.ma.masked_invalid(m.values.T)
        spread = float(np.nanmax(np.abs(m.values - m.threshold))) if np.isfinite(m.values).any() else 1.0
        spread = spread if spread > 0 else 1.0
        norm = TwoSlopeNorm(vcenter=m.threshold, vmin=m.threshold - spread, vmax=m.threshold + spread)
        cmap = plt.get_cmap("coolwarm").with_extremes(bad=MISSING_COLOUR)
        mesh = ax.pcolormesh(a, b, values, cmap=cmap, norm=norm, shading="nearest")
        failed = np.asarray(m.status == "error", dtype=bool).T
        if failed.any():
            ax.pcolormesh(a, b, np.ma.masked_where(~failed, np.ones(failed.shape)),
                          cmap=ListedColormap([ERROR_COLOUR]), vmin=0.0, vmax=2.0, shading="nearest")
        marginal = np.asarray(m.verdicts == "marginal", dtype=bool).T
        if marginal.any():          # on the boundary to round-off: neither stable nor unstable
            ax.pcolormesh(a, b, np.ma.masked_where(~marginal, np.ones(marginal.shape)),
                          cmap=ListedColormap([MARGINAL_COLOUR]), vmin=0.0, vmax=2.0, shading="nearest")
        if np.isfinite(m.values).any() and np.nanmin(m.values) < m.threshold < np.nanmax(m.values):
            ax.contour(a, b, m.values.T, levels=[m.threshold], colors="k", linewidths=1.2)
            ax.plot([], [], color="k", label="stability boundary")
        if m.task is None and m.robot == "two-link" and a.min() <= 0.0 <= a.max():
            for onset in (CASE2_ONSET_DEG, -CASE2_ONSET_DEG):
                if b.min() <= onset <= b.max():
                    ax.plot([0.0], [onset], marker="*", ms=10, color="gold", markeredgecolor="k",
                            label=f"Case 2: θ2 = ±{CASE2_ONSET_DEG}°" if onset > 0 else None)
        figure.colorbar(mesh, ax=ax, label=("largest |z|" if m.time_step > 0 else "largest Re λ (1/s)")
                        + " — red: unstable")
        ax.set_xlabel(f"{m.joint_names[0]} (deg)")
        ax.set_ylabel(f"{m.joint_names[1]} (deg)")
        loop = f"h = {1e3 * m.time_step:g} ms" if m.time_step > 0 else "continuous"
        heading = f"{m.scheme} ({loop}): stable at {100 * m.stable_fraction:.0f} %"
        handles, labels = ax.get_legend_handles_labels()
        if m.missing:
            heading += f" of {m.values.size - m.missing}"
        if m.marginal:
            heading += f"; marginal at {m.marginal} (yellow)"
            handles.append(Patch(color=MARGINAL_COLOUR))
            labels.append(f"marginal: on the boundary to round-off ({m.marginal})")
        if m.no_equilibrium:
            heading += f"; no equilibrium at {m.no_equilibrium} (grey)"
            handles.append(Patch(color=MISSING_COLOUR))
            labels.append(f"no equilibrium ({m.no_equilibrium})")
        rootless = m.missing - m.no_equilibrium - m.errors
        if rootless:
            heading += f"; no value at {rootless} (grey)"
            handles.append(Patch(color=MISSING_COLOUR))
            labels.append(f"no roots but structural ({rootless})")
        if m.errors:
            heading += f"; error at {m.errors} (green)"
            handles.append(Patch(color=ERROR_COLOUR))
            labels.append(f"error, see the JSON ({m.errors})")
        ax.set_title(heading, fontsize=9)
        if handles:
            ax.legend(handles, labels, fontsize=7, loc="lower right")
    figure.suptitle(title, fontsize=11)
    return _save(figure, path)


# Sweeps.

def parameter_label(name: str) -> str:
    """A sweep parameter's axis label with its units: 'stiffness (N/m)',
    'friction (–)' for a dimensionless one; the name for an unknown one."""
    from hybrid_drake.studies.run_description import PARAMETERS

    parameter = PARAMETERS.get(name)
    if parameter is None:
        return name
    return f"{name} ({parameter.unit or '–'}): {parameter.help}"


def _wrapped(text: str, width: int) -> str:
    import textwrap

    return "\n".join(textwrap.wrap(text, width)) if len(text) > width else text


def plot_sweep_summary(summary: dict, path, title: str) -> Path:
    """Success rate against each varied parameter, one line per scheme."""
    names = sorted({name for s in summary.values() for name in s["by_parameter"]})
    figure, axes = plt.subplots(1, max(1, len(names)), figsize=(4.8 * max(1, len(names)), 3.8), squeeze=False)
    for ax, name in zip(axes[0], names):
        for scheme, s in summary.items():
            cells = s["by_parameter"].get(name, {})
            values = [float(v) for v in cells]
            ax.plot(values, [100 * c["success_rate"] for c in cells.values()], marker="o",
                    label=f"{scheme} ({100 * s['success_rate']:.0f} % overall)", **scheme_style(scheme))
        if len(values) > 1 and min(values) > 0 and max(values) / min(values) > 50:
            ax.set_xscale("log")
        ax.set_xlabel(_wrapped(parameter_label(name), 45), fontsize=9)
        ax.set_ylabel("success rate (%)")
        ax.set_ylim(-5, 105)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    figure.suptitle(_wrapped(title + " (no divergence, contact kept, steady force error ≤ 5 %)",
                             int(16 * 4.8 * max(1, len(names)))), fontsize=10)
    return _save(figure, path)


def plot_effort_ratios(results, labels, path, title: str) -> Path:
    """Torque redistribution: max_i |τ_i(t)|/τ_max,i against time (top) and
    each joint's peak ratio along the run (bottom), one colour per run."""
    figure, (time_ax, bar_ax) = plt.subplots(2, 1, figsize=(9, 6.5))
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    joints = results[0].effort_ratio.shape[1] if results else 0
    width = 0.8 / max(1, len(results))
    for k, (result, label) in enumerate(zip(results, labels)):
        ratio = result.effort_ratio
        colour = colours[k % len(colours)]
        time_ax.plot(result.time[: ratio.shape[0]], np.max(ratio, axis=1), color=colour, lw=1.6, label=label)
        bar_ax.bar(np.arange(joints) + (k - (len(results) - 1) / 2) * width, result.peak_effort_ratio, width,
                   color=colour, label=label)
    time_ax.set_xlabel("time (s)")
    time_ax.set_ylabel("max_i |τ_i| / τ_max,i")
    time_ax.set_title(title, fontsize=10)
    bar_ax.set_xticks(np.arange(joints), [f"joint {i + 1}" for i in range(joints)])
    bar_ax.set_ylabel("peak |τ_i| / τ_max,i")
    for ax in (time_ax, bar_ax):
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    return _save(figure, path)


def plot_sweep_pairs(summary: dict, path, title: str) -> Path:
    """For each pair of varied parameters (rows) a heat map per scheme
    (columns) of the success rate on the grid of their values; cells without
    a run grey."""
    pairs = sorted({pair for s in summary.values() for pair in s.get("by_pair", {})})
    schemes = list(summary)
    figure, axes = plt.subplots(max(1, len(pairs)), max(1, len(schemes)), squeeze=False, layout="constrained",
                                figsize=(3.6 * max(1, len(schemes)) + 1.0, 3.2 * max(1, len(pairs))))
    cmap = plt.get_cmap("RdYlGn").with_extremes(bad=MISSING_COLOUR)
    mesh = None
    for row, pair in zip(axes, pairs):
        a, b = pair.split(",")
        for ax, scheme in zip(row, schemes):
            table = summary[scheme].get("by_pair", {}).get(pair)
            if table is None:
                ax.set_visible(False)
                continue
            rates = np.array([[np.nan if r is None else 100.0 * r for r in line] for line in table["success_rate"]])
            mesh = ax.imshow(np.ma.masked_invalid(rates.T), origin="lower", cmap=cmap, vmin=0, vmax=100,
                             aspect="auto")
            if rates.size <= 144:
                for (i, j), rate in np.ndenumerate(rates):
                    if np.isfinite(rate):
                        ax.text(i, j, f"{rate:.0f}", ha="center", va="center", fontsize=7)
            for axis, name, ticks in ((ax.xaxis, a, table[a]), (ax.yaxis, b, table[b])):
                axis.set_ticks(range(len(ticks)), [f"{t:.3g}" for t in ticks], fontsize=7)
                axis.set_label_text(_wrapped(parameter_label(name), 40), fontsize=8)
            ax.set_title(f"{scheme} ({100 * summary[scheme]['success_rate']:.0f} % overall)", fontsize=9)
    if mesh is not None:
        figure.colorbar(mesh, ax=axes, label="success rate (%); grey: no run", shrink=0.8)
    width = 3.6 * max(1, len(schemes)) + 1.0        # inches; the title wraps to it (one scheme: two lines)
    figure.suptitle(_wrapped(title + " (no divergence, contact kept, steady force error ≤ 5 %)", int(13 * width)),
                    fontsize=10)
    return _save(figure, path)
