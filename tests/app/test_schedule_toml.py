"""Schedules written as TOML (tomli-w, ``tune --out``) read back to the same schedule."""

import tomllib

from hypothesis import given, settings
from hypothesis import strategies as st

from app.commands.tune import toml_with_header
from control.schedule import PAPER_TABLE2, GainSchedule


def test_schedule_layout_round_trips_under_its_header():
    data = PAPER_TABLE2.to_dict()
    text = toml_with_header(data, "paper table 2\nsecond line")
    assert text.startswith("# paper table 2\n# second line\n")
    assert "segments = [" in text  # tomli-w writes each segment as one inline table
    assert tomllib.loads(text) == data
    assert GainSchedule.from_dict(tomllib.loads(text)) == PAPER_TABLE2


floats = st.floats(allow_nan=False, allow_infinity=False)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.fixed_dictionaries({"low": floats, "kp": floats, "ki_per_s": floats,
                                       "note": st.text(max_size=8)}), min_size=1, max_size=4))
def test_round_trip_property(rows):
    data = {"key": "voltage_v", "segments": rows}
    assert tomllib.loads(toml_with_header(data, "h")) == data
