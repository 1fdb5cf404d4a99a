"""The ``benchfit`` command line: each subcommand parses, calls one library function, prints.

Errors caused by the user (bad arguments, bad files, bad configuration) are one line on
stderr and exit code 2, never a traceback.
"""

import argparse
import sys

from benchfit import __version__
from benchfit.errors import BenchfitError

EXIT_USAGE = 2


class _Parser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one line, exit code 2."""

    def error(self, message):
        sys.stderr.write(f"{self.prog}: error: {message}\n")
        raise SystemExit(EXIT_USAGE)


def build_parser():
    from benchfit.cli import campaign_cmd, microphonics_cmd, model_cmd, simulate_cmd

    parser = _Parser(prog="benchfit", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"benchfit {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    for module in (model_cmd, simulate_cmd, campaign_cmd, microphonics_cmd):
        module.register(sub)
    return parser


def main(argv=None):
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.handler(args) or 0)
    except BenchfitError as exc:
        sys.stderr.write(f"benchfit {args.command}: error: {exc}\n")
        return EXIT_USAGE
    except KeyboardInterrupt:
        sys.stderr.write("benchfit: interrupted\n")
        return 130
