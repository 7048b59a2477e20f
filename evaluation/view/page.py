"""One self-contained HTML page: the vendored three.js, the player and the page's script inlined, the data embedded.

Chromium refuses module scripts and ``fetch`` on ``file://`` pages, so
everything a page needs is inside it as classic scripts, and its data (the
panels with their base64 GLBs) is a JSON script element. A served page
(``refm view --serve``) is the same page whose groups carry a ``url`` instead
of their panels.
"""

from __future__ import annotations

import html
import json
import re
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

HERE = Path(__file__).parent
BUNDLE = HERE / "vendor" / "three.bundle.min.js"
PAGES = {"view": ("view_body.html", "view.js"), "study": ("study_body.html", "study.js")}


def _asset(name: str) -> str:
    return (HERE / name).read_text(encoding="utf-8")


def _script(text: str, name: str) -> str:
    """``text`` checked to be safe inside a <script> element."""
    if re.search(r"</script|<!--", text, re.IGNORECASE):
        raise ValueError(f"{name} holds '</script' or '<!--' and cannot be inlined")
    return text


def script_json(data: dict) -> str:
    """``data`` as JSON for a <script type="application/json"> element (``<`` escaped, so no tag can close it)."""
    return json.dumps(data, separators=(",", ":"), allow_nan=False).replace("<", "\\u003c")


def _version() -> str:
    try:
        return version("refm")
    except PackageNotFoundError:
        return "unknown"


def page_html(kind: str, title: str, data: dict) -> str:
    """The page of ``kind`` (``view`` or ``study``) with ``data`` embedded (module notes)."""
    body, app = PAGES[kind]
    parts = {
        "version": _version(),
        "title": html.escape(title),
        "css": _asset("page.css"),
        "body": _asset(body).replace("@@controls@@", _asset("controls.html").rstrip("\n")),
        "data": script_json({"title": title, **data}),
        "three": _script(BUNDLE.read_text(encoding="utf-8"), BUNDLE.name),
        "player": _script(_asset("player.js"), "player.js"),
        "app": _script(_asset(app), app),
    }
    # One pass, so no inserted text is scanned for markers again.
    return re.sub(r"@@(\w+)@@", lambda m: parts[m.group(1)], _asset("page.html"))
