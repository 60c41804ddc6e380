"""The documentation is part of the suite: the site builds with warnings as
errors and runs the tutorial notebook from top to bottom, and the README's
first lines hold the two commands CI and a new user rely on."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"
DOCS = ROOT / "docs"


def _fenced_commands(text: str) -> list[str]:
    """The lines inside ```sh fences, in order."""
    return [line for block in re.findall(r"```sh\n(.*?)```", text, flags=re.S) for line in block.splitlines()]


def test_readme_opens_with_the_main_job_and_the_test_command():
    """Within its first 40 lines: the main job on a fresh machine, and on
    the line after ``# test`` (what .ci/run executes, read the way it reads
    it) the test command, which installs the test and docs extras (so the
    docs tests below run in CI rather than skip) and ends in pytest."""
    head = README.read_text().splitlines()[:40]
    commands = _fenced_commands("\n".join(head) + "\n")
    reproduce = [c for c in commands if "hybrid-drake reproduce" in c]
    assert reproduce and reproduce[0].startswith("python3 -m venv .venv && . .venv/bin/activate && pip install . ")
    ci = subprocess.run(["awk", '/^# test$/ {getline; print; exit}', str(README)],
                        capture_output=True, text=True, check=True).stdout.strip()
    assert ci in commands and head.index("# test") + 1 == head.index(ci)
    assert 'pip install ".[test,docs]"' in ci and ci.endswith("pytest -q")
    ci_script = (ROOT / ".ci" / "run").read_text()
    assert "awk '/^# test$/ {getline; print; exit}' README.md" in ci_script


def test_readme_links_resolve():
    """Every relative link of the front page names a file of the checkout
    (the site checks its own links; GitHub shows the README by itself)."""
    text = README.read_text()
    links = re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", text)
    relative = [link for link in links if "://" not in link]
    assert relative, "the front page links to the docs"
    missing = [link for link in relative if not (ROOT / link).exists()]
    assert not missing


def test_the_site_builds_with_warnings_as_errors_and_runs_the_tutorial(tmp_path):
    """Sphinx (MyST for docs/*.md, autodoc for the docstrings, MyST-NB
    executing docs/tutorial.ipynb in a fresh kernel) with -W: any warning —
    a docstring that is not valid reStructuredText, a module autodoc cannot
    import, a link to a page or heading that does not exist — or a notebook
    cell that raises fails the build.  The tutorial's own asserts check
    Case 2's onset against Eq. 57 and the Panda's contact run; here, what the
    site then shows."""
    pytest.importorskip("sphinx", reason="needs the docs extra: pip install '.[docs]'")
    pytest.importorskip("myst_nb", reason="needs the docs extra: pip install '.[docs]'")
    out = tmp_path / "html"
    build = subprocess.run([sys.executable, "-m", "sphinx", "-W", "--keep-going", "-q", "-b", "html",
                            "-d", str(tmp_path / "doctrees"), str(DOCS), str(out)],
                           capture_output=True, text=True, cwd=ROOT, timeout=900)
    assert build.returncode == 0, build.stderr[-4000:]
    for page in ("index", "tutorial", "commands", "theory", "tasks", "examples", "api", "performance",
                 "development"):
        assert (out / f"{page}.html").is_file(), page
    api = (out / "api.html").read_text()
    # autodoc ran (a block's docstring with its equation) and the pydrake_system
    # directive drew the ports instead of failing.
    assert "hybrid_drake.blocks.mappings.JacobianMapping" in api
    assert "selected_cartesian_signal" in api and "pydrake-system" in api
    front = (out / "index.html").read_text()
    assert 'href="commands.html"' in front and 'href="tutorial.html"' in front
    assert "hybrid-drake reproduce --out reproduce-output" in re.sub(r"<[^>]+>", "", front)
    tutorial = (out / "tutorial.html").read_text()
    shown = re.sub(r"<[^>]+>", "", tutorial)
    assert "J⁻¹SJ turns unstable at θ2 = 79.677°" in shown
    assert "certificate: stable" in shown and "http://localhost:" in shown
    assert "WARNING:drake" not in shown and "Traceback" not in shown
    assert len(re.findall(r"<img[^>]+src=\"_images/", tutorial)) >= 3     # two root loci and the run
