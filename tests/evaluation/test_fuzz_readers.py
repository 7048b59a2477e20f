"""Seeded mutation fuzzing of the readers: 2,000 mutants each; only InputError naming file and place escapes."""


import pytest

from evaluation.fuzz_readers import fuzz_reader
from evaluation.fuzz_seeds import READERS, write_seed_files
from fixture_files import TEST_DATA

FBX_SEED = TEST_DATA / "blender" / "fbx" / "chain.fbx"


@pytest.mark.parametrize("name", sorted(READERS))
def test_only_input_errors_naming_file_and_place_escape(tmp_path, name):
    seeds = write_seed_files(tmp_path, FBX_SEED)
    read, json_fields = READERS[name]
    result = fuzz_reader(name, read, seeds[name], tmp_path, mutants=2000, seed=7, json_fields=json_fields)
    print(result.row())  # mutants read, refused, run time
    assert result.mutants == 2000
    assert result.refused > 0
    assert not result.defects, result.defects[:5]
