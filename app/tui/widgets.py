"""Shared widgets: the status bar, a readings panel, the alarm table and device states.

Everything carries its meaning in text (``ALARMS 2``, ``LOST``, ``FAULT``, ``NEW``), so
the screens read the same without colour; colour only repeats it.
"""

from __future__ import annotations

from collections.abc import Sequence
from datetime import UTC, date, datetime

from rich.cells import cell_len
from rich.text import Text
from textual.widgets import DataTable, Label, Static

from app.i18n import N_, _, field, render
from app.tui.state import Alarm, BenchState, fmt

#: The rigs and the engine's modes as the status bar names them (full, compact).
RIG_NAMES = {"granular": (N_("granular"), N_("gran")), "liquid": (N_("liquid"), N_("liqu"))}
MODE_NAMES = {"stop": N_("STOP"), "manual": N_("MANUAL"), "auto": N_("AUTO"),
              "procedure": N_("PROCEDURE")}
#: The devices as the device line names them (others: as the engine names them).
DEVICE_NAMES = {"plc": N_("plc"), "scale": N_("scale"), "flowmeter": N_("flowmeter"),
                "vfd": N_("vfd")}


def pad(text: str, width: int) -> str:
    """``text`` padded with spaces to ``width`` terminal cells (CJK: 2 cells each)."""
    return text + " " * max(0, width - cell_len(text))


def rig_name(rig: str, compact: bool = False) -> str:
    """The rig's name in the current language (unknown rigs: as the engine names them,
    compact: its first 4 letters)."""
    names = RIG_NAMES.get(rig)
    if names is None:
        return rig[:4] if compact else rig
    return _(names[1] if compact else names[0])


def mode_name(mode: str | None) -> str:
    """The engine's mode as the status bar shows it (``MANUAL``; ``?`` before contact)."""
    if not mode:
        return "?"
    name = MODE_NAMES.get(mode)
    return _(name) if name else mode.upper()


def short_run_id(run_id: object) -> str:
    """The distinguishing tail of a run id (``manual-20251212-081500-ab12`` ->
    ``081500-ab12``: time of day and random suffix; the mode is shown beside it)."""
    if run_id is None:
        return "—"
    text = str(run_id)
    parts = text.split("-")
    return "-".join(parts[-2:]) if len(parts) >= 4 else text


def time_scale_text(scale: object, held: bool = False) -> str:
    """``×10``, ``×0.5``, ``×max`` (``paused`` appended while the clock waits for the
    operator); ``""`` in real time or when unknown."""
    if scale == "max":
        text = "×max"
    elif isinstance(scale, int | float) and not isinstance(scale, bool) and scale != 1:
        text = f"×{scale:g}"
    else:
        return ""
    return _("{scale} paused").format(scale=text) if held else text


def commissioning_part(info: object, compact: bool = False, connected: bool = True
                       ) -> tuple[str, str] | None:
    """The commissioning item: on a real bench always (``NOT COMMISSIONED``, compact
    ``UNCOMMISSIONED``, and a failed one as alerts: runs are refused); on the simulated
    bench (never gated) only once commissioned, and not when the bar is compacted; none
    while the engine is not connected (what it said may be stale)."""
    if not isinstance(info, dict) or not connected:
        return None
    state, simulated = info.get("state"), bool(info.get("simulated"))
    if simulated and compact:
        return None
    if info.get("in_progress"):
        return (_("commissioning…"), "bold")
    if state == "passed":
        return (_("commissioned"), "")
    if state == "overridden":
        return (_("overridden") if compact else _("commission overridden"),
                "bold reverse yellow")
    if simulated:
        return (_("commission failed"), "") if state == "failed" else None
    if state == "failed":
        return (_("UNCOMMISSIONED") if compact else _("COMMISSIONING FAILED"),
                "bold reverse red")
    return (_("UNCOMMISSIONED") if compact else _("NOT COMMISSIONED"), "bold reverse red")


def _count(value: object) -> int:
    return value if isinstance(value, int) and not isinstance(value, bool) else 0


