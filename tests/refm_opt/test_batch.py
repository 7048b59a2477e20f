"""refm batch: items and names, manifests, resume by config hash, failures, interruption, pool and Ray backends."""

import json
import shutil
from pathlib import Path

import pytest

from refm_opt.batch import runner
from refm_opt.batch.items import expand_items, read_manifest
from refm_opt.batch.runner import run_batch
from refm_opt.batch.worker import BatchSettings
from refm_opt.cli import main
from refm_opt.errors import InputError

FAST = BatchSettings(metrics="none")


@pytest.fixture
def inputs(tmp_path, demo_paths):
    """Two short clips in two folders with the same stem, and the demo character."""
    clip, character = Path(demo_paths[0]), Path(demo_paths[1])
    text = clip.read_text().splitlines()
    frames_at = next(i for i, line in enumerate(text) if line.startswith("Frames:"))
    short = text[:frames_at] + ["Frames: 12"] + text[frames_at + 1:frames_at + 2] + text[frames_at + 2:frames_at + 14]
    clips = []
    for folder in ("a", "b"):
        (tmp_path / folder).mkdir()
        path = tmp_path / folder / "walk.bvh"
        path.write_text("\n".join(short) + "\n")
        clips.append(path)
    return clips, character


def test_names_are_predictable_and_unique(inputs, tmp_path):
    clips, character = inputs
    items = expand_items([str(tmp_path / "*" / "walk.bvh")], [str(character)], ["copy", "ik+direct:free/rest"])
    assert [i.name for i in items] == ["mpfb2_average/a_walk.copy", "mpfb2_average/a_walk.ik+direct-free-rest",
                                       "mpfb2_average/b_walk.copy", "mpfb2_average/b_walk.ik+direct-free-rest"]
    with pytest.raises(InputError, match="no source file matches"):
        expand_items([str(tmp_path / "*.fbx")], [str(character)], ["copy"])


def test_manifests_in_csv_and_toml(inputs, tmp_path):
    clips, character = inputs
    (tmp_path / "m.csv").write_text(f"source,target,method,frames\na/walk.bvh,{character},copy,0:6\n"
                                    f"b/walk.bvh,{character},ik,\n")
    items = read_manifest(tmp_path / "m.csv")
    assert [(i.method, i.options) for i in items] == [("copy", (("frames", "0:6"),)), ("ik", ())]
    assert items[0].source == tmp_path / "a" / "walk.bvh" and items[0].name.endswith("a_walk.copy.frames=0:6")
    (tmp_path / "m.toml").write_text(f'[[item]]\nsource = "a/walk.bvh"\ntarget = "{character}"\nmethod = "ik"\n')
    assert read_manifest(tmp_path / "m.toml")[0].method == "ik"
    (tmp_path / "bad.csv").write_text(f"source,target,speed\na/walk.bvh,{character},2\n")
    with pytest.raises(InputError, match=r"bad.csv row 2.*speed"):
        read_manifest(tmp_path / "bad.csv")
    (tmp_path / "gone.csv").write_text(f"source,target\nc/walk.bvh,{character}\n")
    with pytest.raises(InputError, match="does not exist"):
        read_manifest(tmp_path / "gone.csv")


def test_csv_manifest_as_excel_saves_it_and_malformed_ones(inputs, tmp_path):
    clips, character = inputs
    excel = tmp_path / "excel.csv"  # Excel's "CSV UTF-8": a byte order mark and CRLF line ends
    excel.write_bytes(b"\xef\xbb\xbf" + f"source,target,method\r\na/walk.bvh,{character},ik\r\n".encode())
    assert [(i.source, i.method) for i in read_manifest(excel)] == [(tmp_path / "a" / "walk.bvh", "ik")]
    latin1 = tmp_path / "latin1.csv"
    latin1.write_bytes(f"source,target\na/walk.bvh,{character}\n# Hüfte\n".encode("latin-1"))
    with pytest.raises(InputError, match=r"latin1.csv, byte \d+: the manifest is not UTF-8 text"):
        read_manifest(latin1)
    huge = tmp_path / "huge.csv"
    huge.write_text(f"source,target\na/walk.bvh,{character}\n\"{'x' * 200_000}\",y\n")
    with pytest.raises(InputError, match=r"huge.csv, line 3: malformed CSV \(field larger than field limit"):
        read_manifest(huge)


def test_batch_writes_every_item_and_resumes_by_config_hash(inputs, tmp_path, monkeypatch):
    clips, character = inputs
    out = tmp_path / "out"
    items = expand_items([str(c) for c in clips], [str(character)], ["copy", "ik"])
    result = run_batch(items, out, FAST, progress=False)
    assert len(result.rows) == 4 and not result.failed
    for item in items:
        report = json.loads(item.report(out).read_text())
        assert Path(report["output"]).is_file() and report["batch"]["item"] == item.name
    assert (out / "summary.csv").read_text().count("\n") == 5 and not (out / "failures.csv").exists()
    first = {i.name: i.output(out, ".glb").stat().st_mtime_ns for i in items}

    def no_rerun(*args, **kwargs):
        raise AssertionError("an item with an unchanged config hash ran again")

    monkeypatch.setattr(runner, "run_item", no_rerun)
    again = run_batch(items, out, FAST, progress=False)
    assert again.skipped == 4 and not again.rows
    assert {i.name: i.output(out, ".glb").stat().st_mtime_ns for i in items} == first
    assert "Per item" in (out / "summary.md").read_text() and (out / "summary.md").read_text().count("walk.") >= 4


