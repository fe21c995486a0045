"""What the languages cost: ``python bench/i18n.py [--json]``.

- the telemetry frame's encoding with its codes (``_json.dumps``: every ``Msg`` sent
  with its ``k_msg`` payload) against the bare ``json.dumps`` of the same frame, the
  baseline measured in the same run (the engine encodes each frame once per client at
  10 Hz);
- rendering one engine message (an alarm with arguments, a nested refusal) in Chinese and
  in English (what a client pays per text it draws);
- loading the Chinese catalog from the compiled ``.mo`` and straight from the ``.po``
  (a checkout before ``make``).

Medians of repeated timings (the machine is shared): compare the ratios, not the
absolute figures.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import timeit
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path[:] = [p for p in sys.path if p and Path(p).resolve() != ROOT / "bench"]
sys.path.insert(0, str(ROOT))

from app import i18n  # noqa: E402
from app.engine import _json  # noqa: E402
from app.i18n import catalog, language, render  # noqa: E402
from control.text import Msg  # noqa: E402
from tests.app.tui.fakes import ALARM, frozen_telemetry  # noqa: E402


def _median_us(fn, number: int, repeat: int = 7) -> float:
    return statistics.median(timeit.repeat(fn, number=number, repeat=repeat)) / number * 1e6


def _texts_only(value):
    """``value`` without the ``*_msg`` codes (what the frame was before the languages)."""
    if isinstance(value, dict):
        return {k: _texts_only(v) for k, v in value.items() if not k.endswith("_msg")}
    if isinstance(value, list):
        return [_texts_only(v) for v in value]
    return value


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)

    frame = frozen_telemetry()[-1]
    frame["alarms"] = [dict(ALARM)]
    frame["procedure"] = {"step": Msg("{what}: catching", what=Msg(
        "run {run}/{total} ({speed_kmh:g} km/h, {target_g_min:g} g/min, #{repetition})",
        run=2, total=6, speed_kmh=3, target_g_min=719, repetition=1))}
    plain = _texts_only(json.loads(_json.dumps(frame)))  # the same frame, texts only

    def bare() -> None:
        json.dumps(plain, allow_nan=False, separators=(",", ":"), ensure_ascii=False)

    def coded() -> None:
        _json.dumps(frame)

    refusal = ValueError(Msg("machine.{key}: {exc}", key="gate_mm", exc=ValueError(Msg(
        "{name} must be within [{lo:g}, {hi:g}] {unit}, got {value!r}", name="gate_mm",
        lo=1, hi=100, unit="mm", value=500))))
    alarm = ALARM["message"]
    out: dict[str, float] = {}
    out["encode_bare_us"] = _median_us(bare, 2000)
    out["encode_with_codes_us"] = _median_us(coded, 2000)
    out["encode_ratio"] = out["encode_with_codes_us"] / out["encode_bare_us"]
    out["frame_bytes_bare"] = len(json.dumps(plain, separators=(",", ":"),
                                             ensure_ascii=False).encode())
    out["frame_bytes_with_codes"] = len(_json.dumps(frame).encode())
    for lang in ("en", "zh"):
        with language(lang):
            render(alarm)  # load the catalog outside the timing
            out[f"render_alarm_{lang}_us"] = _median_us(lambda: render(alarm), 20000)
            out[f"render_refusal_{lang}_us"] = _median_us(lambda: render(refusal), 20000)
    po = catalog.po_path("zh")
    mo = po.with_suffix(".mo")
    if mo.exists():
        import gettext

        def load_mo() -> None:
            with mo.open("rb") as f:
                gettext.GNUTranslations(f)

        out["load_catalog_mo_ms"] = _median_us(load_mo, 5, 5) / 1000
    out["load_catalog_po_ms"] = _median_us(lambda: catalog.translations_from_po(po), 1, 5) / 1000
    out["catalog_texts"] = float(len(i18n.translations("zh")._catalog))  # type: ignore[attr-defined]

    if args.json:
        print(json.dumps({k: round(v, 3) for k, v in out.items()}))
    else:
        for key, value in out.items():
            print(f"{key:28} {value:10.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
