"""refm view and refm study: the pages' data, the served page, the blind key, the ranking summary, and the
pages in a real headless Chromium (frames advance, the canvas is drawn, no console errors, nothing left
in the temporary folder)."""

import base64
import json
import re
import tempfile
import threading
import urllib.error
import urllib.request
from pathlib import Path

import numpy as np
import pytest

from browser import chromium
from evaluation.view.headless import console_errors, element_pixels, open_page, wait_for
from refm_opt.batch.items import expand_items
from refm_opt.batch.runner import run_batch
from refm_opt.batch.worker import BatchSettings
from refm_opt.cli import main

METHODS = ["copy", "ik"]


@pytest.fixture(scope="module")
def batch_folder(tmp_path_factory, demo_paths):
    """A refm batch output: the demo clip's first 24 frames on the demo character by copy and ik."""
    root = tmp_path_factory.mktemp("view")
    clip, character = Path(demo_paths[0]), Path(demo_paths[1])
    lines = clip.read_text().splitlines()
    at = next(i for i, line in enumerate(lines) if line.startswith("Frames:"))
    short = root / "walk.bvh"
    short.write_text("\n".join(lines[:at] + ["Frames: 24"] + lines[at + 1:at + 26]) + "\n")
    out = root / "batch"
    result = run_batch(expand_items([str(short)], [str(character)], METHODS), out, BatchSettings(metrics="none"),
                       progress=False)
    assert all(r["ok"] for r in result.rows)
    return out


@pytest.fixture(scope="module")
def view_page(batch_folder):
    page = batch_folder.parent / "view.html"
    assert main(["view", str(batch_folder), "-o", str(page)]) == 0
    return page


def page_data(path: Path) -> dict:
    text = path.read_text(encoding="utf-8")
    return json.loads(re.search(r'<script id="refm-data" type="application/json">(.*?)</script>', text, re.S).group(1))


def int32(b64: str) -> np.ndarray:
    return np.frombuffer(base64.b64decode(b64), "<i4")


def glb_json(b64: str) -> dict:
    data = base64.b64decode(b64)
    length = int.from_bytes(data[12:16], "little")
    return json.loads(data[20:20 + length])


def test_view_page_holds_the_motions_hits_and_metrics(view_page):
    from evaluation.penetration import PenetrationMetric
    from refm_opt.io.loaders import load_target
    from refm_opt.mapping.rig_mapping import map_rig

    text = view_page.read_text(encoding="utf-8")
    assert "three.js 0.187.0" in text and "http://" not in text.split("<script>")[0]  # vendored, no CDN
    data = page_data(view_page)
    (group,) = data["groups"]
    assert group["label"] == "walk.bvh -> mpfb2_average.glb"
    source, *results = group["panels"]
    assert source["kind"] == "skeleton" and source["frames"] == 24
    assert [r["label"] for r in results] == METHODS
    for r in results:
        assert r["frames"] == 24 and glb_json(r["glb"])["meshes"] and len(r["pen_limb"]) == 24
        assert set(r["metrics"]) >= {"pen_limb", "pen_strict", "curv", "sem_sim", "foot_skate"}
        assert all(np.isfinite(r["metrics"][k]) for k in ("pen_limb", "pen_strict", "curv", "foot_skate"))
    # The highlighted vertices are the Pen metric's hits: strict hits per frame / strict query points = strict Pen.
    copy = results[0]
    offsets, vertices = int32(copy["hits"]["strict"]["offsets"]), int32(copy["hits"]["strict"]["vertices"])
    assert offsets.shape == (25,) and offsets[-1] == vertices.size
    character = load_target(next(view_page.parent.glob("batch/*/*.copy.glb")))
    metric = PenetrationMetric(character.character, map_rig(character.skeleton), workers=1)
    assert np.allclose(np.diff(offsets) / metric.num_query[1], copy["pen_strict"], atol=1e-6)
    assert np.isin(vertices, metric.query_ids).all()
    assert (np.diff(int32(copy["hits"]["all"]["offsets"])) >= np.diff(offsets)).all()


def test_view_of_files_and_bad_inputs(batch_folder, tmp_path, capsys):
    files = sorted(str(p) for p in batch_folder.glob("*/*.glb"))
    page = tmp_path / "two.html"
    assert main(["view", *files, "-o", str(page), "--title", "two <results>"]) == 0
    data = page_data(page)
    assert data["title"] == "two <results>" and "<title>two &lt;results&gt;</title>" in page.read_text()
    assert [p["label"] for p in data["groups"][0]["panels"]] == ["source: walk.bvh", "copy", "ik"]
    for argv, message in [
        (["view", str(tmp_path / "none.glb"), "-o", str(tmp_path / "x.html")], "no such result file"),
        (["view", files[0], "-o", str(tmp_path / "x.txt")], "must end in .html"),
        (["view", str(tmp_path), "-o", str(tmp_path / "x.html")], "no refm batch item reports"),
        (["view", files[0]], "-o FILE.html"),
        (["study", *files, "-o", str(tmp_path / "x.html"), "--key", files[0]], "would overwrite an input file"),
    ]:
        assert main(argv) == 2
        assert message in capsys.readouterr().err
    assert not (tmp_path / "x.html").exists()
    bvh = tmp_path / "motion.bvh"
    bvh.write_text((batch_folder.parent / "walk.bvh").read_text())
    assert main(["view", str(bvh), "-o", str(tmp_path / "x.html")]) == 2
    assert "needs its character: give --target" in capsys.readouterr().err


