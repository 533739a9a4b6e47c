"""The `rivetplan` command line: one sub-command per module in app.commands."""

from __future__ import annotations

import argparse
import importlib
import logging
import sys

from dynamics.errors import RivetplanError

COMMANDS = ("pose", "map", "plan", "advise", "serve")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="rivetplan", description="Vibration-aware trajectory planning for percussive riveting"
    )
    parser.add_argument("--log-level", default="warning", help="logging level (default warning)")
    sub = parser.add_subparsers(dest="command", required=True)
    for name in COMMANDS:
        try:
            module = importlib.import_module(f"app.commands.{name}")
        except ModuleNotFoundError as exc:
            if exc.name != f"app.commands.{name}":
                raise
            continue
        module.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(level=args.log_level.upper(), format="%(levelname)s %(name)s: %(message)s")
    try:
        return int(args.run(args) or 0)
    except RivetplanError as exc:
        print(f"rivetplan: error: {exc.message}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
