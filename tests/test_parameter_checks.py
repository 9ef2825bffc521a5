"""gaitlab.errors.check_number: the range check the settings classes share."""

import numpy as np
import pytest

from gaitlab.errors import ParameterError, check_number
from gaitlab.synthesis.mujoco_model import ContactSettings
from gaitlab.synthesis.reference import ReferenceSettings


@pytest.mark.parametrize("value", [0.5, 1, np.float32(0.5), np.int64(1), 2.0])
def test_accepts_finite_numbers_in_range(value):
    check_number("gain", value, "between 0 and 2", low=0, high=2.0, strict_low=True)


@pytest.mark.parametrize("value, bounds", [
    (float("nan"), {}), (float("inf"), {}), ("1", {}), (None, {}),
    (0.0, {"low": 0, "strict_low": True}), (-1e-9, {"low": 0}), (2.5, {"high": 2.0}),
])
def test_refuses_with_the_name_and_the_value(value, bounds):
    with pytest.raises(ParameterError) as e:
        check_number("gain", value, "what it should be", **bounds)
    assert e.value.name == "gain" and e.value.expected == "what it should be"
    assert f"gain={value!r}" in str(e.value)


def test_settings_report_through_it():
    with pytest.raises(ParameterError, match="invalid friction=5.0: expected a coefficient"):
        ContactSettings(friction=5.0).validate()
    with pytest.raises(ParameterError, match="invalid smooth_hz=0.0"):
        ReferenceSettings(smooth_hz=0.0).validate()
    assert ReferenceSettings().validate() == ReferenceSettings()