def test_served_page_builds_groups_when_asked(batch_folder):
    from evaluation.view.page import page_html
    from evaluation.view.serve import GroupCache, make_server

    built = []
    cache = GroupCache(1, lambda n: built.append(n) or json.dumps({"panels": []}).encode())
    server = make_server(page_html("view", "t", {"mode": "view", "groups": [{"label": "g", "url": "groups/0.json"}]}),
                         cache, port=0)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    base = f"http://127.0.0.1:{server.server_address[1]}"
    try:
        assert b"groups/0.json" in urllib.request.urlopen(base + "/").read()
        assert built == []
        for _ in range(2):
            assert json.loads(urllib.request.urlopen(base + "/groups/0.json").read()) == {"panels": []}
        assert built == [0]
        for path in ("/groups/1.json", "/groups/x.json", "/../etc/passwd"):
            with pytest.raises(urllib.error.HTTPError, match="404"):
                urllib.request.urlopen(base + path)
    finally:
        server.shutdown()
        server.server_close()


@pytest.fixture(scope="module")
def study(batch_folder):
    page = batch_folder.parent / "study.html"
    assert main(["study", str(batch_folder), "-o", str(page), "--seed", "3"]) == 0
    return page, json.loads(page.with_name("study.key.json").read_text())


def test_study_page_holds_no_method_names(study):
    page, key = study
    data = page_data(page)
    (item,) = data["items"]
    assert [p["label"] for p in item["panels"]] == ["source", "A", "B"]
    assert sorted(o["method"] for o in key["items"][item["id"]]["options"].values()) == sorted(METHODS)
    assert data["study_id"] == key["study_id"]
    # Nothing in the data but the motions' own names: no method, no result or source file name.
    glbs = [p.pop("glb") for p in item["panels"]]
    words = json.dumps(data) + "".join(json.dumps(glb_json(g)) for g in glbs)
    for name in ["copy", "\"ik\"", "walk.ik", "walk.copy", "walk.bvh", "ik+", "batch"]:
        assert name not in words, name
    assert "metrics" not in json.dumps(data) and "hits" not in item["panels"][1]


def test_study_summary_mean_ranks_and_refusals(study, tmp_path, capsys):
    page, key = study
    key_path = page.with_name("study.key.json")
    (item_id,) = key["items"]
    options = key["items"][item_id]["options"]
    lines = ["rater,study,item,criterion,option,rank"]
    for rater, best in (("r1", "A"), ("r2", "A"), ("r3", "B")):
        for criterion in key["criteria"]:
            for option in options:
                lines.append(f"{rater},{key['study_id']},{item_id},{criterion},{option},{1 if option == best else 2}")
    ratings = tmp_path / "ratings.csv"
    ratings.write_text("\n".join(lines) + "\n")
    assert main(["study", "--summarise", str(ratings), str(key_path), "--json", str(tmp_path / "s.jsonl")]) == 0
    rows = [json.loads(line) for line in (tmp_path / "s.jsonl").read_text().splitlines()]
    mean = {(r["criterion"], r["method"]): r["mean_rank"] for r in rows}
    a_method, b_method = options["A"]["method"], options["B"]["method"]
    assert mean[("semantic", a_method)] == pytest.approx(4 / 3) and mean[("smoothness", b_method)] == pytest.approx(5 / 3)
    assert "| semantic |" in capsys.readouterr().out
    for bad, message in [
        (lines[1].replace(key["study_id"], "0" * 12), "line 2: ratings of study"),
        (lines[1].rsplit(",", 1)[0] + ",3", "line 2: rank '3' is not in 1..2"),
        (lines[1].replace(",A,", ",Z,"), "line 2: item item-001 has no option 'Z'"),
        (lines[1] + "\n" + lines[1], "line 3: rater 'r1' ranks item-001 A twice"),
        ("a,b,c", "line 2: expected 6 columns"),
    ]:
        ratings.write_text(lines[0] + "\n" + bad + "\n")
        assert main(["study", "--summarise", str(ratings), str(key_path)]) == 2
        assert f"ratings.csv, {message}" in capsys.readouterr().err


