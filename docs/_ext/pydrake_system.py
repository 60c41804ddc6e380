"""The ``.. pydrake_system::`` directive of Drake's Python systems' docstrings.

Drake's own documentation build renders it as a block with its ports
(``doc/pydrake/pydrake_sphinx_extension.py`` in Drake's source, which the
wheel does not ship); here it becomes a small text diagram, the inputs on the
left, the outputs on the right, so that autodoc neither fails on it nor drops
the ports.  The body is Drake's YAML::

    .. pydrake_system::

        name: SelectionProjection
        input_ports:
        - cartesian_signal
        output_ports:
        - selected_cartesian_signal
"""

from __future__ import annotations

import yaml
from docutils import nodes
from docutils.parsers.rst import Directive


def render_system(name: str, inputs: list[str], outputs: list[str]) -> str:
    """The block as text: ``u → ┤name├ → y`` with one port per line."""
    rows = max(len(inputs), len(outputs), 1)
    width_in = max((len(port) for port in inputs), default=0)
    box = f"│ {name} │"
    lines = ["".ljust(width_in + 4) + "┌" + "─" * (len(box) - 2) + "┐"]
    for row in range(rows):
        left = f"{inputs[row]} →" if row < len(inputs) else ""
        right = f"→ {outputs[row]}" if row < len(outputs) else ""
        middle = box if row == 0 else "│" + " " * (len(box) - 2) + "│"
        lines.append(f"{left.rjust(width_in + 2)}  {middle} {right}".rstrip())
    lines.append("".ljust(width_in + 4) + "└" + "─" * (len(box) - 2) + "┘")
    return "\n".join(lines)


class PydrakeSystem(Directive):
    has_content = True

    def run(self):
        try:
            spec = yaml.safe_load("\n".join(self.content)) or {}
            name = str(spec["name"])
            inputs = [str(port) for port in spec.get("input_ports") or []]
            outputs = [str(port) for port in spec.get("output_ports") or []]
        except (yaml.YAMLError, KeyError, TypeError) as error:
            raise self.error(f"pydrake_system: expected YAML with name, input_ports, output_ports ({error})")
        block = nodes.literal_block(text=render_system(name, inputs, outputs))
        block["classes"].append("pydrake-system")
        return [block]


def setup(app):
    app.add_directive("pydrake_system", PydrakeSystem)
    return {"parallel_read_safe": True, "parallel_write_safe": True}