def test_changed_input_reruns_only_its_items(inputs, tmp_path):
    clips, character = inputs
    out = tmp_path / "out"
    items = expand_items([str(c) for c in clips], [str(character)], ["copy"])
    run_batch(items, out, FAST, progress=False)
    clips[1].write_text(clips[1].read_text().replace("0.0", "0.5", 3))
    result = run_batch(items, out, FAST, progress=False)
    assert result.skipped == 1 and [r["item"] for r in result.rows] == [items[1].name]


def test_failed_items_are_collected_and_the_batch_goes_on(inputs, tmp_path, capsys):
    clips, character = inputs
    broken = tmp_path / "c" / "broken.bvh"
    broken.parent.mkdir()
    broken.write_text("HIERARCHY\nROOT Hips\n{\n")
    out = tmp_path / "out"
    code = main(["-q", "batch", "--sources", str(clips[0]), str(broken), "--targets", str(character), "-o", str(out),
                 "--metrics", "none"])
    assert code == 1
    failures = (out / "failures.csv").read_text()
    assert "broken.bvh" in failures and failures.count("\n") == 2
    assert not list((out / "mpfb2_average").glob("broken*"))  # no partial output
    assert (out / "mpfb2_average" / "walk.copy.glb").is_file()
    assert "1 failed" in capsys.readouterr().out


def test_interrupted_batch_keeps_complete_items_and_resumes(inputs, tmp_path, monkeypatch):
    clips, character = inputs
    out = tmp_path / "out"
    items = expand_items([str(c) for c in clips], [str(character)], ["copy"])
    real = runner.run_item
    calls = []

    def interrupted(item, *args):
        calls.append(item.name)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(item, *args)

    monkeypatch.setattr(runner, "run_item", interrupted)
    with pytest.raises(KeyboardInterrupt):
        run_batch(items, out, FAST, progress=False)
    assert items[0].report(out).is_file() and not items[1].report(out).exists()
    assert not list(out.rglob("*.tmp*"))
    monkeypatch.setattr(runner, "run_item", real)
    result = run_batch(items, out, FAST, progress=False)
    assert result.skipped == 1 and [r["item"] for r in result.rows] == [items[1].name]


def _outputs(folder: Path) -> dict:
    return {p.relative_to(folder): p.read_bytes() for p in sorted(folder.rglob("*.glb"))}


def test_two_workers_write_what_one_writes(inputs, tmp_path):
    clips, character = inputs
    items = expand_items([str(c) for c in clips], [str(character)], ["copy", "ik"])
    run_batch(items, tmp_path / "one", FAST, jobs=1, progress=False)
    result = run_batch(items, tmp_path / "two", FAST, jobs=2, progress=False)
    assert not result.failed
    assert _outputs(tmp_path / "one") == _outputs(tmp_path / "two")


def test_ray_backend_writes_what_the_pool_writes(inputs, tmp_path):
    pytest.importorskip("ray", reason='the Ray backend needs pip install "refm[ray]"')
    clips, character = inputs
    items = expand_items([str(c) for c in clips], [str(character)], ["copy"])
    run_batch(items, tmp_path / "pool", FAST, jobs=2, progress=False)
    result = run_batch(items, tmp_path / "ray", FAST, jobs=2, backend="ray", progress=False)
    assert not result.failed and len(result.rows) == 2
    assert _outputs(tmp_path / "pool") == _outputs(tmp_path / "ray")
    shutil.rmtree(tmp_path / "ray")


def test_the_config_hash_covers_the_models_and_the_plugins_code(inputs):
    """The packaged encoder and field and the plugin packages' code (the learned refinement, the report
    metrics) are versions the hash covers: retraining the field reruns the learned items."""
    import hashlib

    from learned.shipped import shipped_field_path
    from refm_opt.batch.fingerprint import item_hash
    from refm_opt.plugins import registry

    versions = registry().versions
    assert {"semantic_encoder", "learned_code", "evaluation_code"} <= set(versions)
    field = shipped_field_path()
    field_file = field.with_name(field.name + ".safetensors")
    if field_file.is_file():
        assert versions["refinement_field"] == hashlib.sha256(field_file.read_bytes()).hexdigest()
    clips, character = inputs
    item = expand_items([str(clips[0])], [str(character)], ["ik+learned"])[0]
    before = item_hash(item, FAST.hashed(), {})
    for name in ("refinement_field", "learned_code", "evaluation_code"):
        saved = versions.get(name)
        versions[name] = "retrained"
        try:
            assert item_hash(item, FAST.hashed(), {}) != before, name
        finally:
            versions[name] = saved
    assert item_hash(item, FAST.hashed(), {}) == before
