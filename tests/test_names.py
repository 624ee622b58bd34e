"""The left/right naming rules every layer mirrors by (scan2sim/names.py)."""

import pytest

from scan2sim.names import is_left, other_side


@pytest.mark.parametrize("left, right", [("LFCoxa", "RFCoxa"), ("LHTarsus5", "RHTarsus5"), ("arm.L", "arm.R"),
                                         ("leg_L_upper", "leg_R_upper"), ("hand-L", "hand-R"),
                                         ("LeftWing", "RightWing"), ("wing_left", "wing_right")])
def test_each_side_names_the_other(left, right):
    assert other_side(left) == right and other_side(right) == left
    assert is_left(left) and not is_left(right)


@pytest.mark.parametrize("name", ["Thorax", "Head", "Lever", "Rostrum", "abdomen_A1", "x.Lx"])
def test_a_name_without_a_side_has_no_other(name):
    assert other_side(name) is None and not is_left(name)
