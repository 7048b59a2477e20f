"""The runtime comparison script on the demo pair: a row per method and K, the medians table, the plot."""

import json

from evaluation.compare_runtime import main
from field_files import save_tiny_field
from refm_opt.plugins import registry


def test_quick_comparison_prints_every_method_and_the_plot(tmp_path, capsys):
    field = save_tiny_field(tmp_path / "field", registry().versions.get("semantic_encoder"))
    main(["--quick", "--steps", "1,2", "--max-frames", "60", "--field", str(field), "--plot", str(tmp_path / "e.png")])
    lines = capsys.readouterr().out.splitlines()
    rows = [json.loads(line) for line in lines if line.startswith("{") and "summary" not in line]
    assert [(r["method"], r["steps"]) for r in rows] == [("ik", 0), ("direct", 1), ("learned", 1), ("direct", 2),
                                                         ("learned", 2)]
    ik = rows[0]
    for r in rows[1:]:
        assert r["solve_s"] > 0 and r["energy"] > 0 and r["pen_limb"] >= 0
    assert rows[3]["energy"] <= rows[1]["energy"] + 1e-12  # more direct steps never end higher
    assert ik["curv"] > 0 and (tmp_path / "e.png").stat().st_size > 1000
    assert any(line.startswith("| learned | 2 |") for line in lines)
