"""A simulation's figures of merit as a table, one row per scheme
(``task_table``), with the contact column and the note that says how
contact went and the run's other problems."""

from __future__ import annotations

import math

import numpy as np

from hybrid_drake.application.formatting import format_contact_loss, format_fixed, format_percent

STEADY_CONTACT_ERROR = 0.5      # a steady force error above this (of f_d): no steady contact

# Problems the contact note already says, not repeated in its problems part.
_NOTED_PROBLEMS = ("diverged", "never-touched", "contact-lost")


def _with_unit(value, unit: str) -> str:
    text = format_fixed(value)
    return text if text == "-" else f"{text} {unit}"


def task_table(results) -> list[str]:
    """The figures of merit, one row per scheme (peak |τ|: the largest over
    the joints)."""
    rows = [f"{'scheme':<17} {'diverged':<9} {'contact lost':<13} {'force err':>9} {'track RMS':>10} "
            f"{'overshoot':>9} {'peak |τ|':>10}  note"]
    for r in results:
        peak = np.asarray(r.peak_torque, dtype=float)
        torque = _with_unit(float(np.max(peak)) if peak.size else None, "N·m")
        lost = _contact_column(r)
        rows.append(f"{r.scheme:<17} {str(r.diverged):<9} {lost:<13} {format_percent(r.force_error_steady_rel):>9} "
                    f"{_with_unit(1e3 * r.tracking_rms_m, 'mm'):>10} {format_percent(r.force_overshoot_rel):>9} "
                    f"{torque:>10}  {_note(r)}")
    return rows


def _episodes(result) -> list:
    """The run's contact episodes [(lost, regained or None)]; a result made
    without them (its first loss only) gives that one, regained at an
    unknown time (NaN) if it was."""
    episodes = list(getattr(result, "contact_episodes", []) or [])
    if not episodes and result.contact_lost is not None:
        episodes = [(result.contact_lost, math.nan if result.contact_regained else None)]
    return episodes


def _contact_column(result) -> str:
    episodes = _episodes(result)
    touched = getattr(result, "touched", True)
    ends_in_contact = bool(episodes) and episodes[-1][1] is not None
    return format_contact_loss(episodes[0][0] if episodes else None, ends_in_contact, touched, len(episodes))


def _note(result) -> str:
    """The contact note (``_contact_note``), then ``problems: ...``: the
    run's other problems (``TaskResult.problems``), each in a few words."""
    note = _contact_note(result)
    others = [p["text"] for p in getattr(result, "problems", []) if p["kind"] not in _NOTED_PROBLEMS]
    if not others:
        return note
    return (f"{note}; " if note else "") + "problems: " + "; ".join(others)


def _contact_note(result) -> str:
    """Why a run diverged; that it never touched; or each loss of contact
    and when it was regained (by the true force), prefixed by how the run
    ends: out of contact (and after which event), or regained only
    briefly (no steady contact at the end)."""
    if result.reason:
        return result.reason
    if not getattr(result, "touched", True):
        return "never touched"
    episodes = _episodes(result)
    if not episodes:
        return ""
    parts = []
    for lost, back in episodes:
        text = f"lost {lost:.2f} s"
        if back is None:
            removed = [e for e in result.events if e["time"] <= lost + 1e-9]
            text += (f" after '{removed[-1]['event']}' at {removed[-1]['time']:g} s" if removed
                     else " for good")
        else:
            text += ", regained" + (f" {back:.2f} s" if math.isfinite(back) else "")
        parts.append(text)
    listing = "; ".join(parts)
    if episodes[-1][1] is None:
        return f"ends out of contact: {listing}"
    if result.force_error_steady_rel > STEADY_CONTACT_ERROR:
        return f"contact regained only briefly, no steady contact at the end: {listing}"
    return listing
