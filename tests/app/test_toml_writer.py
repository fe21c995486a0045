"""The tiny TOML writer round-trips through tomllib."""

import math
import tomllib

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from app import _toml
from control.schedule import PAPER_TABLE2, GainSchedule


def test_schedule_layout_round_trips():
    data = PAPER_TABLE2.to_dict()
    text = _toml.dumps(data, header="paper table 2\nsecond line")
    assert text.startswith("# paper table 2\n# second line\n")
    assert "[[segments]]" in text
    assert tomllib.loads(text) == data
    assert GainSchedule.from_dict(tomllib.loads(text)) == PAPER_TABLE2


def test_scalars_nested_tables_and_special_floats():
    data = {"name": 'quote " and \\ and é\n\x7f\x00\x1f\t', "flag": True, "n": -3, "x": 1e-300,
            "big": 1.5e300, "lst": [1.0, 2.5], "empty": [],
            "table": {"a": 1, "inner": {"b": "c"}}, "odd key": 2,
            "rows": [{"v": 1.0}, {"v": 2.0, "sub": {"w": False}}]}
    assert tomllib.loads(_toml.dumps(data)) == data
    special = tomllib.loads(_toml.dumps({"a": math.inf, "b": -math.inf, "c": math.nan}))
    assert special["a"] == math.inf and special["b"] == -math.inf and math.isnan(special["c"])


def test_unsupported_values_raise_naming_the_key():
    with pytest.raises(ValueError, match="gain"):
        _toml.dumps({"gain": None})
    with pytest.raises(ValueError, match="mapping"):
        _toml.dumps([1, 2])


floats = st.floats(allow_nan=False, allow_infinity=False)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.fixed_dictionaries({"low": floats, "kp": floats, "ki_per_s": floats,
                                       "note": st.text(max_size=8)}), min_size=1, max_size=4))
def test_round_trip_property(rows):
    data = {"key": "voltage_v", "segments": rows}
    assert tomllib.loads(_toml.dumps(data)) == data
