"""The runtime comparison script on the demo pair: a row per method and K, the medians table, the plot."""

import json

import pytest

from evaluation.compare_runtime import main
from field_files import save_tiny_field
from refm_opt.plugins import registry


def test_quick_comparison_prints_every_method_and_the_plot(tmp_path, capsys):
    field = save_tiny_field(tmp_path / "field", registry().versions.get("semantic_encoder"))
    main(["--quick", "--steps", "1,2", "--max-frames", "60", "--field", str(field), "--plot", str(tmp_path / "e.png"),
          "--converged", "5"])
    lines = capsys.readouterr().out.splitlines()
    rows = [json.loads(line) for line in lines if line.startswith("{") and "summary" not in line]
    refined = [("direct", 1), ("learned", 1), ("learned+direct", 1), ("direct", 2), ("learned", 2),
               ("learned+direct", 2), ("converged", 0)]
    assert [(r["method"], r["steps"]) for r in rows] == [("copy", 0), ("ik", 0)] + refined
    by = {(r["method"], r["steps"]): r for r in rows}
    for key in refined:
        assert by[key]["solve_s"] > 0 and by[key]["energy"] > 0 and by[key]["pen_limb"] >= 0
    for k in (1, 2):
        assert by["learned+direct", k]["energy"] <= by["learned", k]["energy"] + 1e-12
        assert by["converged", 0]["energy"] <= by["direct", k]["energy"] + 1e-12
    assert by["direct", 2]["energy"] <= by["direct", 1]["energy"] + 1e-12  # more direct steps never end higher
    assert by["ik", 0]["curv"] > 0 and by["copy", 0]["pen_limb"] >= 0 and (tmp_path / "e.png").stat().st_size > 1000
    assert any(line.startswith("| learned | 2 |") for line in lines)


def test_end_to_end_and_scaling_rows(tmp_path, capsys):
    field = save_tiny_field(tmp_path / "field", registry().versions.get("semantic_encoder"))
    main(["--quick", "--steps", "4", "--max-frames", "40", "--methods", "direct,learned", "--field", str(field),
          "--end-to-end", "--batch-sizes", "1,3", "--batch-frames", "20", "--batch-processes", "2",
          "--lengths", "30,90"])
    rows = [json.loads(line) for line in capsys.readouterr().out.splitlines() if line.startswith("{")]
    ends = [r for r in rows if "end_to_end_s" in r]
    # learned through the CLI with --field (the tiny field), as in the warm process
    assert [r["method"] for r in ends] == ["direct", "learned"] and all(r["end_to_end_s"] > 0 for r in ends)
    summary = {(r["summary"]["method"], r["summary"]["steps"]): r["summary"] for r in rows if "summary" in r}
    assert [summary[m, 4]["end_to_end_s"] for m in ("direct", "learned")] == [r["end_to_end_s"] for r in ends]
    throughput = [(r["throughput"], r["batch"], r["processes"], r["clips"]) for r in rows if "throughput" in r]
    assert throughput == [("direct", 1, 1, 3), ("learned", 1, 1, 3), ("learned", 3, 1, 3),
                          ("direct", 1, 2, 3), ("learned", 3, 2, 3)]  # the clips dealt into 2 processes: 2 + 1
    assert all(r["clips_per_s"] > 0 and r["energy"] > 0 for r in rows if "throughput" in r)
    energy = {(r["throughput"], r["batch"], r["processes"]): r["energy"] for r in rows if "throughput" in r}
    # The same refinements in other processes, E_pen in process: the same final energies.
    assert energy["direct", 1, 2] == pytest.approx(energy["direct", 1, 1], rel=1e-6)
    assert energy["learned", 3, 2] == pytest.approx(energy["learned", 3, 1], rel=1e-6)
    lengths = [(r["length"], r["frames"]) for r in rows if "length" in r]
    assert lengths == [("direct", 30), ("learned", 30), ("direct", 90), ("learned", 90)]
