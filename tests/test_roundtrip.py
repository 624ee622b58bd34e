"""Model -> each format -> Model, for random kinematic trees (hypothesis)."""

import tempfile
from pathlib import Path

import pytest
from hypothesis import given

from scan2sim.exporters.formats import read_model, write_model
from scan2sim.exporters.units import MM_G, SI, Units, to_units

from modelcompare import assert_models_equal
from strategies import models

FORMATS = {"json": "model", "sdf": "m.sdf", "mjcf": "m.xml", "urdf": "m.urdf"}


@pytest.mark.parametrize("units", [SI, MM_G], ids=["si", "mm-g"])
@pytest.mark.parametrize("fmt", sorted(FORMATS))
@given(model=models())
def test_round_trip(fmt, units, model):
    if fmt == "json" and units != SI:
        return
    if fmt == "mjcf" and units == SI:
        # MuJoCo refuses inertias below 1e-14 (and the writer says so): in SI, use a
        # body of human rather than insect size.
        model = to_units(model, Units("x100", 100.0, 1e6))
    with tempfile.TemporaryDirectory() as d:
        out = write_model(model, Path(d) / FORMATS[fmt], fmt, units=units)
        back = read_model(out, fmt)
    assert_models_equal(model, back, rtol=1e-9)
