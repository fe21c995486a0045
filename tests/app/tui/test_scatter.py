"""The braille scatter renderer (``app.tui.procedures.scatter``): where points, lines, the zero line
and the θ bars land, computed by hand from the documented mapping (``nice_range`` pads
the data range by 8 %, or by 1 around a single value; dot index = round(fraction x
(n - 1)), y counted from the top)."""

from __future__ import annotations

import json
import math

from rich.text import Text

from app.engine.procedures.calibration_save import fit_plot
from app.tui.plot import DOTS
from app.tui.procedures.scatter import (
    Axis,
    FitData,
    FitPoint,
    render_fit,
    render_residuals,
    render_theta,
    theta_range,
)

V = Axis("control voltage Vc", "V")
N = Axis("shaft speed n", "r/min")
AXIS_W = 7  # y tick (6) + "│"


def cells(text: Text, rows: int, first: int = 1) -> list[str]:
    """The canvas rows (after the header row when ``first`` is 1), y axis cut off."""
    return [line[AXIS_W:] for line in text.plain.split("\n")[first:first + rows]]


def bits(char: str) -> int:
    return 0 if char == " " else ord(char) - 0x2800


def has_dot(grid: list[str], x: int, y: int) -> bool:
    return bool(bits(grid[y // 4][x // 2]) & DOTS[y % 4][x % 2])


def style_at(text: Text, line: int, col: int) -> list[str]:
    offset = sum(len(s) + 1 for s in text.plain.split("\n")[:line]) + AXIS_W + col
    return [str(s.style) for s in text.spans if s.start <= offset < s.end]


# Two points (0, 0) and (10, 10) on a 10 x 4 cell canvas (20 x 16 dots): x and y range
# (0, 10.8) (padded 0.8, the low end clamped at 0): x 0 -> dot 0, x 10 -> round(10 / 10.8 *
# 19) = 18; y 0 -> dot row 15, y 10 -> 15 - round(10 / 10.8 * 15) = 1.
TWO = [FitPoint(0.0, 0.0, 5.0, -5.0), FitPoint(10.0, 10.0, 5.0, 5.0)]


def test_points_land_in_their_cells_and_the_rest_stays_blank():
    text = render_fit(TWO, AXIS_W + 10, 6, x=V, y=N)
    grid = cells(text, 4)
    assert [len(row) for row in grid] == [10] * 4
    assert has_dot(grid, 0, 15) and has_dot(grid, 1, 14)  # (0, 0): bottom-left cell
    assert has_dot(grid, 18, 1) and has_dot(grid, 17, 0) and has_dot(grid, 19, 2)
    assert grid[3][0] == chr(0x2800 + 0x04 + 0x20 + 0x40 + 0x80)  # 2 x 2 of its square
    assert grid[0][0] == " " and grid[3][9] == " " and grid[0][1] == " "
    assert "bold cyan" in style_at(text, 4, 0)


def test_the_fit_line_is_dotted_between_the_fitted_ends():
    # fitted 5 at both ends: dot row 15 - round(5 / 10.8 * 15) = 8 (cell row 2, top dots);
    # every other dot from x 0 to 18: the left column of each cell.
    grid = cells(render_fit(TWO, AXIS_W + 10, 6, x=V, y=N), 4)
    assert grid[2] == "⠁" * 10
    assert grid[1] == " " * 10


def test_axis_titles_carry_their_units_and_the_data_ends():
    text = render_fit(TWO, 60, 8, x=V, y=N).plain.split("\n")
    assert len(text) == 8 and all(len(line) <= 60 for line in text)
    assert text[0].startswith("shaft speed n [r/min]") and "┄ fit" in text[0]
    assert "control voltage Vc [V]" in text[-1]
    assert text[-1][AXIS_W:].split()[0] == "0" and text[-1].split()[-1] == "10"
    assert text[1].split("│")[0].strip() == "10.8" and text[6].split("│")[0].strip() == "0"


def test_residuals_stem_from_the_dashed_zero_line():
    # residuals -5 and +5: range ±5.5; zero at 15 - round(0.5 * 15) = 7 (cell row 1, bottom
    # dots), dashes of 2 dots: cells 0, 2, 4 ... hold "⣀". +5 -> 15 - round(10.5 / 11 * 15)
    # = 1 at x 18 (cell 9), -5 -> 15 - round(0.5 / 11 * 15) = 14 at x 0 (cell 0).
    text = render_residuals(TWO, AXIS_W + 10, 6, x=V, y=N)
    grid = cells(text, 4)
    assert grid[1][2:8] == "⣀ ⣀ ⣀ "
    lines = text.plain.split("\n")
    assert [line.split("│")[0].strip() for line in lines[1:5]] == ["+5.5", "0", "", "-5.5"]
    assert all(has_dot(grid, 18, y) for y in range(1, 8))  # the stem up to +5
    assert all(has_dot(grid, 0, y) for y in range(7, 15))  # the stem down to -5
    assert not has_dot(grid, 18, 9) and not has_dot(grid, 0, 4)
    wide = render_residuals(TWO, 70, 6, x=V, y=N).plain.split("\n")
    assert wide[0].startswith("residual = measured − fit [r/min]")
    assert wide[0].endswith("largest |residual| 5 r/min")
    assert "control voltage Vc [V]" in wide[-1]


def test_residual_and_fit_share_the_x_columns():
    pts = [FitPoint(x, 2 * x, 2 * x + 0.1, -0.1) for x in (1.0, 2.0, 4.0)]
    fit = render_fit(pts, 40, 8, x=V, y=N).plain.split("\n")[-1]
    res = render_residuals(pts, 40, 6, x=V, y=N).plain.split("\n")[-1]
    assert fit == res


def test_an_outlier_is_a_cross_and_named_in_the_legend():
    pts = [FitPoint(0.0, 0.0, 0.0, 0.0), FitPoint(10.0, 10.0, 10.0, 0.0),
           FitPoint(5.0, 10.0, 5.0, 5.0, outlier=True)]
    text = render_fit(pts, AXIS_W + 10, 6, x=V, y=N)
    grid = cells(text, 4)
    # x 5 -> round(5 / 10.8 * 19) = 9, y 10 -> dot row 1: the centre and the 4 diagonals
    assert all(has_dot(grid, 9 + dx, 1 + dy) for dx, dy in ((0, 0), (-1, -1), (1, 1),
                                                             (-1, 1), (1, -1)))
    assert not has_dot(grid, 9, 0) and not has_dot(grid, 10, 1)
    assert "bold red" in style_at(text, 1, 4)
    assert "× outlier" in render_fit(pts, 70, 8, x=V, y=N).plain.split("\n")[0]
    assert "× outlier" not in render_fit(pts[:2], 70, 8, x=V, y=N).plain


def test_a_single_point_and_equal_x_sit_in_the_middle_column():
    # one x value 2: range (1, 3), 2 -> round(0.5 * 19) = 10 (cell 5)
    one = render_fit([FitPoint(2.0, 3.0, 3.0, 0.0)], AXIS_W + 10, 6, x=V, y=N)
    assert has_dot(cells(one, 4), 10, 8)  # y 3 in (2, 4): 15 - round(7.5) = 7 ... 8
    assert one.plain.split("\n")[-1].strip() == "control vo"  # too narrow: the title
    ticks = render_fit([FitPoint(2.0, 3.0)], 60, 6, x=V, y=N).plain.split("\n")[-1].split()
    assert ticks == ["control", "voltage", "Vc", "[V]", "2"]  # one x: one tick
    same = [FitPoint(2.0, y, y, 0.0) for y in (1.0, 2.0, 3.0)]
    grid = cells(render_fit(same, AXIS_W + 10, 6, x=V, y=N), 4)
    assert all(set(row[:4] + row[6:]) <= {" "} for row in grid)
    assert all(row[5] != " " for row in (grid[0], grid[3]))
    text = render_residuals(same, AXIS_W + 10, 6, x=V, y=N).plain  # all residuals 0
    assert "nan" not in text and "+1" in text  # the range is ±1, never 0 wide


def test_non_finite_values_are_left_out():
    nan, inf = math.nan, math.inf
    assert render_fit([FitPoint(nan, 1.0), FitPoint(1.0, inf)], 40, 8, x=V, y=N).plain == \
        "no points to plot"
    text = render_fit([FitPoint(1.0, 1.0, nan, nan), FitPoint(2.0, 2.0, 2.0, 0.0)], 40, 8,
                      x=V, y=N).plain
    assert "nan" not in text and "inf" not in text
    assert render_residuals([FitPoint(1.0, 1.0, nan, nan)], 40, 6, x=V, y=N).plain == \
        "no residuals to plot (no fit)"


def test_empty_inputs_say_so():
    assert render_fit([], 40, 8, x=V, y=N).plain == "no points to plot"
    assert render_residuals([], 40, 6, x=V, y=N).plain == "no residuals to plot (no fit)"
    assert render_theta([], 95.0, 40, 5).plain == "θ per catch: no catch weighed yet"


def test_gates_get_their_own_line_and_a_name_at_its_end():
    pts = [FitPoint(n, 26.0 * n + g, 26.0 * n + g, 0.0, group=g)
           for g in (10.0, 20.0, 30.0) for n in (11.0, 50.0)]
    text = render_fit(pts, 60, 8, x=N, y=Axis("discharge q", "g/min"),
                      group=Axis("gate L", "mm"))
    lines = text.plain.split("\n")
    # the three lines end in the top row: their names stacked, highest line first
    assert [line[-3:].strip() for line in lines[1:4]] == ["30", "20", "10"]
    assert "gate L [mm]: ■10 ■20 ■30" in lines[0]
    assert all(len(line) == 60 for line in lines[:-1])


def test_theta_bars_rise_to_theta_and_the_pass_line_is_dotted():
    # θ 100 and 90, pass 95, 2 slots of 10 dots: range (85, 100) -> dot row = 15 - (θ - 85);
    # bars 3 dots wide at x 3..5 and 13..15; the pass line at dot row 5 on even x.
    text = render_theta([100.0, 90.0], 95.0, AXIS_W + 10, 5, slots=2)
    grid = cells(text, 4, first=0)
    assert grid[0] == " ⢸⣿" + " " * 7
    assert grid[1] == "⠂" + chr(0x2800 + 0xB8 + 0x02) + "⣿" + "⠂⠂⠂⠂⠂⠂⠂"
    assert grid[2][6:8] == "⢠⣤"  # the 90 % bar's top (dot rows 10, 11)
    assert grid[3][6:8] == "⢸⣿"
    lines = text.plain.split("\n")
    assert [line.split("│")[0].strip() for line in lines[:4]] == ["100 %", "95 %", "", "85 %"]
    assert "green" in style_at(text, 0, 2) and "bold red" in style_at(text, 3, 7)
    assert lines[4].strip() == "catch"  # no room for the slot numbers beside it
    wide = render_theta([100.0, 90.0], 95.0, AXIS_W + 60, 5, slots=2).plain.split("\n")
    assert wide[4][AXIS_W:].split() == ["1", "catch", "·", "┄", "pass", "≥", "95", "%", "2"]


def test_theta_slots_fill_from_the_left_as_points_arrive():
    # 4 slots of 10 dots: bars at x 3..5 (cells 1, 2), then 13..15 (cells 6, 7)
    one = cells(render_theta([98.0], 95.0, AXIS_W + 20, 5, slots=4), 4, first=0)
    assert one[3] == " ⢸⣿" + " " * 17
    two = cells(render_theta([98.0, 97.0], 95.0, AXIS_W + 20, 5, slots=4), 4, first=0)
    assert two[3] == " ⢸⣿   ⢸⣿" + " " * 12


def test_theta_range_reaches_below_the_lowest_theta_and_the_pass_line():
    assert theta_range([98.0, 99.0], 95.0) == (90.0, 100.0)
    assert theta_range([81.0], 95.0) == (75.0, 100.0)


def test_more_catches_than_dot_columns_show_the_latest():
    # 50 catches on 40 dot columns: catches 11-50, one dot column each
    text = render_theta([97.0] * 50, 95.0, AXIS_W + 20, 5).plain.split("\n")
    assert text[-1][AXIS_W:].split() == ["11", "catch", "50"]
    assert text[3][AXIS_W:] == "⣿" * 20
    # 10 of 200 planned: slots 1-40, the 10 bars in the first 10 dot columns
    early = render_theta([97.0] * 10, 95.0, AXIS_W + 20, 5, slots=200).plain.split("\n")
    assert early[-1][AXIS_W:].split() == ["1", "catch", "40"]
    assert early[3][AXIS_W:] == "⣿" * 5 + " " * 15


def test_the_engine_payload_round_trips_through_json():
    rows = [{"voltage_v": 1.5, "speed_rpm": 3.2, "fitted_rpm": 3.0, "residual_rpm": 0.2,
             "outlier": False}, {"voltage_v": 1.0, "speed_rpm": 0.0, "fitted_rpm": None,
                                 "residual_rpm": None, "outlier": False}]
    payload = fit_plot(rows, x=("voltage_v", "control voltage Vc", "V"),
                       y=("speed_rpm", "shaft speed n", "r/min"), fitted="fitted_rpm",
                       residual="residual_rpm", r2=0.999)
    data = FitData.from_payload(json.loads(json.dumps(payload)))
    assert data is not None and data.x == V and data.y == N and data.group is None
    assert data.r2 == 0.999
    assert data.points == (FitPoint(1.5, 3.2, 3.0, 0.2), FitPoint(1.0, 0.0))
    assert FitData.from_payload({"problems": []}) is None
