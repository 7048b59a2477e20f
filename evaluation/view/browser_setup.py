"""``refm setup-browser``: Debian's Chromium and its driver, for the viewer's browser tests.

The viewer's tests drive a real headless Chromium through selenium (WebGL by
SwiftShader). A browser build downloaded by a tool (``playwright install``,
selenium-manager) cannot be used where only package registries are reached,
so the tests use the system's ``chromium`` and ``chromedriver``. This command
installs both with ``apt-get`` where they are missing (Debian or Ubuntu, as
root); elsewhere it says what to install.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess

PACKAGES = ("chromium", "chromium-driver")
BROWSERS = ("chromium", "chromium-browser")


def find_chromium() -> tuple[str, str] | None:
    """(browser, driver) paths on PATH, or None when either is missing."""
    browser = next((p for p in map(shutil.which, BROWSERS) if p), None)
    driver = shutil.which("chromedriver")
    return (browser, driver) if browser and driver else None


def configure_setup_browser(p: argparse.ArgumentParser) -> None:
    p.add_argument("--check", action="store_true", help="only say whether they are there (exit 1 if not)")


def run_setup_browser(args: argparse.Namespace) -> int:
    found = find_chromium()
    if found is None and not args.check and shutil.which("apt-get") and os.geteuid() == 0:
        env = {**os.environ, "DEBIAN_FRONTEND": "noninteractive"}
        subprocess.run(["apt-get", "update", "-qq"], check=True, env=env)
        subprocess.run(["apt-get", "install", "-y", "-qq", *PACKAGES], check=True, env=env)
        found = find_chromium()
    if found is None:
        print(f"Chromium and chromedriver not found: install the packages {' '.join(PACKAGES)} (Debian, Ubuntu) "
              "or your system's chromium with its chromedriver")
        return 1
    print(f"browser {found[0]}, driver {found[1]}")
    return 0
