"""Dependencies point one way: app -> devices -> control (design card).

Two checks: a static scan of every import statement (catches imports inside functions),
and a fresh interpreter importing each package and listing what got loaded.
"""

import ast
import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
STDLIB = set(sys.stdlib_module_names)

RULES = {
    # package: (allowed third-party/top-level names, forbidden names)
    "control": ({"numpy", "numba", "control"}, None),
    "devices": (None, {"textual", "app"}),
    "app/engine": (None, {"textual", "psycopg"}),
    "app/lab": (None, {"textual"}),
}


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(a.name.split(".")[0] for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module.split(".")[0])
    return names


@pytest.mark.parametrize("package", sorted(RULES))
def test_static_imports_follow_layering(package):
    allowed, forbidden = RULES[package]
    problems = []
    for path in sorted((ROOT / package).rglob("*.py")):
        for name in _imports(path) - STDLIB:
            if allowed is not None and name not in allowed:
                problems.append(f"{path.relative_to(ROOT)} imports {name}")
            if forbidden is not None and name in forbidden:
                problems.append(f"{path.relative_to(ROOT)} imports {name}")
    assert not problems, "\n".join(problems)


def _module_imports(path: Path) -> set[str]:
    """Full dotted names of the modules ``path`` imports (``from x import y``: x)."""
    tree = ast.parse(path.read_text(), filename=str(path))
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module)
    return names


def test_real_devices_never_import_the_simulator():
    """Only the factory (which starts the simulated bench when configured) reaches
    devices.sim; the drivers are the same for both."""
    users = sorted(p.relative_to(ROOT).as_posix() for p in (ROOT / "devices").rglob("*.py")
                   if not p.is_relative_to(ROOT / "devices" / "sim")
                   and any(n == "devices.sim" or n.startswith("devices.sim.")
                           for n in _module_imports(p)))
    assert users == ["devices/factory.py"], users


def test_the_tui_never_opens_the_engines_store():
    """The TUI reads runs, points and reports through the engine (procedure_runs,
    run_points, write_report): it never imports the store, sqlite3 or the store's path."""
    forbidden = {"app.engine.store", "app.engine.store_schema", "app.engine.history",
                 "sqlite3"}
    users = {}
    for p in (ROOT / "app" / "tui").rglob("*.py"):
        hit = _module_imports(p) & forbidden
        text = p.read_text(encoding="utf-8")
        if hit or "default_store_path" in text or "Store(" in text:
            users[p.relative_to(ROOT).as_posix()] = sorted(hit) or ["store path / Store()"]
    assert users == {}, users


def test_the_engine_reaches_the_simulator_through_its_bench_only():
    """The engine drives the simulated bench's catch, gate, truth and hands through
    SimulatedBench's methods; only app/engine/device_setup.py (which builds the simulator from
    the config) knows the physics."""
    users = sorted(p.relative_to(ROOT).as_posix() for p in (ROOT / "app").rglob("*.py")
                   if any(n.startswith("devices.sim.physics") for n in _module_imports(p)))
    assert users == ["app/engine/device_setup.py"], users


def test_pymodbus_is_wrapped_in_one_module():
    """The client in devices/modbus.py; the simulated server (and its workarounds of the
    library's replies) in devices/sim/."""
    users = [p.relative_to(ROOT).as_posix() for p in (ROOT / "devices").rglob("*.py")
             if "pymodbus" in _imports(p)]
    users += [p.relative_to(ROOT).as_posix() for p in (ROOT / "app").rglob("*.py")
              if "pymodbus" in _imports(p)]
    assert set(users) <= {"devices/modbus.py", "devices/sim/modbus_server.py",
                          "devices/sim/modbus_handler.py"}, users


def test_psycopg_is_wrapped_in_one_module():
    """The lab's client (psycopg 3) is imported by app/lab/pg.py only; the engine reaches
    it through app.lab.shipper, imported only on a bench with a lab (its thread)."""
    users = [p.relative_to(ROOT).as_posix() for p in (ROOT / "app").rglob("*.py")
             if "psycopg" in _imports(p)]
    assert users == ["app/lab/pg.py"], users


def test_an_engine_without_a_lab_never_loads_psycopg():
    code = ("import app.engine.service, app.cli, sys; "
            "print('psycopg' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                         text=True, check=True)
    assert out.stdout.strip() == "False"


def _all_modules(package: str) -> list[str]:
    return sorted(
        ".".join(p.relative_to(ROOT).with_suffix("").parts).removesuffix(".__init__")
        for p in (ROOT / package).rglob("*.py")
    )


def test_runtime_control_loads_only_numpy_family():
    mods = _all_modules("control")
    code = "; ".join(f"import {m}" for m in mods)
    out = subprocess.run([sys.executable, "-c", code + "; import sys, json; "
                          "print(json.dumps(sorted({m.split('.')[0] for m in sys.modules})))"],
                         cwd=ROOT, capture_output=True, text=True, check=True)
    loaded = set(json.loads(out.stdout)) - STDLIB
    assert not {"textual", "pymodbus", "serial", "app", "devices", "rich"} & loaded, loaded


def test_runtime_engine_and_devices_never_load_textual():
    mods = _all_modules("devices") + _all_modules("app/engine")
    code = "; ".join(f"import {m}" for m in mods)
    out = subprocess.run([sys.executable, "-c", code + "; import sys; "
                          "print('textual' in sys.modules)"],
                         cwd=ROOT, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
