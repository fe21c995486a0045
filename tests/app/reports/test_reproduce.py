"""``fertibench reproduce``: structure of the report, the explanation numbers (hand
calculations in the comments), determinism, Markdown, and a bad ``--out``."""

from __future__ import annotations

import math
import re
from html.parser import HTMLParser

import pytest

from app.cli import main
from app.commands.reproduce import build
from app.reports import paper_granular, paper_liquid
from app.reports.reproduce import PAPER_COLUMNS, Reproduction, render_html, render_md

#: table id -> the first cell of each of its rows, as the paper's tables list them
EXPECTED_ROWS = {
    "granular-table-1": [f"n at {v:g} V [r/min]" for v in paper_granular.TABLE1_V],
    "granular-table-2": ["[4, 5) V at 50 r/min", "[3, 4) V at 35 r/min",
                         "[2, 3) V at 19 r/min", "[1.5, 2) V at 6.5 r/min"],
    "granular-response": ["pid response time at 50 r/min", "ga-pid response time at 50 r/min",
                          "pso-pid response time at 50 r/min",
                          "pso-ga-pid response time at 50 r/min",
                          "segmented PSO-GA-PID, mean response time over the segments"],
    "granular-rastrigin": ["ga on G16 (100 iterations, 50 individuals)",
                           "pso on G16 (100 iterations, 50 individuals)",
                           "pso-ga on G16 (100 iterations, 50 individuals)"],
    "granular-table-3": [f"{n} r/min, 1 min" for n, *_ in paper_granular.TABLE3],
    "granular-constant-speed": ["target 251 g/min", "target 719 g/min", "target 1110 g/min",
                                "precision theta (G17)"],
    "granular-presets": ["200 kg/h manual preset (N = 2, L = 10 mm)",
                         "3 r/min (lowest segment's reference)"],
    "liquid-cohen-coon": ["Kp", "Ti [s]", "Td [s]", "Ki [1/s], Kd [s]",
                          "ultimate gain Ku (P only)", "closed loop at 0.6 m³/h, 150 s"],
    **{f"liquid-table-{i}": ["PID", "BP-PID", "BA-BP-PID", "PID positional (fair baseline)"]
       for i in (1, 2, 3, 4)},
    "liquid-fair-baseline": ["0.3 m³/h", "0.6 m³/h", "0.8 m³/h"],
    "liquid-ba": ["ITAE stabilises"],
    "liquid-engine-loop": ["PID (incremental, formula gains)", "BA-BP-PID"],
}
FIGURES = ("granular-fig-table1", "granular-fig-table2", "granular-fig-bench",
           "granular-fig-steps", "granular-fig-rastrigin", "liquid-fig-cohen-coon",
           "liquid-fig-7", "liquid-fig-9", "liquid-fig-10", "liquid-fig-11", "liquid-fig-6")


class _Tables(HTMLParser):
    """Collects each paper table's header and rows, and which figures hold an <svg>."""

    def __init__(self) -> None:
        super().__init__()
        self.tables: dict[str, list[list[str]]] = {}
        self.heads: dict[str, list[str]] = {}
        self.figures: dict[str, int] = {}
        self.scripts = 0
        self._table: str | None = None
        self._figure: str | None = None
        self._cell: list[str] | None = None
        self._row: list[str] = []
        self._in_head = False

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "script":
            self.scripts += 1
        if tag == "table" and "data-table" in a:
            self._table = a["data-table"]
            self.tables[self._table], self.heads[self._table] = [], []
        elif tag == "figure":
            self._figure = a.get("data-figure")
            self.figures[self._figure] = 0
        elif tag == "svg" and self._figure is not None:
            self.figures[self._figure] += 1
        elif tag == "thead":
            self._in_head = True
        elif tag == "tr":
            self._row = []
        elif tag in ("td", "th") and self._table is not None:
            self._cell = []

    def handle_endtag(self, tag):
        if tag in ("td", "th") and self._cell is not None:
            self._row.append("".join(self._cell))
            self._cell = None
        elif tag == "tr" and self._table is not None:
            if self._in_head:
                self.heads[self._table] = self._row
            else:
                self.tables[self._table].append(self._row)
        elif tag == "thead":
            self._in_head = False
        elif tag == "table":
            self._table = None
        elif tag == "figure":
            self._figure = None

    def handle_data(self, data):
        if self._cell is not None:
            self._cell.append(data)


