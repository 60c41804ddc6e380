"""Words for counts: what every report uses to say "1 configuration",
"3 configurations"."""

from __future__ import annotations

_IRREGULAR = {"equilibrium": "equilibria", "root": "roots", "joint": "joints"}


def plural(count: int, singular: str, plural_form: str | None = None) -> str:
    """``singular`` for a count of one, its plural otherwise ('equilibrium'
    → 'equilibria'; otherwise ``plural_form`` or singular + 's')."""
    if count == 1:
        return singular
    return plural_form or _IRREGULAR.get(singular, singular + "s")


def counted(count: int, singular: str, plural_form: str | None = None) -> str:
    """'1 configuration', '3 configurations', '0 equilibria'."""
    return f"{count} {plural(count, singular, plural_form)}"
