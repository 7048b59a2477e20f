"""A headless Chromium on a page: Debian's chromium and chromedriver through selenium, WebGL by SwiftShader.

Used by the viewer's browser tests and ``python -m evaluation.view.headless PAGE -o SHOT.png [--frame N]``
(a screenshot of a page at a frame, as in the README). selenium comes with the ``test`` extra.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import os
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from evaluation.view.browser_setup import find_chromium

FLAGS = ("--headless=new", "--no-sandbox", "--disable-dev-shm-usage", "--use-angle=swiftshader",
         "--enable-unsafe-swiftshader", "--window-size=1400,1000", "--force-device-scale-factor=1")


@contextlib.contextmanager
def chromium(download_dir: Path | None = None) -> Iterator:
    """A selenium Chrome driver on the system Chromium, quit on leaving the ``with`` block.

    Chromium's temporary files (the singleton socket folder it leaves behind when chromedriver quits it
    among them) go to a folder of their own, removed with the driver, so no run leaves anything in the
    system's temporary folder.

    Raises
    ------
    RuntimeError when Chromium or chromedriver is not installed (``refm setup-browser``).
    """
    found = find_chromium()
    if found is None:
        raise RuntimeError("Chromium or chromedriver not installed: run `refm setup-browser`")
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    options = webdriver.ChromeOptions()
    options.binary_location = found[0]
    for flag in FLAGS:
        options.add_argument(flag)
    options.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    if download_dir is not None:
        options.add_experimental_option("prefs", {"download.default_directory": str(download_dir),
                                                  "download.prompt_for_download": False})
    with tempfile.TemporaryDirectory(prefix="refm-chromium-") as scratch:
        driver = webdriver.Chrome(service=Service(found[1], env={**os.environ, "TMPDIR": scratch}), options=options)
        try:
            yield driver
        finally:
            driver.quit()


def wait_for(driver, script: str, timeout: float = 60.0):
    """Poll the JS expression ``script`` until it is truthy; its value."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        value = driver.execute_script(f"return {script}")
        if value:
            return value
        time.sleep(0.1)
    raise TimeoutError(f"timed out after {timeout:.0f} s waiting for {script}")


def open_page(driver, url: str) -> None:
    """Open a viewer or study page and wait until its first motions are shown."""
    driver.get(url)
    wait_for(driver, "document.body.dataset.ready === '1'")


def console_errors(driver) -> list[str]:
    """The page's console messages at error level."""
    return [e["message"] for e in driver.get_log("browser") if e["level"] == "SEVERE"]


def element_pixels(driver, element) -> np.ndarray:
    """(H, W, 3) uint8 screenshot pixels of ``element`` (what the page shows, not ``toDataURL``, which is
    blank for a WebGL canvas without ``preserveDrawingBuffer``)."""
    from PIL import Image

    image = np.asarray(Image.open(io.BytesIO(driver.get_screenshot_as_png())).convert("RGB"))
    r = element.rect
    scale = image.shape[1] / driver.execute_script("return window.innerWidth")
    x0, y0 = int(r["x"] * scale), int(r["y"] * scale)
    return image[y0:y0 + int(r["height"] * scale), x0:x0 + int(r["width"] * scale)]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("page", type=Path, help="a page written by refm view or refm study")
    p.add_argument("-o", "--output", type=Path, required=True, help="the screenshot (.png)")
    p.add_argument("--frame", type=int, default=0, help="the frame to show")
    args = p.parse_args(argv)
    with chromium() as driver:
        open_page(driver, args.page.resolve().as_uri())
        driver.execute_script(f"refmPlayer.seekFrame({args.frame})")
        time.sleep(0.5)
        args.output.write_bytes(driver.get_screenshot_as_png())
        errors = console_errors(driver)
    for e in errors:
        print("console error:", e)
    print(f"wrote {args.output}")
    return 1 if errors else 0


if __name__ == "__main__":
    raise SystemExit(main())
