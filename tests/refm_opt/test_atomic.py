"""Atomic outputs: whole files or none, the old file kept on failure."""

from pathlib import Path

import pytest

from refm_opt.errors import InputError
from refm_opt.io.atomic import atomic_open, atomic_write_all, atomic_write_bytes, atomic_write_text


def _leftovers(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir())


def test_writes_replace_whole_files_and_create_folders(tmp_path):
    out = tmp_path / "new" / "a.txt"
    atomic_write_text(out, "one")
    atomic_write_bytes(out, b"two")
    assert out.read_bytes() == b"two" and _leftovers(out.parent) == ["a.txt"]


def test_a_failing_block_keeps_the_old_file_and_leaves_no_temporary(tmp_path):
    out = tmp_path / "a.txt"
    out.write_text("old")
    with pytest.raises(RuntimeError):
        with atomic_open(out, "w") as fh:
            fh.write("half")
            raise RuntimeError("interrupted")
    assert out.read_text() == "old" and _leftovers(tmp_path) == ["a.txt"]


def test_all_or_nothing_across_files(tmp_path):
    good, bad = tmp_path / "motion.bvh", tmp_path / "is_a_file" / "report.json"
    (tmp_path / "is_a_file").write_text("")
    with pytest.raises(InputError):
        atomic_write_all({good: b"motion", bad: b"{}"})
    assert not good.exists() and _leftovers(tmp_path) == ["is_a_file"]
    atomic_write_all({good: b"motion", tmp_path / "report.json": b"{}"})
    assert good.read_bytes() == b"motion" and (tmp_path / "report.json").read_bytes() == b"{}"