@pytest.fixture(scope="module")
def rep() -> Reproduction:
    return build(0)  # the command's own budget (~12 s with the compiled kernels cached)


@pytest.fixture(scope="module")
def parsed(rep) -> _Tables:
    p = _Tables()
    p.feed(render_html(rep))
    return p


def test_every_paper_table_with_its_rows_and_columns(parsed):
    for table_id, first_cells in EXPECTED_ROWS.items():
        assert table_id in parsed.tables, table_id
        assert [r[0] for r in parsed.tables[table_id]] == first_cells, table_id
    for table_id in EXPECTED_ROWS:
        if table_id not in ("liquid-fair-baseline", "liquid-engine-loop"):
            assert parsed.heads[table_id] == list(PAPER_COLUMNS), table_id
            # the paper's value, ours twice and an explanation in every row
            assert all(all(cell.strip() for cell in row) for row in parsed.tables[table_id])


def test_every_figure_is_an_svg_and_no_script(parsed):
    assert {f: parsed.figures.get(f) for f in FIGURES} == dict.fromkeys(FIGURES, 1)
    assert parsed.scripts == 0


def test_cohen_coon_numbers(rep, parsed):
    # Kp = T/(K tau) (4/3 + tau/(4T)) = 0.605 x (1.33333 + 0.41322) = 1.05667
    assert rep.facts["cc_kp"] == pytest.approx(1.05667, abs=1e-5)
    assert rep.facts["cc_ti_s"] == pytest.approx(9.591, abs=1e-3)
    assert rep.facts["cc_td_s"] == pytest.approx(1.6776, abs=1e-4)
    # w tau + atan(w T) = pi -> w = 0.3688 rad/s, Ku = sqrt(1 + (w T)^2) = 1.6708
    assert rep.facts["ultimate_gain"] == pytest.approx(1.6708, abs=1e-4)
    assert rep.facts["paper_kp"] == 1.71 > rep.facts["ultimate_gain"]
    kp = parsed.tables["liquid-cohen-coon"][0]
    assert kp[1:4] == ["1.71", "1.057", "1.057 (the engine's pid)"]
    assert "ultimate gain 1.671" in kp[4]
    # and the printed gains do not settle on the exact delay: a limit cycle
    assert rep.facts["printed_tail_pp_m3_h"] > 0.3


def test_granular_explanation_numbers(rep, parsed):
    f = rep.facts
    # P-only limit at 100 ms: a = e^-0.1 = 0.904837, (1 + a) / (15.71 (1 - a)) = 1.27414
    assert f["p_only_limit"] == pytest.approx(1.27414, abs=1e-5)
    # 98 % of 50 r/min at full voltage: -ln(1 - 49/58.23) = 1.842 s -> 1.9 s on the grid
    assert f["bound_50_s"] == pytest.approx(1.9, abs=1e-9)
    assert all(f[f"settle_{n}_s"] >= 1.9 - 1e-9 or f[f"settle_{n}_s"] == -1.0
               for n in ("pid", "ga-pid", "pso-pid", "pso-ga-pid"))
    # 200 kg/h over 2 motors = 1666.67 g/min each; (1666.67 + 28.909 - 11.075) / 26.0226
    assert f["preset_200_needs_rpm"] == pytest.approx(64.732, abs=1e-3)
    assert f["max_speed_rpm"] == pytest.approx(58.23, abs=1e-9)
    # 3 r/min needs (3 + 20.32) / 15.71 = 1.4844 V < 1.5 V; 1.5 V gives 3.245 r/min
    assert f["voltage_for_3rpm_v"] == pytest.approx(1.48441, abs=1e-5)
    assert f["speed_at_stop_rpm"] == pytest.approx(3.245, abs=1e-9)
    # G Table 3 at 3 r/min: |60.56 - 59.67| / 59.67 = 1.4915 % (printed 1.46 %)
    assert f["table3_error_3"] == pytest.approx(1.4915, abs=1e-4)
    # G4 inverted for the constant-speed target: (251 + 28.909 - 11.075) / 26.0226
    assert f["constant_speed_rpm_251"] == pytest.approx(10.3308, abs=1e-4)
    assert f["constant_speed_theta_mean"] > 99.9  # the control alone, G4 exact
    assert "1.27, the P-only stability limit" in parsed.tables["granular-table-2"][0][4]
    assert "refused" in parsed.tables["granular-presets"][0][3]
    assert "64.7 r/min" in parsed.tables["granular-presets"][0][3]


