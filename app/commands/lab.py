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
from app.i18n import _, field, pgettext
from app.reports import default_store_path
from control.text import Msg


def state_word(state: str) -> str:
    """A replication state (app.lab.shipper.STATES, and the store's own record: queued,
    failing) in the current language; an unknown one as it is."""
    words = {"starting": pgettext("lab state", "starting"),
             "synced": pgettext("lab state", "synced"),
             "shipping": pgettext("lab state", "shipping"),
             "unreachable": pgettext("lab state", "unreachable"),
             "refused": pgettext("lab state", "refused"),
             "error": pgettext("lab state", "error"),
             "queued": pgettext("lab state", "queued"),
             "failing": pgettext("lab state", "failing")}
    return words.get(state, state)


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
    """The replication's state: the running engine's, else the store's record."""
    from app.engine.ipc import EngineUnavailable, IpcClient
    from app.engine.paths import read_running
    from app.lab.settings import url_without_secrets

    running = read_running(cfg.bench.name)
    if running is not None:
        try:
            with IpcClient(running.socket, timeout_s=5.0) as client:
                live = client.call("status").get("lab") or {}
            if live.get("configured"):
                return {**live, "source": "engine"}
        except EngineUnavailable:
            pass
    outbox = _outbox()
    try:
        state = outbox.state().as_dict()
        bench_id = outbox.bench_id()
    finally:
        outbox.close()
    word = "failing" if state["failing_since"] else (
        "synced" if state["backlog"] == 0 and state["last_sync_at"] else "queued")
    return {"configured": True, "state": word, "lab": url_without_secrets(cfg.lab.database_url),
            "bench_id": bench_id, **state, "source": "store"}


def _print_status(s: dict[str, Any]) -> None:
    print(_("lab {lab}: {state}; bench id {bench_id}").format(
        lab=s["lab"], state=state_word(str(s["state"])), bench_id=s["bench_id"]))
    print(_("  backlog {backlog} record(s), {rejected} refused by the lab, {shipped} shipped "
            "in all").format(backlog=s["backlog"], rejected=s["rejected"],
                             shipped=s["shipped_total"]))
    print(_("  last sync: {at}").format(at=s["last_sync_at"] or _("never")))
    if s.get("oldest_queued_at"):
        print(_("  oldest queued: {at}").format(at=s["oldest_queued_at"]))
    if s.get("last_error"):
        since = s.get("failing_since")
        print((_("  failing since {since}: {error}") if since else
               _("  last error: {error}")).format(since=since, error=field(s, "last_error")))
    if s.get("source") == "store":
        print(_("  (no engine running: the state the store recorded)"))


def run_sync(args: argparse.Namespace) -> int:
    cfg, lab = _lab(args)
    if args.status:
        s = status_of(cfg)
        if args.json:
            print(json.dumps(s, indent=2, ensure_ascii=False))
        else:
            _print_status(s)
        return 0
    from app.lab import pg
    from app.lab.ship import identity, prepare, ship_all

    outbox = _outbox()
    try:
        bench = identity(outbox, cfg.bench.name)
        if args.retry_rejected:
            outbox.retry_rejected()
        try:
            conn = pg.connect(lab, cfg.bench.name)
        except pg.LabError as exc:
            raise ValueError(exc.args[0]) from None
        with conn:
            try:
                if args.verify:
                    from app.lab.verify import verify

                    result = verify(outbox.path, conn, lab).as_dict()
                    _print_verify(result, args.json)
                    return 0 if result["ok"] else 1
                prepare(conn, lab, bench)
                report = ship_all(conn, lab, bench, outbox, lab.batch_size)
            except pg.LabError as exc:
                raise ValueError(exc.args[0]) from None
        state = outbox.state().as_dict()
    finally:
        outbox.close()
    out = {"shipped": report.shipped, "rejected": report.rejected, "batches": report.batches,
           "backlog": state["backlog"], "rejected_total": state["rejected"],
           "bench_id": bench.bench_id}
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        print(_("shipped {shipped} record(s) in {batches} batch(es); backlog {backlog}, "
                "{rejected} refused by the lab").format(
            shipped=out["shipped"], batches=out["batches"], backlog=out["backlog"],
            rejected=out["rejected_total"]))
    return 0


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
