"""The --html recording plays in a browser without a server: headless
Chromium opens the file offline and draws the arm."""

import shutil
import subprocess

import numpy as np
import pytest
from matplotlib import image

from hybrid_drake.cli import main

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")


@pytest.mark.skipif(CHROMIUM is None, reason="needs Debian's chromium (.ci/run installs it)")
def test_recording_renders_offline_in_headless_chromium(tmp_path):
    html = tmp_path / "run.html"
    assert main(["simulate", "--duration", "0.2", "--html", str(html)]) == 0
    screenshot = tmp_path / "run.png"
    subprocess.run([CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                    "--disable-background-networking", "--disable-component-update", "--disable-sync",
                    f"--user-data-dir={tmp_path / 'profile'}", "--window-size=800,600",
                    "--virtual-time-budget=8000", f"--screenshot={screenshot}", html.as_uri()],
                   check=True, capture_output=True, timeout=120)
    pixels = image.imread(screenshot)[..., :3]
    # The second link is orange (0.9, 0.5, 0.1): the scene was drawn, from
    # the file alone.
    orange = (pixels[..., 0] > 0.75) & (np.abs(pixels[..., 1] - 0.55) < 0.15) & (pixels[..., 2] < 0.35)
    assert orange.sum() > 200