def test_view_page_plays_in_chromium(view_page, batch_folder):
    from selenium.webdriver.support.ui import Select

    with chromium() as driver:
        open_page(driver, view_page.as_uri())
        canvas = driver.find_element("id", "view")
        first = element_pixels(driver, canvas).astype(float)
        # A quarter speed and no loop: the clip neither wraps round nor ends between the wait and the pause (a
        # loaded machine once let it wrap to frame 1 first); at its end it stops by itself.
        Select(driver.find_element("id", "speed")).select_by_value("0.25")
        driver.find_element("id", "loop").click()
        play = driver.find_element("id", "play")
        play.click()
        wait_for(driver, "Number(document.getElementById('counter').dataset.frame) >= 12")
        if play.text == "Pause":
            play.click()  # pause
        frame = int(driver.find_element("id", "counter").get_attribute("data-frame"))
        assert frame >= 12 and driver.find_element("id", "counter").text.startswith(f"frame {frame} / 23")
        later = element_pixels(driver, canvas).astype(float)
        assert later.std(axis=(0, 1)).mean() > 10  # a drawn scene, not a blank canvas
        panel = later.shape[1] // 3
        r, b = later[..., 0], later[..., 2]
        assert ((r > b + 60)[:, panel:]).sum() > 100  # the meshes, with Pen hits in orange and red
        assert ((b > r + 60)[:, :panel]).sum() > 100  # the source skeleton's joints in blue
        assert np.abs(later[:, panel:] - first[:, panel:]).mean() > 0.2  # the result panels move
        captions = driver.find_element("id", "captions").text
        assert "limb Pen" in captions and "copy" in captions and "ik" in captions
        assert console_errors(driver) == []
        # The served page fetches its group over http.
        from evaluation.view.command import view_server
        from evaluation.view.panels import PanelBuilder
        from evaluation.view.results import find_groups

        server = view_server(find_groups([batch_folder]), "served", PanelBuilder())
        threading.Thread(target=server.serve_forever, daemon=True).start()
        try:
            open_page(driver, f"http://127.0.0.1:{server.server_address[1]}/")
            assert "frame 0 / 23" in driver.find_element("id", "counter").text
            assert console_errors(driver) == []
        finally:
            server.shutdown()
            server.server_close()


def test_study_page_ranks_one_item_in_chromium(study, tmp_path):
    from selenium.webdriver.support.ui import Select

    page, key = study
    leftovers = set(Path(tempfile.gettempdir()).glob("org.chromium.Chromium.*"))
    with chromium(download_dir=tmp_path) as driver:
        open_page(driver, page.as_uri())
        driver.find_element("id", "rater").send_keys("tester")
        driver.find_element("id", "next").click()
        assert "rank every result" in driver.find_element("id", "status").text  # incomplete ranks are refused
        for select in driver.find_elements("css selector", "#ranks select"):
            criterion, option = select.get_attribute("name").split(":")
            Select(select).select_by_value("1" if option == "B" else "2")
        driver.find_element("id", "next").click()
        assert "all items ranked" in driver.find_element("id", "status").text
        driver.find_element("id", "export").click()
        csv_text = driver.find_element("id", "csv").get_attribute("value")
        assert console_errors(driver) == []
    # Chromium's singleton socket folder went with the driver's own temporary folder.
    assert set(Path(tempfile.gettempdir()).glob("org.chromium.Chromium.*")) == leftovers
    ratings = tmp_path / "ratings.csv"
    ratings.write_text(csv_text)
    assert len(csv_text.splitlines()) == 1 + 3 * 2 and csv_text.splitlines()[1].startswith(f"tester,{key['study_id']},")
    from evaluation.view.study_summary import read_key, read_ratings, summarise

    rows = summarise(read_ratings(ratings, read_key(page.with_name("study.key.json"))), key["criteria"])
    (item,) = key["items"].values()
    best = {r["method"] for r in rows if r["mean_rank"] == 1.0}
    assert best == {item["options"]["B"]["method"]}


def test_a_missing_source_is_left_out_and_a_wrong_one_refused(batch_folder, tmp_path, capsys):
    from evaluation.view.results import find_groups

    moved = tmp_path / "moved"
    __import__("shutil").copytree(batch_folder, moved)
    for report in moved.rglob("*.json"):
        data = json.loads(report.read_text())
        if "batch" in data:
            data["source"] = str(tmp_path / "gone.bvh")
            data["output"] = str(tmp_path / "nowhere" / Path(data["output"]).name)  # the folder was moved
            report.write_text(json.dumps(data))
    (group,) = find_groups([moved])
    assert group.source is None and all(r.path.is_file() for r in group.results)
    assert main(["view", str(moved), "-o", str(tmp_path / "v.html")]) == 0
    assert [p["kind"] for p in page_data(tmp_path / "v.html")["groups"][0]["panels"]] == ["mesh", "mesh"]
    assert main(["view", str(moved), "-o", str(tmp_path / "w.html"), "--source", str(tmp_path / "none.bvh")]) == 2
    assert "no such source clip" in capsys.readouterr().err