def test_fair_baseline_shows_the_inflated_lead(rep, parsed):
    f = rep.facts
    for r in (0.3, 0.6, 0.8):
        inc, pos = f[f"lead_itae_incremental_{r:g}"], f[f"lead_itae_positional_{r:g}"]
        assert inc > pos > 1.0  # BA-BP-PID still leads, by less
    # the 1.5-1.9x
    assert 1.5 <= f["lead_inflation_min"] <= f["lead_inflation_max"] <= 1.9
    row = parsed.tables["liquid-fair-baseline"][1]
    lead = f["lead_itae_incremental_0.6"] / f["lead_itae_positional_0.6"]
    assert row[5] == f"{lead:.2f}x"


def test_liquid_loop_is_the_engines_cycle(rep):
    # The engine's cycle on the simulator's physics (noise off) follows the offline loop
    # to the VFD's command resolution: 0.01 Hz of 400 Hz = 2.5e-5 m^3/h, half a count
    # 1.25e-5 m^3/h.
    for i in (0, 1):
        assert rep.facts[f"engine_cycle_max_diff_{i}"] < 1.25e-5


def test_deterministic(rep):
    # The granular section again, the liquid one at a small budget twice (same seed):
    # the same bytes.
    g, _, _ = paper_granular.section(0)
    assert render_html(Reproduction(0, [g, rep.sections[1]], rep.budgets)) == render_html(rep)
    a, _, _ = paper_liquid.section(3, ba_iterations=5)
    b, _, _ = paper_liquid.section(3, ba_iterations=5)
    assert render_html(Reproduction(3, [a], [])) == render_html(Reproduction(3, [b], []))


def test_markdown_variant(rep):
    md = render_md(rep)
    assert md.count("\n### ") == len(EXPECTED_ROWS) + 1  # + the budgets table
    assert "| Kp | 1.71 | 1.057 |" in md
    assert md.count("**Figure: ") == len(FIGURES)
    assert "<svg" not in md


@pytest.mark.parametrize("out, message", [
    ("{tmp}/missing/report.html", "directory {tmp}/missing does not exist"),
    ("{tmp}", "is a directory"),
    ("/proc/fertibench-report.html", "cannot write"),
])
def test_bad_out_is_refused_before_any_work(tmp_path, capsys, out, message):
    path = out.format(tmp=tmp_path)
    assert main(["reproduce", "--out", path]) == 2
    err = capsys.readouterr().err
    assert err.startswith("fertibench reproduce: error: --out ")
    assert message.format(tmp=tmp_path) in err
    assert "Traceback" not in err


def test_command_writes_the_file(tmp_path, capsys, monkeypatch, rep):
    # the command path end to end, with the build replaced by the fixture's result
    monkeypatch.setattr("app.commands.reproduce.build", lambda seed: rep)
    (tmp_path / "old.html").write_text("old", encoding="utf-8")
    assert main(["reproduce", "--out", str(tmp_path / "old.html"), "--format", "md"]) == 0
    assert (tmp_path / "old.html").read_text(encoding="utf-8") == render_md(rep)
    capsys.readouterr()
    out = tmp_path / "r.md"
    assert main(["reproduce", "--out", str(out)]) == 0
    assert out.read_text(encoding="utf-8") == render_md(rep)
    line = capsys.readouterr().out
    assert re.match(r"wrote .*r\.md \(md, 15 tables, 11 figures, seed 0\) in \d+\.\d s", line)
    assert math.isfinite(float(line.rsplit(" in ", 1)[1].split()[0]))


def test_a_failed_build_leaves_no_empty_report(tmp_path, monkeypatch, capsys):
    def boom(seed):
        raise RuntimeError("tuning failed")
    monkeypatch.setattr("app.commands.reproduce.build", boom)
    out = tmp_path / "r.html"
    assert main(["reproduce", "--out", str(out)]) == 2
    assert not out.exists()
    assert "tuning failed" in capsys.readouterr().err