def _age_text(age_s: object) -> str | None:
    """How long ago the last sync was, in the fewest cells: ``45s``, ``12min``, ``5h``,
    ``3d`` (None without a number)."""
    if isinstance(age_s, bool) or not isinstance(age_s, int | float) or age_s < 0:
        return None
    if age_s < 120:
        return _("{n}s").format(n=int(age_s))
    if age_s < 7200:
        return _("{n}min").format(n=int(age_s // 60))
    if age_s < 172_800:
        return _("{n}h").format(n=int(age_s // 3600))
    return _("{n}d").format(n=int(age_s // 86_400))


def lab_part(lab: object, connected: bool = True, *, tight: bool = False,
             numbers: bool = True) -> tuple[str, str] | None:
    """The lab database item (``BenchState.lab``; none without a lab, or while the
    engine is not connected): ``lab ✓`` synced, ``lab ↑37`` shipping a backlog of 37,
    ``lab ✗37`` unreachable with 37 records waiting (``lab ✗37 12min`` with the time since
    the last sync, when the telemetry has it), ``lab: upgrade`` (the lab's schema
    is newer than this fertibench), ``lab !`` another lab problem, ``lab …`` before the
    first contact; ``rej N`` when the lab refused N records (``lab rej 3``, ``lab ↑37
    rej 3``). A problem is in the warning colour (the bench runs on: its records wait in
    its own store); a synced or starting lab is left out of a ``tight`` bar; without
    ``numbers`` (the last resort of a full bar) the counts are left out (``lab ✗``,
    ``lab rej``; ``lab ✗ver`` for ``lab: upgrade``)."""
    if not isinstance(lab, dict) or not connected:
        return None
    state, backlog, rejected = lab.get("state"), _count(lab.get("backlog")), \
        _count(lab.get("rejected"))
    quiet = False
    if state == "synced":
        text, quiet = _("lab ✓"), True
    elif state == "shipping":
        text = _("lab ↑{backlog}").format(backlog=backlog) if numbers else _("lab ↑")
    elif state == "unreachable":
        text = _("lab ✗{backlog}").format(backlog=backlog) if backlog and numbers \
            else _("lab ✗")
    elif state == "refused":  # this fertibench must be upgraded
        text = _("lab: upgrade") if numbers else _("lab ✗ver")
    elif state == "error":
        text = _("lab !")
    else:  # starting (or a state this client does not know)
        text, quiet = _("lab …"), True
    age = _age_text(lab.get("last_sync_age_s")) if numbers else None
    if age is not None and state in ("unreachable", "refused", "error"):
        text = _("{lab} {age}").format(lab=text, age=age)  # since the last sync
    if rejected and not numbers:
        text = _("lab rej") if state == "synced" else _("{lab} rej").format(lab=text)
    elif rejected:  # rows the lab refused are set aside: someone must look at them
        text = (_("lab rej {rejected}").format(rejected=rejected) if state == "synced"
                else _("{lab} rej {rejected}").format(lab=text, rejected=rejected))
    elif tight and quiet:
        return None
    problem = rejected or state in ("unreachable", "refused", "error")
    return (text, "bold reverse yellow" if problem else "")


def status_parts(state: BenchState, compact: bool = False, tight: bool = False,
                 lab_numbers: bool = True) -> list[tuple[str, str]]:
    """The status bar's items as ``(text, style)``: rig, mode, the time scale (not in
    real time; ``paused``, compact ``‖``, while the clock waits for the operator), engine
    link, devices, commissioning (:func:`commissioning_part`), open alarm count, run id,
    who holds control and the lab database (:func:`lab_part`) (``compact``: shorter
    words, engine and devices in one item when both are fine; ``tight`` (implies
    ``compact``): also without the items that only say all is well (``commissioned``,
    ``no alarms``, ``lab ✓``); ``lab_numbers``: see :func:`lab_part`)."""
    compact = compact or tight
    alert = "bold reverse red"
    sim = " " + _("sim") if state.get("simulated") else ""
    rig = f"{rig_name(state.rig, compact)}{sim}"
    mode = mode_name(state.mode)
    parts = [(rig, "bold"), (mode, "bold reverse green" if state.running else "bold")]
    held = bool(state.get("clock_held"))
    pace = time_scale_text(state.get("time_scale"), held and not compact)
    if pace:  # a bench that is not in real time says so on every screen
        parts.append((f"{pace} ‖" if compact and held else pace, "bold reverse yellow"))
    devices = state.devices()
    bad = [n for n, d in devices.items() if not (isinstance(d, dict) and d.get("ok"))]
    if compact and state.connected and devices and not bad:
        parts.append((_("eng/dev ok"), ""))
    else:
        if state.connected:
            parts.append((_("eng ok"), ""))
        else:
            parts.append((_("eng {note}").format(note=render(state.connection_note)), alert))
        if not devices:
            parts.append((_("dev ?"), ""))
        elif bad:
            parts.append((_("dev FAULT {bad}/{total}").format(bad=len(bad), total=len(devices)),
                          alert))
        else:
            parts.append((_("dev ok"), ""))
    commissioning = commissioning_part(state.get("commissioning"), compact,
                                       state.connected)
    if commissioning is not None and not (tight and commissioning[1] == ""):
        parts.append(commissioning)
    count = state.alarms_active
    if count:
        parts.append((_("ALARMS {count}").format(count=count), alert))
    elif not tight:
        parts.append((_("no alarms"), ""))
    parts.append((_("run {run_id}").format(run_id=short_run_id(state.get("run_id"))), ""))
    control = state.control_text
    if compact and state.controller is not None and not state.have_control:
        control = f"#{state.controller}"
    parts.append((_("ctl {control}").format(control=control), ""))
    lab = lab_part(state.lab, state.connected, tight=tight, numbers=lab_numbers)
    if lab is not None:
        parts.append(lab)
    return parts


def status_text(state: BenchState, width: int = 80) -> Text:
    """One line of :func:`status_parts` separated by ``│``, compacted to fit ``width``:
    full, compact, compact with the longest mode word shortened, ``tight``, and last
    tight without the lab's counts."""
    def fits(parts: list[tuple[str, str]]) -> bool:
        return sum(cell_len(p) + 3 for p, _style in parts) - 1 <= width

    def short_mode(parts: list[tuple[str, str]]) -> list[tuple[str, str]]:
        long_mode = _("PROCEDURE")
        return [(_("PROC") if p == long_mode else p, style) for p, style in parts]

    for compact in (False, True):
        parts = status_parts(state, compact)
        if fits(parts):
            break
    else:  # still too wide: the longest mode word shortened, then the all-is-well items
        parts = short_mode(parts)
        for lab_numbers in (True, False):
            if fits(parts):
                break
            parts = short_mode(status_parts(state, tight=True, lab_numbers=lab_numbers))
    text = Text(no_wrap=True, overflow="ellipsis")
    for i, (part, style) in enumerate(parts):
        if i:
            text.append("│", style="dim")
        text.append(f" {part} ", style=style)
    return text


class StatusBar(Static):
    """The top line of every screen (see :func:`status_text`)."""

    def show(self, state: BenchState) -> None:
        self.update(status_text(state, self.size.width or 80))


class Readings(Static):
    """A column of ``label  value`` lines; values are preformatted strings."""

    def __init__(self, label_width: int = 18, *, id: str | None = None,
                 classes: str | None = None) -> None:
        super().__init__(id=id, classes=classes)
        self.label_width = label_width
        self._last: tuple[tuple[str, str], ...] = ()

    def show(self, rows: Sequence[tuple[str, str]]) -> None:
        """Replace the lines (no redraw when nothing changed)."""
        rows = tuple(rows)
        if rows == self._last:
            return
        self._last = rows
        text = Text(no_wrap=True, overflow="ellipsis")
        for i, (label, value) in enumerate(rows):
            if i:
                text.append("\n")
            text.append(pad(label, self.label_width) + " ", style="dim" if label else "")
            text.append(value, style="bold")
        self.update(text)


def _alarm_time(alarm: Alarm) -> str:
    return fmt(alarm.time_s, ".1f")


class AlarmTable(DataTable):
    """Alarm list: state (``NEW``/``ack``), time [s, engine clock], severity, code,
    message. Row keys are :attr:`Alarm.key`; rebuilt only when the list changed."""

    def __init__(self, *, id: str | None = None, classes: str | None = None) -> None:
        super().__init__(id=id, classes=classes, cursor_type="row", zebra_stripes=False)
        self._signature: tuple = ()

    def on_mount(self) -> None:
        # at least the English widths; wider where a translation needs it
        state_w = max(5, *(cell_len(t) for t in (_("state"), _("NEW"), _("ack"))))
        sev_w = max(4, *(cell_len(t) for t in (_("sev"), _("STOP"), _("warn"))))
        self.add_column(_("state"), key="state", width=state_w)
        self.add_column(_("t s"), key="t", width=max(7, cell_len(_("t s"))))
        self.add_column(_("sev"), key="sev", width=sev_w)
        self.add_column(_("code"), key="code", width=14)
        self.add_column(_("message"), key="message")

    def show(self, state: BenchState) -> None:
        alarms = state.sorted_alarms()
        signature = tuple((a.key, a.acknowledged, render(a.message)) for a in alarms)
        if signature == self._signature:
            return
        self._signature = signature
        selected = self.selected_key
        self.clear()
        for alarm in alarms:
            new = not alarm.acknowledged
            style = "bold" if new else "dim"
            self.add_row(Text(_("NEW") if new else _("ack"),
                              style=("bold reverse red" if new and alarm.severity == "stop"
                                     else style)),
                         Text(_alarm_time(alarm), style=style),
                         Text(_("STOP") if alarm.severity == "stop" else _("warn"),
                              style=style),
                         Text(alarm.code, style=style),
                         Text(render(alarm.message), style=style), key=alarm.key)
        if selected is not None and selected in {a.key for a in alarms}:
            self.move_cursor(row=self.get_row_index(selected))

    @property
    def selected_key(self) -> str | None:
        """Key of the highlighted row, or ``None`` for an empty table."""
        if not self.row_count:
            return None
        try:
            return self.coordinate_to_cell_key(self.cursor_coordinate).row_key.value
        except Exception:  # cursor outside the rows after a rebuild
            return None


def device_text(state: BenchState) -> Text:
    """Every device as ``name ok`` or ``name FAULT: error`` on one or more lines."""
    text = Text()
    devices = state.devices()
    if not devices:
        text.append(_("devices: no report yet"), style="dim")
        return text
    text.append(_("devices: "), style="dim")
    for i, (name, info) in enumerate(sorted(devices.items())):
        if i:
            text.append("  ")
        ok = isinstance(info, dict) and bool(info.get("ok"))
        shown = _(DEVICE_NAMES[name]) if name in DEVICE_NAMES else name
        if ok:
            text.append(_("{device} ok").format(device=shown))
        else:
            error = info.get("error") if isinstance(info, dict) else None
            if isinstance(info, dict) and isinstance(info.get("error_msg"), dict):
                error = render(info["error_msg"])
            text.append(_("{device} FAULT").format(device=shown), style="bold reverse red")
            if error:
                text.append(f": {error}")
    return text


#: The Monitoring page's lab line per replication state (app.lab.shipper.STATES).
LAB_LINES = {
    "synced": N_("lab: synced, backlog {backlog}, last sync {at}"),
    "shipping": N_("lab: shipping, backlog {backlog}, last sync {at}"),
    "unreachable": N_("lab: unreachable, backlog {backlog}, last sync {at}"),
    "refused": N_("lab: refused (upgrade fertibench), backlog {backlog}, last sync {at}"),
    "error": N_("lab: failing, backlog {backlog}, last sync {at}"),
    "starting": N_("lab: connecting, backlog {backlog}, last sync {at}"),
}


def utc_time_text(at: object, today: date | None = None) -> str:
    """An ISO time of the engine (``2026-12-18T06:41:49.108+00:00``) in UTC to the
    second, labelled: ``06:41:49 UTC`` on ``today`` (UTC; default: the wall clock's),
    else ``2026-12-18 06:41:49 UTC``; ``never`` when missing; a text that is no time as
    it is."""
    if not isinstance(at, str) or not at:
        return _("never")
    try:
        moment = datetime.fromisoformat(at)
    except ValueError:
        return at
    if moment.tzinfo is not None:  # a time without a zone is the engine's UTC
        moment = moment.astimezone(UTC)
    if moment.date() == (datetime.now(UTC).date() if today is None else today):
        return moment.strftime("%H:%M:%S UTC")
    return moment.strftime("%Y-%m-%d %H:%M:%S UTC")


def cut(text: str, width: int) -> str:
    """``text`` cut to ``width`` terminal cells (CJK: 2 each), ending with ``…`` when
    cut."""
    if cell_len(text) <= width:
        return text
    out, used = [], 0
    for char in text:
        if used + cell_len(char) > width - 1:
            break
        out.append(char)
        used += cell_len(char)
    return "".join(out) + "…" if width >= 1 else ""


def lab_text(state: BenchState, width: int = 80, today: date | None = None) -> Text | None:
    """The lab database's lines of the Monitoring page: state, backlog, last sync (UTC,
    see :func:`utc_time_text`) and the rows the lab refused; while the lab fails, a
    second line with its last error (the engine's text in this client's language), cut
    to ``width`` cells; ``None`` without a lab or while disconnected."""
    lab = state.lab
    if lab is None or not state.connected:
        return None
    name = lab.get("state")
    template = LAB_LINES.get(str(name), LAB_LINES["starting"])
    line = _(template).format(backlog=_count(lab.get("backlog")),
                              at=utc_time_text(lab.get("last_sync_at"), today))
    rejected = _count(lab.get("rejected"))
    if rejected:
        line = _("{line}, rejected {rejected}").format(line=line, rejected=rejected)
    problem = rejected or name in ("unreachable", "refused", "error")
    text = Text(line, style="bold yellow" if problem else "")
    error = field(lab, "last_error").strip()
    if error and name not in ("synced", "shipping"):
        error = " ".join(error.split())  # a server's message may span lines
        text.append("\n" + cut(_("lab error: {error}").format(error=error), width),
                    style="yellow")
    return text


class PlainLabel(Label):
    """A ``Label`` whose text is never parsed as markup: units like ``[kg/h]`` and the
    engine's messages are shown exactly as written."""

    def __init__(self, content: str | Text = "", *, id: str | None = None,
                 classes: str | None = None) -> None:
        super().__init__(content, id=id, classes=classes, markup=False)
