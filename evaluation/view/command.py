"""The ``refm view`` and ``refm study`` commands (registered by ``evaluation.plugin``)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from typing import TYPE_CHECKING

from refm_opt.errors import InputError
from refm_opt.io.atomic import atomic_write_all, atomic_write_text
from refm_opt.progress import progress_bar

from evaluation.view.page import page_html, script_json

if TYPE_CHECKING:  # the commands import the readers when they run: plugin loading stays light
    from evaluation.view.panels import PanelBuilder
    from evaluation.view.results import ResultGroup

INPUTS_HELP = ("result files (.glb/.fbx holding the character, or .bvh with --target), or one refm batch output "
               "folder")


def _add_inputs(p: argparse.ArgumentParser, nargs: str) -> None:
    p.add_argument("inputs", nargs=nargs, type=Path, help=INPUTS_HELP)
    p.add_argument("-o", "--output", type=Path, help="the page to write (.html)")
    p.add_argument("--source", type=Path, help="the source clip (default: the one each result's report names)")
    p.add_argument("--target", type=Path, help="the character of BVH results (default: the one their report names)")


def _not_an_input(path: Path, groups: list["ResultGroup"]) -> Path:
    """``path`` if writing it overwrites none of the groups' files (results, sources, characters)."""
    inputs = [p for g in groups for p in (g.source, g.target, *(f for r in g.results for f in (r.path, r.target)))]
    if path.exists() and any(p is not None and p.exists() and path.resolve() == p.resolve() for p in inputs):
        raise InputError("the output would overwrite an input file", path)
    return path


def _checked_output(output: Path | None, groups: list["ResultGroup"]) -> Path:
    """``output`` if it is an .html path that overwrites no input."""
    if output is None:
        raise InputError("give the page to write with -o FILE.html")
    if output.suffix.lower() != ".html":
        raise InputError("the page must end in .html", output)
    return _not_an_input(output, groups)


def configure_view(p: argparse.ArgumentParser) -> None:
    _add_inputs(p, "+")
    p.add_argument("--title", default="refm view", help="the page's title")
    p.add_argument("--serve", action="store_true",
                   help="serve the page on a local http server instead of writing it (each group built when opened)")
    p.add_argument("--host", default="127.0.0.1", help="with --serve: the address to listen on")
    p.add_argument("--port", type=int, default=8765, help="with --serve: the port (0: any free one)")


def run_view(args: argparse.Namespace) -> int:
    from evaluation.view.panels import PanelBuilder
    from evaluation.view.results import find_groups

    groups = find_groups(args.inputs, args.source, args.target)
    builder = PanelBuilder()
    if args.serve:
        return _serve(args, groups, builder)
    output = _checked_output(args.output, groups)
    data = []
    for group in progress_bar(iterable=groups, desc="view", unit="group", disable=len(groups) < 2):
        data.append({"label": group.label, "panels": builder.group_panels(group)})
    page = page_html("view", args.title, {"mode": "view", "groups": data})
    atomic_write_text(output, page)
    results = sum(len(g.results) for g in groups)
    print(f"wrote {output} ({len(page) / 1e6:.1f} MB): {len(groups)} group(s), {results} result(s)")
    return 0


def view_server(groups: list["ResultGroup"], title: str, builder: "PanelBuilder", host: str = "127.0.0.1",
                port: int = 0):
    """The ``--serve`` http server of ``groups`` (not started): the page lists them, each built when first fetched."""
    from evaluation.view.serve import GroupCache, make_server

    def build(n: int) -> bytes:
        return script_json({"panels": builder.group_panels(groups[n])}).encode("utf-8")

    listing = [{"label": g.label, "url": f"groups/{n}.json"} for n, g in enumerate(groups)]
    page = page_html("view", title, {"mode": "view", "groups": listing})
    return make_server(page, GroupCache(len(groups), build), host, port)


def _serve(args: argparse.Namespace, groups: list["ResultGroup"], builder: "PanelBuilder") -> int:
    server = view_server(groups, args.title, builder, args.host, args.port)
    host, port = server.server_address[:2]
    print(f"serving {len(groups)} group(s) at http://{host}:{port}/ (Ctrl-C stops)", flush=True)
    try:
        server.serve_forever()
    except KeyboardInterrupt:
        print("stopped")
    finally:
        server.server_close()
    return 0


def configure_study(p: argparse.ArgumentParser) -> None:
    _add_inputs(p, "*")
    p.add_argument("--key", type=Path, help="the key file to write (default: the page's name with .key.json)")
    p.add_argument("--items", type=int, help="at most this many items, drawn at random (default: every group)")
    p.add_argument("--seed", type=int, default=0, help="seed of the item draw and the result order")
    p.add_argument("--title", default="Retargeting study", help="the page's title")
    p.add_argument("--summarise", nargs=2, type=Path, metavar=("RATINGS", "KEY"),
                   help="print mean ranks per method with intervals from the page's CSV export and the key")
    p.add_argument("--json", type=Path, help="with --summarise: also write the rows as JSON lines")


def run_study(args: argparse.Namespace) -> int:
    if args.summarise:
        return _summarise(args)
    from evaluation.view.panels import PanelBuilder
    from evaluation.view.results import find_groups
    from evaluation.view.study import study_data, study_plan

    if not args.inputs:
        raise InputError("give result files or a batch folder (or --summarise RATINGS KEY)")
    if args.items is not None and args.items < 1:
        raise InputError(f"--items must be at least 1, not {args.items}")
    groups = find_groups(args.inputs, args.source, args.target)
    output = _checked_output(args.output, groups)
    key_path = _not_an_input(args.key or output.with_name(output.stem + ".key.json"), groups)
    if key_path.resolve() == output.resolve():
        raise InputError("the key and the page are the same file", key_path)
    plan, key = study_plan(groups, args.items, args.seed)
    data = study_data(plan, key, PanelBuilder())
    page = page_html("study", args.title, data)
    atomic_write_all({output: page.encode("utf-8"), key_path: json.dumps(key, indent=2).encode("utf-8")})
    print(f"wrote {output} ({len(page) / 1e6:.1f} MB, {len(plan)} items, study {key['study_id']}) and its key {key_path}")
    return 0


def _summarise(args: argparse.Namespace) -> int:
    from evaluation.view.study_summary import read_key, read_ratings, summarise, summary_table

    ratings_path, key_path = args.summarise
    key = read_key(key_path)
    rows = summarise(read_ratings(ratings_path, key), key["criteria"])
    print(summary_table(rows))
    if args.json:
        atomic_write_text(args.json, "".join(json.dumps(r) + "\n" for r in rows))
    return 0
