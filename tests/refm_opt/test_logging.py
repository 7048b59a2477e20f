"""-v logs the stages with their timings and choices; -q silences progress bars."""

import logging

from refm_opt import progress
from refm_opt.cli import main


def test_verbose_logs_mapping_reference_pose_and_stages(tmp_path, demo_paths, caplog):
    clip, character = demo_paths
    with caplog.at_level(logging.INFO):
        code = main(["-v", "retarget", str(clip), "--target", str(character), "-o", str(tmp_path / "o.bvh"),
                     "--frames", "0:5"])
    assert code == 0
    text = caplog.text
    assert "mapping cc_base" in text and "reference pose from rest" in text
    assert "init copy: 5 frames" in text and "refine none" in text


def test_quiet_disables_every_progress_bar(tmp_path, demo_paths, monkeypatch):
    monkeypatch.setattr(progress, "_QUIET", False)
    assert not progress.progress_bar(total=3).disable
    clip, character = demo_paths
    assert main(["-q", "retarget", str(clip), "--target", str(character), "-o", str(tmp_path / "o.bvh"),
                 "--frames", "0:5"]) == 0
    assert progress.progress_bar(total=3).disable and progress.progress_bar(total=3, disable=False).disable
