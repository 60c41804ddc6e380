"""Numbers and files a person reads: fixed-point numbers, percentages, a
largest |z|, the contact column, verdict counts; JSON text one line per
key, written, and the ``wrote PATH`` line said for every file."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np


def json_text(data) -> str:
    """``data`` as JSON text, one line per top-level key (or item), each
    value written by json's C encoder (``indent`` would take its pure-Python
    one: most of a long root locus's write)."""
    if isinstance(data, dict) and data:
        items = (json.dumps({key: value})[1:-1] for key, value in data.items())     # "key": value
        return "{\n " + ",\n ".join(items) + "\n}"
    if isinstance(data, list) and data:
        return "[\n " + ",\n ".join(json.dumps(value) for value in data) + "\n]"
    return json.dumps(data)


def write_json(path, data) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json_text(data))
    return path


def wrote(path) -> None:
    print(f"wrote {path}")


def print_notes(*notes) -> None:
    """The analyses' notes (damping acted, deflation skipped), one line each."""
    for note in notes:
        if note:
            print(f"  {note}")


def format_fixed(value, digits: int = 3, max_decimals: int = 3) -> str:
    """``value`` to ``digits`` significant digits in fixed-point notation,
    never an exponent (1712.3 → '1712', 17.123 → '17.1', 0.6123 → '0.612'),
    at most ``max_decimals`` decimals ('<0.001' below them); '-' for None
    and NaN."""
    if value is None or not math.isfinite(value):
        return "-"
    if value == 0:
        return "0"
    smallest = 10.0 ** -max_decimals
    if abs(value) < 0.5 * smallest:
        return f"<{smallest:.{max_decimals}f}" if value > 0 else f">-{smallest:.{max_decimals}f}"
    rounded = float(f"{value:.{digits - 1}e}")         # 99.97 → 100: three digits, not four
    magnitude = math.floor(math.log10(abs(rounded)))
    decimals = min(max(0, digits - 1 - magnitude), max_decimals)
    return f"{value:.{decimals}f}"


def format_percent(fraction) -> str:
    """A relative value as a percentage: 17.1 → '1710%', 0.0061 → '0.610%'."""
    if fraction is None or not math.isfinite(fraction):
        return "-"
    return format_fixed(100.0 * fraction) + "%"


def format_contact_loss(lost, regained: bool, touched: bool = True, losses: int = 1) -> str:
    """The table's contact column: 'not touched'; '-' (touched, never
    lost); '1.91 s' (the first loss, the run ending out of contact) or
    '1.91 s, back' (ending in contact again); with several ``losses``
    their count after the first one's time ('1.91 s ×3, back')."""
    if not touched:
        return "not touched"
    if lost is None:
        return "-"
    return f"{lost:.2f} s" + (f" ×{losses}" if losses > 1 else "") + (", back" if regained else "")


def format_abs_z(value: float) -> str:
    """A largest |z|: '1.028457', or, within MARGINAL_ABS_Z of 1, its
    distance from 1 ('1 + 5.4e-10'), which six decimals would hide."""
    from hybrid_drake.analysis.eigenanalysis import MARGINAL_ABS_Z

    if math.isfinite(value) and 0 < abs(value - 1.0) <= MARGINAL_ABS_Z:
        return f"1 {'+' if value > 1 else '−'} {abs(value - 1.0):.2g}"
    return f"{value:.6f}"


def worst(values: np.ndarray) -> int | None:
    """Index of the largest finite value, None if there is none."""
    finite = np.isfinite(values)
    return int(np.argmax(np.where(finite, values, -np.inf))) if finite.any() else None


def verdict_counts(analyses) -> str:
    """' (2 stable, 1 marginal, 1 unstable)' over several analyses, '' for
    one or when they share one verdict."""
    verdicts = [a.verdict for a in analyses]
    if len(set(verdicts)) <= 1:
        return ""
    return " (" + ", ".join(f"{verdicts.count(v)} {v}" for v in ("stable", "marginal", "unstable")
                            if v in verdicts) + ")"
