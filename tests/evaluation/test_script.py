"""Scripts end with one line for bad input; the library raises InputError, never SystemExit."""

import pytest

from evaluation.script import EXIT_BAD_INPUT, run_script
from refm_opt.data_paths import shared_data
from refm_opt.errors import InputError


def test_missing_shared_data_is_an_input_error_and_a_one_line_exit(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("REFM_DATA", str(tmp_path))
    monkeypatch.chdir(tmp_path)
    with pytest.raises(InputError, match="REFM_DATA"):
        shared_data(None)
    with pytest.raises(SystemExit) as stop:
        run_script(lambda: shared_data(None))
    assert stop.value.code == EXIT_BAD_INPUT and "error: shared data not found" in capsys.readouterr().err
    with pytest.raises(SystemExit) as stop:
        run_script(lambda: None)
    assert stop.value.code == 0
