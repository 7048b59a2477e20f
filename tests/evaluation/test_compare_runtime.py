"""The runtime comparison script on the demo pair: a row per method and K, the medians table, the plot."""

import json

import numpy as np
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
          "--lengths", "30,90", "--vertex-levels", "0,1"])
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
    vertices = [(r["vertex_run"], r["subdivisions"], r["vertices"]) for r in rows if "vertex_run" in r]
    assert [v[:2] for v in vertices] == [("direct", 0), ("learned", 0), ("direct", 1), ("learned", 1)]
    assert vertices[2][2] > 3 * vertices[0][2]  # each triangle into four
    assert all(r["first_s"] > 0 and r["solve_s"] > 0 and r["energy"] > 0 for r in rows if "vertex_run" in r)


def test_a_subdivided_character_keeps_its_surface_and_skinning(demo_target):
    from evaluation.runtime_scaling import subdivided
    from refm_opt.skinning import dense_weight_rows

    character = demo_target.character
    finer = subdivided(character, 1)
    V = len(character.vertices)
    assert len(finer.faces) == 4 * len(character.faces)
    np.testing.assert_array_equal(finer.vertices[:V], character.vertices)  # the originals first, then midpoints
    np.testing.assert_allclose(finer.skin_weights.sum(axis=1), 1.0)
    ids = np.arange(0, V, 97)
    np.testing.assert_allclose(dense_weight_rows(finer, ids), dense_weight_rows(character, ids), atol=1e-12)
    a, b = character.faces[0, :2]  # the midpoint of the first face's first edge lies between its vertices
    mid = np.flatnonzero(np.all(np.isclose(finer.vertices, (character.vertices[a] + character.vertices[b]) / 2), axis=1))
    assert mid.size >= 1 and mid[0] >= V
