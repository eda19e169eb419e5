"""`hil`: the host-side command line. One module per subcommand in hil/commands/."""

from __future__ import annotations

import argparse
import importlib
import sys

from hil.config import ConfigError

# subcommand name -> module in hil.commands (each has add_arguments(parser) and run(args) -> int)
COMMANDS = {
    "simulate": "simulate",
    "optimize": "optimize",
    "identify": "identify",
    "bench": "bench",
    "tune": "tune",
    "budget": "budget",
    "record": "record",
    "audit": "audit",
    "recover": "recover",
    "replay": "replay",
    "export": "export",
    "report": "report",
    "campaign": "campaign",
    "keys": "keys",
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="hil",
        description="hil-bench host: adaptive PI speed tuning (CATSCG) of BLDC and DC motors, "
                    "in process or over CAN.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, module in COMMANDS.items():
        mod = importlib.import_module(f"hil.commands.{module}")
        p = sub.add_parser(name, help=mod.HELP, description=mod.__doc__,
                           formatter_class=argparse.RawDescriptionHelpFormatter)
        mod.add_arguments(p)
        p.set_defaults(_run=mod.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "_run", None):
        parser.print_help()
        return 2
    try:
        return args._run(args)
    except ConfigError as e:
        print(f"hil {args.command}: config error: {e}", file=sys.stderr)
        return 2
    except (ValueError, FileNotFoundError, RuntimeError) as e:
        print(f"hil {args.command}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"hil {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
