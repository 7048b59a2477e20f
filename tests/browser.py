"""The viewer tests' browser (``evaluation.view.headless``): missing in CI is a failure (``.ci/run`` runs
``refm setup-browser``); elsewhere the tests skip with the reason."""

from __future__ import annotations

import os

import pytest

from evaluation.view.browser_setup import find_chromium


def chromium(download_dir=None):
    """A headless Chromium driver (a context manager that quits it), or skip (fail in CI) when Chromium,
    chromedriver or selenium is missing."""
    reason = None
    if find_chromium() is None:
        reason = "Chromium or chromedriver not installed"
    else:
        try:
            import selenium  # noqa: F401
        except ImportError:
            reason = "selenium not installed (the test extra)"
    if reason is not None:
        if os.environ.get("CI"):
            pytest.fail(f"{reason} in CI (.ci/run installs it with `refm setup-browser`)")
        pytest.skip(f"{reason}: run `refm setup-browser` (Debian's chromium and chromium-driver)")
    from evaluation.view.headless import chromium as headless

    return headless(download_dir)
