"""Models shipped with hybrid_drake, found through ``package://hybrid_drake/``.

The ``models/`` folder of the source tree is installed inside the package as
``hybrid_drake/models`` (see ``pyproject.toml``); a source checkout uses the
folder beside the package.  Either way it is registered with Drake's
``PackageMap`` through its ``package.xml``, so URLs never depend on the working
directory.
"""

from __future__ import annotations

from pathlib import Path

from pydrake.multibody.parsing import PackageMap, Parser

PACKAGE_NAME = "hybrid_drake"
TWO_LINK_URL = "package://hybrid_drake/two_link_an_hollerbach.urdf"
THREE_LINK_URL = "package://hybrid_drake/three_link_planar.urdf"
# The Franka Panda (7 joints; end effector panda_tool).  Not yet a robot of
# the tasks and the CLI: its spatial tasks and gravity compensation come with
# the "any arm, any frame" issue.
PANDA_URL = "package://hybrid_drake/panda_arm.urdf"

# Robots known to the command line: name -> (model URL, end-effector frame).
ROBOTS = {
    "two-link": (TWO_LINK_URL, "end_effector"),
    "three-link": (THREE_LINK_URL, "end_effector"),
}


def models_directory() -> Path:
    """The folder that holds ``package.xml`` and the model files."""
    here = Path(__file__).resolve().parent
    for candidate in (here / "models", here.parent / "models"):
        if (candidate / "package.xml").is_file():
            return candidate
    raise FileNotFoundError("hybrid_drake's models folder (package.xml) is missing from the installation")


def add_package(package_map: PackageMap) -> None:
    """Registers ``package://hybrid_drake`` with ``package_map`` (idempotent)."""
    if not package_map.Contains(PACKAGE_NAME):
        package_map.AddPackageXml(str(models_directory() / "package.xml"))


def make_parser(plant) -> Parser:
    """A ``Parser`` for ``plant`` that resolves ``package://hybrid_drake/``."""
    parser = Parser(plant)
    add_package(parser.package_map())
    return parser


def resolve_url(url: str) -> str:
    """The file a ``package://`` URL names (for tools that need a filename)."""
    package_map = PackageMap()
    add_package(package_map)
    return package_map.ResolveUrl(url)
