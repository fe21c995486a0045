"""The PLC program as a file: plc/fertibench-fx3u.il matches the driver's register map
and version, and its divisions never write over a mapped register."""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import pytest

from devices.fx3u import PROGRAM_FILE, PROGRAM_VERSION, Fx3uRegisterMap

ROOT = Path(__file__).resolve().parents[2]
LISTING = ROOT / PROGRAM_FILE
#: FX3U instructions this listing may use (FX3U programming manual, IL mnemonics).
KNOWN = {"LD", "LDI", "LDP", "AND", "ANI", "OR", "ORI", "OUT", "SET", "RST", "MOV", "DMOV",
         "DMOVP", "ADD", "SUB", "DADD", "DSUB", "DIV", "DDIV", "DINC", "ZCP", "PID", "EI",
         "FEND", "IRET", "END", "LD=", "LD<>", "LD<", "LD<=", "LDD<>", "LDD=", "LDD>",
         "AND="}
#: Words a division writes from its destination: quotient + remainder.
DIVISION_WORDS = {"DIV": 2, "DDIV": 4}


def instructions() -> list[tuple[int, str, list[str]]]:
    out = []
    for n, line in enumerate(LISTING.read_text(encoding="utf-8").splitlines(), start=1):
        code = line.split(";", 1)[0].strip()
        if not code:
            continue
        words = code.split()
        if re.fullmatch(r"I\d{3}", words[0]):  # an interrupt pointer label
            continue
        out.append((n, words[0], words[1:]))
    return out


def mapped_words() -> dict[int, str]:
    m = Fx3uRegisterMap()
    words = {}
    for f in dataclasses.fields(m):
        if f.name == "word_order":
            continue
        start = getattr(m, f.name)
        for k in range(m.width(f.name)):
            words[start + k] = f.name
    return words


def test_every_line_is_a_known_instruction():
    bad = [(n, op) for n, op, _ in instructions() if op not in KNOWN]
    assert not bad, f"unknown instructions: {bad}"
    ops = [op for _, op, _ in instructions()]
    assert ops[-1] == "END" and "FEND" in ops and "IRET" in ops


def test_the_listing_writes_the_version_the_driver_expects():
    text = LISTING.read_text(encoding="utf-8")
    m = Fx3uRegisterMap()
    writes = [args for _, op, args in instructions()
              if op == "MOV" and args[1] == f"D{m.program_version}"]
    assert writes == [[f"K{PROGRAM_VERSION}", f"D{m.program_version}"]]
    major, minor = divmod(PROGRAM_VERSION, 100)
    assert f"PROGRAM VERSION {major}.{minor:02d}" in text


@pytest.mark.parametrize("item", [f.name for f in dataclasses.fields(Fx3uRegisterMap)
                                  if f.name not in ("word_order", "pid_block")])
def test_every_mapped_register_is_used_by_the_program(item):
    address = getattr(Fx3uRegisterMap(), item)
    used = {a for _, _, args in instructions() for a in args}
    assert f"D{address}" in used, f"{item} (D{address}) is not in {PROGRAM_FILE}"


def test_the_pid_instruction_uses_the_mapped_block():
    m = Fx3uRegisterMap()
    (pid,) = [args for _, op, args in instructions() if op == "PID"]
    assert pid == [f"D{m.pid_setpoint}", "D240", f"D{m.pid_block}", f"D{m.pid_output}"]


def test_divisions_write_only_scratch_registers():
    # DDIV writes 4 words (quotient + remainder): into D208 it would overwrite the
    # status word and the PID output (the phase-1 pseudo-ladder did).
    mapped = mapped_words()
    for n, op, args in instructions():
        if op not in DIVISION_WORDS:
            continue
        dest = int(args[2].removeprefix("D"))
        hit = [mapped[w] for w in range(dest, dest + DIVISION_WORDS[op]) if w in mapped]
        assert not hit, f"line {n}: {op} writes into {hit}"


def test_scratch_registers_stay_outside_the_map():
    mapped = mapped_words()
    pc_written = {"heartbeat", "da_command", "control_mode", "pid_setpoint", "watchdog_ms",
                  "pid_block"}
    for n, _op, args in instructions():
        for a in args:
            if not re.fullmatch(r"D\d+", a):
                continue
            address = int(a[1:])
            assert address >= 8000 or address in mapped or 20 <= address <= 30 \
                or 230 <= address <= 259, f"line {n}: {a} is neither mapped nor scratch"
    # nothing the PC writes is written by the program's MOVs (except at power-up)
    power_up = {n for n, _, _ in instructions()[:8]}
    for n, op, args in instructions():
        if op in ("MOV", "DMOV") and n not in power_up:
            target = int(args[-1][1:]) if args[-1].startswith("D") else -1
            assert mapped.get(target) not in pc_written, f"line {n} writes {args[-1]}"
