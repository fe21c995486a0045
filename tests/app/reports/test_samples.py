"""The committed sample reports (tests/app/reports/samples/) match what the code renders.

The samples come from the deterministic sample runs of ``conftest.py`` (seeded bench,
fixed clock). After an intended change to a report or a procedure, regenerate them with
``FERTIBENCH_REGEN_SAMPLES=1 .venv/bin/pytest tests/app/reports/test_samples.py`` and
review the diff.

Numbers are compared to 10 significant digits: a fit's last bits depend on the BLAS
build and the CPU (1e-15 relative differences between machines), not on the code.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import pytest

from app.engine.recorder import read_cycle_log
from app.reports import FORMATS, render
from tests.app.reports.conftest import SAMPLES

SAMPLE_DIR = Path(__file__).parent / "samples"
REGENERATE = os.environ.get("FERTIBENCH_REGEN_SAMPLES") == "1"
_FLOAT = re.compile(r"-?\d+\.\d+(?:[eE][-+]?\d+)?")


def _digits(text: str) -> str:
    """``text`` with every decimal number rounded to 10 significant digits."""
    return _FLOAT.sub(lambda m: f"{float(m.group()):.10g}", text)


@pytest.mark.parametrize("kind", list(SAMPLES))
@pytest.mark.parametrize("fmt", FORMATS)
def test_committed_sample_matches(samples, kind, fmt):
    sample = samples[kind]
    text = render(*sample.inputs(), read_cycle_log(sample.log_path), fmt)
    path = SAMPLE_DIR / f"{kind}.{fmt}"
    if REGENERATE:
        SAMPLE_DIR.mkdir(exist_ok=True)
        path.write_text(text, encoding="utf-8", newline="")
    assert path.is_file(), f"missing sample {path}; regenerate (see the module doc)"
    assert _digits(path.read_text(encoding="utf-8")) == _digits(text), (
        f"{path.name} differs from the rendered report; if the change is intended, "
        "regenerate the samples (see the module doc)")
