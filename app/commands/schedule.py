"""``fertibench schedule``: the stored versions of the predictive controller's schedule.

``list`` shows every version (newest first, the live one marked); ``show N`` its
segments; ``activate N`` prints the diff against the schedule that runs and makes N
live after confirmation (``--yes``, or typing ``y`` on a terminal) -- in a running engine
at once (bumpless), otherwise from the next start. Versions are made by ``fertibench
tune --method robust --save``.
"""

from __future__ import annotations

import argparse
import json
import sys

from app import config as config_mod
from app.commands._args import plain_help, whole
from control.text import Msg


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("schedule", help="stored schedule versions: list, show, activate",
                       description=plain_help(__doc__.split("\n\n", 1)[1]),
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("action", choices=("list", "show", "activate"))
    p.add_argument("version", nargs="?", type=whole(1, 2**31 - 1),
                   help="schedule version (show, activate)")
    p.add_argument("--config", help="bench config TOML (which bench)")
    p.add_argument("--yes", action="store_true", help="activate without asking")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from app.engine.ipc import EngineUnavailable, IpcClient
    from app.engine.paths import data_dir, read_running
    from app.engine.schedules import (
        active_schedule,
        describe_versions,
        schedule_diff,
        schedule_version,
    )
    from app.engine.service import store_path
    from app.engine.store import NotFound, Store

    cfg = config_mod.load(args.config)
    if args.action != "list" and args.version is None:
        raise ValueError(Msg("schedule {action} needs a VERSION (see: fertibench schedule list)",
                             action=args.action))
    if args.version is not None and args.version < 1:
        raise ValueError(Msg("VERSION must be >= 1, got {version}", version=args.version))
    with Store(store_path(data_dir())) as store:
        if args.action == "list":
            out: dict = {"versions": describe_versions(store)}
            live_version, _ = active_schedule(store)
            out["live"] = live_version if live_version is not None else "built-in"
            return _emit(args, out)
        try:
            schedule = schedule_version(store, args.version)
        except NotFound:
            raise ValueError(Msg("VERSION: no schedule version {version} (see: fertibench "
                                 "schedule list)",
                                 version=args.version)) from None
        if args.action == "show":
            return _emit(args, {"version": args.version, "schedule": schedule.to_dict()})
        live_version, live = active_schedule(store)
        diff = schedule_diff(live, schedule)
    out = {"version": args.version, "diff_against": live_version or "built-in",
           "diff": diff, "active": False}
    if not args.yes:
        if not sys.stdin.isatty():
            raise ValueError(Msg("activate needs --yes off a terminal (the diff is printed "
                                 "with --json)"))
        _print_diff(out)
        if input(f"make schedule version {args.version} live? [y/N] ").strip().lower() \
                not in ("y", "yes"):
            print("not activated")
            return 1
    running = read_running(cfg.bench.name)
    if running is not None:
        try:
            with IpcClient(running.socket, timeout_s=15.0) as client:
                client.call("take_control")
                client.call("schedule_activate", version=args.version)
            out.update(active=True, engine="switched now")
            return _emit(args, out)
        except EngineUnavailable:
            pass
    with Store(store_path(data_dir())) as store:
        store.activate_calibration(args.version)
    out.update(active=True, engine="from the next engine start")
    return _emit(args, out)


def _print_diff(out: dict) -> None:
    print(f"schedule version {out['version']} against {out['diff_against']}:")
    for row in out["diff"] or [{"segment": "-", "field": "(no change)", "old": "", "new": ""}]:
        print(f"  {row['segment']:>9} {row['field']:<10} {row['old']} -> {row['new']}")


def _emit(args: argparse.Namespace, out: dict) -> int:
    if args.json:
        print(json.dumps(out, indent=2, default=str))
        return 0
    if "versions" in out:
        print(f"live: {out['live']}")
        for v in out["versions"]:
            print(f"  {'*' if v['active'] else ' '} v{v['version']}  {v['created_at']}  "
                  f"{v['note']}")
        if not out["versions"]:
            print("  (no stored versions: the built-in schedule runs)")
    elif "schedule" in out:
        print(json.dumps(out["schedule"], indent=2))
    else:
        _print_diff(out)
        print(f"live ({out['engine']})" if out["active"] else "not activated")
    return 0
