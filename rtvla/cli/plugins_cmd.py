"""`rtvla plugins [--json]`: every discovered plugin per group, with its distribution."""

from __future__ import annotations

import argparse
import json

from rtvla.plugins.registry import GROUPS, discover


def add_parser(sub) -> None:
    p = sub.add_parser("plugins", help="list discovered plugins")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(handler=handle)


def handle(args: argparse.Namespace) -> int:
    listing = {group: [i.to_json() for i in discover(group)] for group in GROUPS.values()}
    if args.json:
        print(json.dumps(listing, indent=2))
        return 0
    for group, infos in listing.items():
        print(f"{group}:")
        if not infos:
            print("  (none)")
        for info in infos:
            status = "ok" if info["error"] is None else f"BROKEN: {info['error']}"
            print(f"  {info['name']:<16} {info['dist'] or '?':<24} {status}")
    return 0
