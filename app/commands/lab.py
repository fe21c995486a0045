"""``fertibench lab``: this bench and the lab database (``[lab]`` in the config).

``lab sync`` ships the bench's outbox to the lab now, from this process (beside the
engine's own shipper, if one runs: both are safe together, every row is an idempotent
upsert), and prints what it shipped. ``--status`` only shows the replication's state:
the running engine's (its shipper's), else what the store recorded: backlog, rows the lab
refused, the last sync, the last error. ``--verify`` compares the lab with the store row
for row (lost, mismatched, extra, duplicated). ``--retry-rejected`` queues the rows the
lab refused again (after the lab was fixed).
"""

from __future__ import annotations

import argparse
import json
from typing import Any

from app.commands._args import plain_help
from app.commands._lab import lab_config
from app.i18n import N_, _, field
from app.reports import default_store_path
from control.text import Msg, text_of


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("lab", help="this bench and the lab database (sync, export)",
                       description=plain_help(__doc__.split("\n\n", 1)[1]),
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    lab_sub = p.add_subparsers(dest="lab_command", required=True, metavar="COMMAND")
    s = lab_sub.add_parser("sync", help="ship the outbox to the lab now, or show its state")
    s.add_argument("--config", help="bench config TOML with a [lab] section")
    what = s.add_mutually_exclusive_group()
    what.add_argument("--status", action="store_true", help="only show the state")
    what.add_argument("--verify", action="store_true",
                      help="compare the lab with this bench's store, row for row")
    what.add_argument("--retry-rejected", action="store_true",
                      help="queue the rows the lab refused again, then ship")
    s.add_argument("--json", action="store_true", help="print JSON")
    s.set_defaults(func=run_sync)
    _register_export(lab_sub)


def _lab(args: argparse.Namespace) -> tuple[Any, Any]:
    cfg = lab_config(args.config)
    return cfg, cfg.lab


def _outbox() -> Any:
    from app.engine.store import Store
    from app.lab.outbox import Outbox

    path = default_store_path()
    if not path.exists():
        raise ValueError(Msg("no bench database at {path}; run a procedure first (or set "
                             "FERTIBENCH_DATA_DIR)", path=path))
    Store(path).close()  # brings an older store to the schema with the outbox
    return Outbox(path)


def status_of(cfg: Any) -> dict[str, Any]:
    """The replication's state: the running engine's, else the store's record (of the
    lab the config names: a record of another lab says nothing of this one)."""
    from app.engine.ipc import EngineUnavailable, IpcClient
    from app.engine.paths import read_running
    from app.lab.settings import url_without_secrets

    name = url_without_secrets(cfg.lab.database_url)
    running = read_running(cfg.bench.name)
    if running is not None:
        try:
            with IpcClient(running.socket, timeout_s=5.0) as client:
                live = client.call("status").get("lab") or {}
            if live.get("configured") and live.get("lab") == name:
                return {**live, "source": "engine"}
        except EngineUnavailable:
            pass
    outbox = _outbox()
    try:
        state = outbox.state().as_dict()
        bench_id = outbox.bench_id()
    finally:
        outbox.close()
    if state["recorded_lab"] not in (None, name):  # the store's record is of another lab
        state.update(last_sync_at=None, last_error=None, failing_since=None,
                     last_attempt_at=None)
        word = "queued"
    else:
        word = "failing" if state["failing_since"] else (
            "synced" if state["backlog"] == 0 and state["last_sync_at"] else "queued")
    return {"configured": True, "state": word, "lab": name, "bench_id": bench_id, **state,
            "source": "store"}


def stored_lab_status(cfg: Any) -> dict[str, Any]:
    """With no engine: ``{configured: false}``, or the replication's state the store
    recorded (app.commands.lab.status_of), or ``{configured, lab, error}`` when the bench
    has no store yet."""
    if not cfg.lab.configured:
        return {"configured": False}
    from app.lab.settings import url_without_secrets

    try:
        return status_of(cfg)
    except ValueError as exc:
        return {"configured": True, "lab": url_without_secrets(cfg.lab.database_url),
                "error": text_of(exc)}


#: ``status``'s lab line per replication state (the engine's shipper: app.lab.shipper
#: STATES; with no engine, the store's record: synced, queued, failing).
LAB_LINES = {
    "synced": N_("  lab {lab}: synced, backlog {backlog}, last sync {last_sync}"),
    "shipping": N_("  lab {lab}: shipping, backlog {backlog}, last sync {last_sync}"),
    "starting": N_("  lab {lab}: connecting, backlog {backlog}, last sync {last_sync}"),
    "unreachable": N_("  lab {lab}: unreachable since {since}, backlog {backlog}, last sync "
                      "{last_sync} -- {error}"),
    "refused": N_("  lab {lab}: refused since {since}, the lab's schema is newer than this "
                  "fertibench (upgrade it), backlog {backlog} -- {error}"),
    "error": N_("  lab {lab}: failing since {since}, backlog {backlog}, last sync {last_sync} "
                "-- {error}"),
    "queued": N_("  lab {lab}: backlog {backlog} queued, last sync {last_sync} (recorded by "
                 "the store)"),
    "failing": N_("  lab {lab}: failing since {since}, backlog {backlog}, last sync "
                  "{last_sync} (recorded by the store) -- {error}"),
}


def print_lab_line(lab: Any) -> None:
    """The lab line(s) of ``status`` (nothing without a lab)."""
    if not isinstance(lab, dict) or not lab.get("configured"):
        return
    if lab.get("error"):
        print(_("  lab {lab}: {error}").format(lab=lab.get("lab"), error=field(lab, "error")))
        return
    state = str(lab.get("state"))
    if state == "synced" and lab.get("source") == "store":
        template = N_("  lab {lab}: synced, backlog {backlog}, last sync {last_sync} "
                      "(recorded by the store)")
    else:
        template = LAB_LINES.get(state, N_("  lab {lab}: {state}, backlog {backlog}, last "
                                            "sync {last_sync}"))
    print(_(template).format(
        lab=lab.get("lab"), state=state, backlog=lab.get("backlog"),
        last_sync=lab.get("last_sync_at") or _("never"),
        since=lab.get("failing_since") or lab.get("last_attempt_at") or "?",
        error=field(lab, "last_error") or "?"))
    if lab.get("rejected"):
        print(_("  lab: {rejected} record(s) refused by the lab (fix it, then fertibench lab "
                "sync --retry-rejected)").format(rejected=lab["rejected"]))


def _print_details(s: dict[str, Any], rejected: list[dict[str, Any]]) -> None:
    """``lab sync --status`` below the lab line ``status`` prints too."""
    print(_("  bench id {bench_id}; {shipped} record(s) sent in all (a record changed later "
            "is sent again)").format(bench_id=s["bench_id"], shipped=s["shipped_total"]))
    if s.get("oldest_queued_at"):
        print(_("  oldest queued: {at}").format(at=s["oldest_queued_at"]))
    if s.get("next_attempt_at"):
        print(_("  next attempt: {at}").format(at=s["next_attempt_at"]))
    for entry in rejected[:5]:
        print(_("  refused: {table} {key} (queued {at}): {reason}").format(
            table=entry["tbl"], key=entry["row_key"], at=entry["queued_at"],
            reason=entry["rejected"]))
    if len(rejected) > 5:
        print(_("  ... and {more} more refused").format(more=len(rejected) - 5))
    recorded = s.get("recorded_lab")
    if s.get("source") == "store" and recorded not in (None, s["lab"]):
        print(_("  (no engine running; the store's last record is of another lab, {other}: "
                "nothing is known of this one yet)").format(other=recorded))
    elif s.get("source") == "store":
        print(_("  (no engine running: the state the store recorded)"))


def _rejected() -> list[dict[str, Any]]:
    outbox = _outbox()
    try:
        return outbox.rejected_entries()
    finally:
        outbox.close()


def run_sync(args: argparse.Namespace) -> int:
    """``lab sync``: exit 0 when everything queued is in the lab, 1 when rows stay refused
    (or, with ``--verify``, when the lab differs), 2 when the lab cannot be reached."""
    cfg, lab = _lab(args)
    if args.status:
        s = status_of(cfg)
        rejected = _rejected() if s.get("rejected") else []
        if args.json:
            print(json.dumps({**s, "rejected_entries": rejected}, indent=2,
                             ensure_ascii=False))
        else:
            print_lab_line(s)
            _print_details(s, rejected)
        return 0
    from app.lab import pg
    from app.lab.settings import url_without_secrets
    from app.lab.ship import identity, now_iso, prepare, ship_all

    outbox = _outbox()
    try:
        bench = identity(outbox, cfg.bench.name)
        requeued = outbox.retry_rejected() if args.retry_rejected else 0
        try:
            conn = pg.connect(lab, cfg.bench.name)
            with conn:
                if args.verify:
                    from app.lab.verify import verify

                    result = verify(outbox.path, conn, lab).as_dict()
                    _print_verify(result, args.json)
                    return 0 if result["ok"] else 1
                prepare(conn, lab, bench)
                report = ship_all(conn, lab, bench, outbox, lab.batch_size)
        except pg.LabError as exc:
            if not args.verify:  # the store's record says so too (lab sync --status)
                outbox.failed(str(exc.args[0]), now_iso(), url_without_secrets(lab.database_url))
            raise ValueError(exc.args[0]) from None
        state = outbox.state().as_dict()
        rejected = outbox.rejected_entries()
    finally:
        outbox.close()
    out = {"shipped": report.shipped, "rejected": report.rejected, "batches": report.batches,
           "requeued": requeued, "backlog": state["backlog"], "rejected_total": state["rejected"],
           "rejected_entries": rejected, "bench_id": bench.bench_id}
    if args.json:
        print(json.dumps(out, indent=2, ensure_ascii=False))
    else:
        if args.retry_rejected:
            print(_("queued {requeued} refused record(s) again").format(requeued=requeued))
        print(_("shipped {shipped} record(s) in {batches} batch(es); backlog {backlog}, "
                "{rejected} refused by the lab").format(
            shipped=out["shipped"], batches=out["batches"], backlog=out["backlog"],
            rejected=out["rejected_total"]))
        for entry in rejected[:5]:
            print(_("  refused: {table} {key} (queued {at}): {reason}").format(
                table=entry["tbl"], key=entry["row_key"], at=entry["queued_at"],
                reason=entry["rejected"]))
    return 1 if rejected else 0


def _print_verify(result: dict[str, Any], as_json: bool) -> None:
    if as_json:
        print(json.dumps(result, indent=2))
        return
    verdict = _("the lab matches this bench") if result["ok"] else \
        _("the lab does NOT match this bench")
    print(_("{verdict}: {rows} row(s); lost {lost}, mismatched {mismatched}, extra {extra}, "
            "duplicated {duplicated}").format(verdict=verdict, **{
                k: result[k] for k in ("rows", "lost", "mismatched", "extra", "duplicated")}))
    for line in result["examples"]:
        print(f"  {line}")



def _register_export(lab_sub: argparse._SubParsersAction) -> None:
    e = lab_sub.add_parser(
        "export", help="write the lab's tables as CSV files (one per table)",
        description=plain_help(
            "Writes benches.csv, runs.csv, calibrations.csv, procedure_points.csv, "
            "procedure_results.csv, alarms.csv and commissioning.csv into --out DIR, of "
            "one snapshot of the lab: the lab's columns (bench_name after bench_id), JSON "
            "as compact JSON text, times ISO 8601 UTC. --bench NAME: one bench's rows; "
            "--since ISO: the runs started at or after it with their points, results and "
            "alarms, and the calibrations and commissioning records made since. A "
            "non-empty DIR is refused unless --force."))
    e.add_argument("--out", metavar="DIR", required=True, help="the directory to write into")
    e.add_argument("--since", metavar="ISO", help="only records since this UTC date/time")
    e.add_argument("--force", action="store_true",
                   help="overwrite the CSV files of a non-empty DIR")
    e.add_argument("--json", action="store_true", help="print JSON")
    from app.commands._lab import add_lab_options

    add_lab_options(e, flag=False)
    e.set_defaults(func=run_export)


def run_export(args: argparse.Namespace) -> int:
    """``lab export``: the lab's tables as CSV files; prints the rows written."""
    from pathlib import Path

    from app.commands._lab import lab_connection
    from app.lab.queries import check_bench_text, check_out_dir, export_csv, parse_since

    since = None if args.since is None else parse_since(args.since)
    bench = None if args.bench is None else check_bench_text(args.bench)
    out = Path(args.out)
    check_out_dir(out, args.force)  # before connecting: refused without the lab
    with lab_connection(args.config) as (conn, lab):
        counts = export_csv(conn, out, bench, since, force=args.force, lab=lab)
    if args.json:
        print(json.dumps({"out": str(out), "tables": counts}, indent=2))
        return 0
    print(_("wrote {files} CSV file(s) into {out}:").format(files=len(counts), out=out))
    width = max(len(t) for t in counts)
    for table, n in counts.items():
        print(_("  {table}  {rows} row(s)").format(table=f"{table}.csv".ljust(width + 4),
                                                   rows=n))
    return 0
