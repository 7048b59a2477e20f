"""Units: names and factors, the skeleton span, the unit guess."""

import numpy as np
import pytest

from refm_opt.units import guess_unit, skeleton_span, unit_factor, unit_name


def test_names_aliases_and_factors():
    assert unit_factor("cm") == 0.01 and unit_factor("Inches") == 0.0254 and unit_factor(0.5) == 0.5
    assert unit_factor("0.3048") == 0.3048 and unit_name(0.01) == "cm" and unit_name(0.3048) == "0.3048"
    for bad in ("furlong", 0, -1.0, float("nan"), True):
        with pytest.raises(ValueError):
            unit_factor(bad)


def test_span_is_the_longest_bone_path_and_the_guess_aims_at_a_person():
    # a Y: root, a 3-long branch and a 4-long branch: the longest path runs branch to branch (7)
    parents = np.array([-1, 0, 1, 0])
    offsets = np.array([[0, 0, 0], [0, 1, 0], [0, 2, 0], [4, 0, 0]], float)
    assert skeleton_span(parents, offsets) == pytest.approx(7.0)
    assert guess_unit(170.0) == "cm" and guess_unit(1.7) == "m" and guess_unit(67.0) == "in"
    assert guess_unit(1700.0) == "mm" and guess_unit(0.0) == "m"
