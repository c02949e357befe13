"""Entry point of the ``grasp`` command: one module per subcommand."""

from __future__ import annotations

import argparse
import importlib
import sys

# subcommand modules, each with add_parser(subparsers); imported lazily so `grasp --help` is fast
SUBCOMMANDS = ["train", "evaluate", "calibrate", "predict", "export", "sim", "recipe"]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="grasp", description="Grasp detection: train, evaluate, predict, export.")
    sub = parser.add_subparsers(dest="command", required=True)
    for name in SUBCOMMANDS:
        try:
            module = importlib.import_module(f"grasp_cli.{name}")
        except ModuleNotFoundError as e:
            if e.name and e.name.startswith("grasp_cli"):
                continue
            raise
        module.add_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (FileNotFoundError, ValueError) as e:
        print(f"grasp {args.command}: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
