"""Drake's log messages as every command and example shows them.

pydrake sends Drake's (spdlog) messages to Python's ``logging`` logger
``drake``.  Inside ``drake_messages()`` its warnings and errors are shown as
one ``hybrid-drake: drake: ...`` line each on stderr, each message once (a
robot file is parsed several times in a run), its info and debug lines are
dropped, and the messages every run would print that say nothing about the
user's input (``DRAKE_NOISE``) are not shown at all.  The command line
(``hybrid_drake.cli.main``), the examples and the tutorial use it.
"""

from __future__ import annotations

import logging
import re
import sys
from contextlib import contextmanager

# The surfaces are rigid half-spaces, which Drake's deformable contact (not
# used here) does not support: every scene with a surface says so.
DRAKE_NOISE = ("half spaces are not currently supported for deformable contact",)


class DrakeMessages(logging.Handler):
    """Drake's warnings (the parser's model-validity diagnostics among them:
    unsupported elements, bad inertias) as one ``hybrid-drake: drake: ...``
    line each on stderr, each message once, but for ``DRAKE_NOISE``."""

    def __init__(self, level=logging.WARNING):
        super().__init__(level)
        self.shown: set = set()

    def emit(self, record) -> None:
        message = " ".join(record.getMessage().split())
        if message in self.shown or any(noise in message for noise in DRAKE_NOISE):
            return
        self.shown.add(message)
        level = "" if f"{record.levelname.lower()}:" in message else f"{record.levelname.lower()}: "
        print(f"hybrid-drake: drake: {level}{message}", file=sys.stderr)


# Drake's C++ assertion text: "Failure at path/file.h:123 in Function(): condition 'x' failed."
_FAILURE = re.compile(r"Failure at \S+ in (?P<function>[\w:~<>]+)\(\): condition '(?P<condition>.*)' failed")
# What a failed condition means for a run, where it has one meaning.
_CAUSES = (("AllFinite", "the state is no longer finite: the loop diverged"),
           ("isfinite", "a value is no longer finite: the loop diverged"))


def drake_failure(error: BaseException) -> str:
    """One line saying why Drake stopped, for a ``RuntimeError`` it raised:
    a C++ assertion (``Failure at …multibody_plant.h:2826 in
    SetPositionsAndVelocities(): condition 'AllFinite(q_v)' failed``) as
    its cause and the function (``the state is no longer finite: the loop
    diverged (Drake's SetPositionsAndVelocities)``), anything else as its
    first line, with Drake's source paths left out."""
    text = " ".join(str(error).split())
    match = _FAILURE.search(text)
    if match is None:
        first = (str(error).strip().splitlines() or [type(error).__name__])[0]
        return " ".join(re.sub(r"\S+\.(?:h|cc):\d+", "", first).split())
    function = match.group("function").split("::")[-1]
    condition = match.group("condition")
    cause = next((meaning for key, meaning in _CAUSES if key in condition), f"condition {condition!r} failed")
    return f"{cause} (Drake's {function})"


@contextmanager
def drake_messages():
    """Within the block, the ``drake`` logger shows its warnings through a
    ``DrakeMessages`` handler (yielded) and nothing else; afterwards it is as
    it was."""
    logger = logging.getLogger("drake")
    level, propagate = logger.level, logger.propagate
    handler = DrakeMessages(logging.WARNING)
    logger.addHandler(handler)
    logger.setLevel(logging.WARNING)
    logger.propagate = False
    try:
        yield handler
    finally:
        logger.removeHandler(handler)
        logger.setLevel(level)
        logger.propagate = propagate
