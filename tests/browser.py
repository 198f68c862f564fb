"""Pages opened in a real browser: Debian's Chromium, headless, from disk (``.ci/run``
installs it). Console messages come back through Chromium's log on stderr."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path

import pytest

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
# what this machine's closed network and a container without a session bus need
FLAGS = [
    "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
    "--enable-logging=stderr", "--v=0", "--virtual-time-budget=8000",
]  # fmt: skip
_CONSOLE = re.compile(r":(INFO|WARNING|ERROR):CONSOLE[^\]]*\] \"(?P<text>.*)\", source")


@dataclass
class Shot:
    console: list[str]  # the page's console messages
    errors: list[str]  # console errors and uncaught exceptions
    png: Path


def chromium() -> str:
    if CHROMIUM is None:
        message = "chromium is not installed (apt-get install chromium)"
        if os.environ.get("CI"):
            pytest.fail(message)
        pytest.skip(message)
    return CHROMIUM


def screenshot(url: str, png: Path, size: tuple[int, int] = (1300, 1100)) -> Shot:
    """Loads ``url``, runs its scripts, writes a screenshot; what its console said."""
    profile = tempfile.mkdtemp(prefix="chromium-")
    try:
        result = subprocess.run(
            [chromium(), *FLAGS, f"--user-data-dir={profile}",
             f"--window-size={size[0]},{size[1]}", f"--screenshot={png}", url],
            capture_output=True, text=True, timeout=120,
        )  # fmt: skip
    finally:
        shutil.rmtree(profile, ignore_errors=True)
    assert png.is_file(), result.stderr[-3000:]
    console, errors = [], []
    for line in result.stderr.splitlines():
        if match := _CONSOLE.search(line):
            console.append(match["text"])
            if match[1] == "ERROR" or "Uncaught" in match["text"]:
                errors.append(match["text"])
    return Shot(console, errors, png)


def pixels_of(png: Path, colour: str, tolerance: int = 24) -> int:
    """How many pixels of a screenshot are within ``tolerance`` of ``colour`` (``#rrggbb``)
    in every channel: the glyphs drawn in that colour, where a blank page has none."""
    import numpy as np
    from PIL import Image

    target = np.array([int(colour[i : i + 2], 16) for i in (1, 3, 5)])
    pixels = np.asarray(Image.open(png).convert("RGB")).astype(int).reshape(-1, 3)
    return int((np.abs(pixels - target) <= tolerance).all(axis=1).sum())
