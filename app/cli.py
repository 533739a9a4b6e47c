"""The `rivetplan` command line: one sub-command per module in app.commands."""

from __future__ import annotations

import argparse
import importlib
import logging
import sys

from dynamics.errors import RivetplanError

COMMANDS = ("pose", "map", "plan", "advise", "serve", "identify", "solvers")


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


OWN_PARSER = ("identify",)  # commands that parse the rest of the line themselves


def _parse(parser: argparse.ArgumentParser, argv: list[str]) -> argparse.Namespace:
    """Global options, then the command; a command in OWN_PARSER gets the rest verbatim (so
    that `identify --out F RECORDS...` and `identify simulate ...` both reach its parsers)."""
    i = 0
    while i < len(argv) and argv[i].startswith("-"):
        i += 1 if "=" in argv[i] or argv[i] in ("-h", "--help") else 2
    if i < len(argv) and argv[i] in OWN_PARSER:
        args = parser.parse_args(argv[: i + 1] + ["--"])
        args.argv = argv[i + 1:]
        return args
    return parser.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    from rivetplan._install import check_packages

    check_packages()  # ForeignPackageError before anything imports a stranger's package
    parser = build_parser()
    args = _parse(parser, list(sys.argv[1:] if argv is None else argv))
    logging.basicConfig(level=args.log_level.upper(), format="%(levelname)s %(name)s: %(message)s")
    try:
        return int(args.run(args) or 0)
    except RivetplanError as exc:
        print(f"rivetplan: error: {exc.message}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
