"""Model -> each format -> Model, for random kinematic trees (hypothesis)."""

import tempfile
from pathlib import Path

import pytest
from hypothesis import given

from scan2sim.exporters.formats import read_model, write_model
from scan2sim.exporters.units import MM_G, SI

from modelcompare import assert_models_equal
from strategies import models

FORMATS = {"json": "model", "sdf": "m.sdf", "mjcf": "m.xml", "urdf": "m.urdf"}


@pytest.mark.parametrize("units", [SI, MM_G], ids=["si", "mm-g"])
@pytest.mark.parametrize("fmt", sorted(FORMATS))
@given(model=models())
def test_round_trip(fmt, units, model):
    if fmt == "json" and units != SI:
        return
    with tempfile.TemporaryDirectory() as d:
        out = write_model(model, Path(d) / FORMATS[fmt], fmt, units=units)
        back = read_model(out, fmt)
    assert_models_equal(model, back, rtol=1e-9)
