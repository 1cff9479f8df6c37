"""The outside tools some report tests drive (pdflatex, Chromium and its driver): where CI says
they are required (VINEBENCH_REQUIRE_TOOLS=1, set by .ci/run) a missing one fails the test;
elsewhere it skips it."""

from __future__ import annotations

import os
import shutil

import pytest

INSTALL = "bash scripts/report-tools (Debian: chromium chromium-driver texlive-latex-base texlive-latex-recommended)"


def need(*tools: str) -> list[str]:
    """The paths of the tools, or a skip (a failure where CI requires them)."""
    found = [shutil.which(t) for t in tools]
    missing = [t for t, path in zip(tools, found) if path is None]
    if missing:
        message = f"{', '.join(missing)} not found: install with {INSTALL}"
        if os.environ.get("VINEBENCH_REQUIRE_TOOLS") == "1":
            pytest.fail(message)
        pytest.skip(message)
    return found
