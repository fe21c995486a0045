"""The commented config template ``fertibench init`` writes.

Generated from the dataclass defaults (so it always loads to exactly the embedded
default; a test checks it) with tomlkit, with a comment per section saying what it is
for.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import tomlkit

from app.config import Config

SECTION_HELP = {
    "bench": "Which rig, and whether its devices are simulated (the default) or real.",
    "machine": "Geometry and rate model (G1, G2): motors N, width per motor B [m], gate L\n"
               "[mm], slip k_v, press-roller diameter D [m], target rate [kg/ha].",
    "controller": "kind predictive (Hall-predictive segmented PID, the tuned default) |\n"
                  "pid | segmented (needs schedule_file or schedule_preset = \"paper-table2\")\n"
                  "| bp-pid | ba-bp-pid; side pc (we write Vc) | plc (we write target and\n"
                  "FX3U PID parameters); pid gains per second: kp [V per r/min], ki_per_s\n"
                  "[1/s], kd_s [s]; model_lag_s: the motor lag the predictive model assumes.",
    "calibration": "n(Vc) = slope*Vc + intercept (G3); q = c0 + cn*n + cL*L per motor (G4).",
    "alarms": "Safety thresholds: comms watchdog cycles, stall, wheel disagreement, off-rate.",
    "simulator": "The embedded simulated bench: seed and its true plant apart from the\n"
                 "calibration: n = speed_gain_factor*slope*(Vc - u0 - dead_zone_v), lag_s,\n"
                 "edge_jitter (magnet spacing error, fraction of a spacing). Noise (0 = off;\n"
                 "docs/simulator.md): speed_noise / speed_drift rms speed ripple / drift\n"
                 "(fraction of the speed) with correlation times *_tau_s [s], edge_noise_ms\n"
                 "(std of each shaft edge's timing), pulsation (discharge, fraction of the\n"
                 "flow) at flutes per rev, scale_stable_noise_g (stable reading, std [g]).",
    "devices.plc.link": "FX3U over Modbus: transport tcp (FX3U-ENET-P502) or rtu\n"
                        "(FX3U-485ADP-MB, serial_port a pyserial URL). Ignored when simulated.",
    "devices.plc.registers": "D registers (= holding registers 0-7999); see devices/fx3u.py.",
    "devices.plc.da": "DA raw counts <-> volts (0-2000 = 0-5 V on a 0-10 V channel).",
    "devices.scale": "Weigh scale: port (pyserial URL: /dev/ttyUSB1, socket://host:port,\n"
                     "rfc2217://...), protocol ohaus | mt-sics, capacity_g.",
    "devices.bus.link": "Liquid rig RS-485 bus shared by the flowmeter and the VFD.",
    "devices.bus.flowmeter": "LDG-type flowmeter registers (flow float at 0x1010 = 4112).",
    "devices.bus.vfd": "VFD registers and frequency scale.",
    "ui": "language of the HMI, messages and reports: \"en\" | \"zh\" (中文); empty: from\n"
          "LC_ALL / LC_MESSAGES / LANG. fertibench --lang zh overrides it.",
    "lab": "The lab database this bench replicates to (empty: none): database_url\n"
           "postgresql://user@host:5432/dbname WITHOUT the password (password_file, first\n"
           "line, mode 600; or FERTIBENCH_LAB_PASSWORD); sync_interval_s, batch_size,\n"
           "connect_timeout_s, retry_max_s (longest wait between attempts while down).",
}


def _table(obj: Any, name: str) -> Any:
    """``obj``'s scalar fields as a tomlkit table, its section's help as comments first
    (under the header: a comment above a nested table would make tomlkit write its
    parent's header too); nested dataclasses as sub-tables."""
    table = tomlkit.table(is_super_table=not _has_scalars(obj))
    for line in SECTION_HELP.get(name, "").splitlines() if _has_scalars(obj) else ():
        table.add(tomlkit.comment(line))
    subtables = []
    for f in dataclasses.fields(obj):
        if f.name == "source":
            continue
        value = getattr(obj, f.name)
        if dataclasses.is_dataclass(value):
            subtables.append((f.name, value))
        elif value is None:
            table.add(tomlkit.comment(f"{f.name} = (unset)"))
        else:
            table.add(f.name, list(value) if isinstance(value, tuple) else value)
    for key, value in subtables:
        table.add(key, _table(value, f"{name}.{key}" if name else key))
    return table


def _has_scalars(obj: Any) -> bool:
    return any(not dataclasses.is_dataclass(getattr(obj, f.name))
               for f in dataclasses.fields(obj) if f.name != "source")


def template() -> str:
    doc = tomlkit.document()
    for line in ("fertibench bench configuration (TOML). Every key is optional: a missing key",
                 "keeps the value shown here. Unknown keys are errors.",
                 "Use: fertibench --config bench.toml  |  fertibench probe --config bench.toml"):
        doc.add(tomlkit.comment(line))
    config = Config()
    for f in dataclasses.fields(config):
        if f.name != "source":
            doc.add(tomlkit.nl())
            doc.add(f.name, _table(getattr(config, f.name), f.name))
    return tomlkit.dumps(doc)
