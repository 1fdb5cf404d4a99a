"""The ``benchfit`` command line: each subcommand parses, calls one library function, prints.

Errors caused by the user (bad arguments, bad files, bad configuration) are one line on
stderr and exit code 2, never a traceback.
"""

import argparse
import json
import signal
import sys

from benchfit import __version__
from benchfit.errors import BenchfitError, ComputationError

EXIT_USAGE = 2


class _Parser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one line, exit code 2."""

    def error(self, message):
        sys.stderr.write(f"{self.prog}: error: {message}\n")
        raise SystemExit(EXIT_USAGE)


class _CiteAction(argparse.Action):
    def __init__(self, option_strings, dest, **kw):
        super().__init__(option_strings, dest, nargs=0, default=argparse.SUPPRESS, **kw)

    def __call__(self, parser, namespace, values, option_string=None):
        from benchfit.references import REFERENCES

        sys.stdout.write(REFERENCES)
        parser.exit(0)


def build_parser():
    from benchfit.cli import campaign_cmd, epics_cmd, microphonics_cmd, model_cmd, operation_cmd, simulate_cmd

    parser = _Parser(prog="benchfit", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"benchfit {__version__}")
    parser.add_argument("--cite", action=_CiteAction, help="print what benchfit implements and its references")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    for module in (model_cmd, simulate_cmd, campaign_cmd, microphonics_cmd, operation_cmd, epics_cmd):
        module.register(sub)
    return parser


class Terminated(BaseException):
    """SIGTERM (or SIGHUP) arrived: unwind like an interrupt, so that no temporary output is left behind."""

    def __init__(self, signum):
        super().__init__(signum)
        self.signum = signum


def _on_signal(signum, frame):
    raise Terminated(signum)


def _install_signal_handlers():
    for name in ("SIGTERM", "SIGHUP"):
        sig = getattr(signal, name, None)
        if sig is not None:
            try:
                signal.signal(sig, _on_signal)
            except (ValueError, OSError):  # not the main thread, or not supported here
                pass


def main(argv=None):
    parser = build_parser()
    args = parser.parse_args(argv)
    _compile_ahead(args, _compile_note(args))
    previous = {s: signal.getsignal(s) for s in (signal.SIGTERM,)}
    _install_signal_handlers()
    try:
        return int(args.handler(args) or 0)
    except BenchfitError as exc:
        sys.stderr.write(f"benchfit {args.command}: error: {_one_line(exc)}\n")
        return EXIT_USAGE
    except ComputationError as exc:  # a computation that reached no result: said in one line, exit 1
        sys.stderr.write(f"benchfit {args.command}: failed: {_one_line(exc)}\n")
        return 1
    except (OSError, json.JSONDecodeError, UnicodeDecodeError) as exc:
        # a file the user named that cannot be read or written: a usage error, never a traceback
        sys.stderr.write(f"benchfit {args.command}: error: {_os_message(exc)}\n")
        return EXIT_USAGE
    except KeyboardInterrupt:
        sys.stderr.write("benchfit: interrupted\n")
        return 130
    except Terminated as exc:
        sys.stderr.write(f"benchfit: terminated by signal {exc.signum}\n")
        return 128 + int(exc.signum)
    finally:
        for s, h in previous.items():
            try:
                signal.signal(s, h)
            except (ValueError, OSError):
                pass


def _compile_note(args):
    """One line the first time the simulator's kernels must be compiled, so a slow first run is explained; returns
    the kernel families (:mod:`benchfit.simulate.compile_ahead`) to compile, in the order the command reaches them
    (with --quiet too, without the note)."""
    if args.command not in ("run", "synth", "stage", "operate"):  # these simulate
        return []
    if args.command == "stage" and args.stage in ("project", "record", "microphonics"):  # these do not
        return []
    import os

    if os.environ.get("BENCHFIT_PURE_PYTHON"):
        return []
    from benchfit.simulate import fast, fast_steady, forced, forced2d, jenkins, jenkins2d
    from benchfit.simulate.compile_ahead import FAMILIES
    from benchfit.simulate.fast import kernel_needs_compiling as needs

    # the families each command reaches (a campaign's contact and operation are known only once it is read)
    uses = {"run": FAMILIES, "operate": ("forced", "forced2d", "elastic2d"),
            "synth": ("rigid", "elastic", "forced") if getattr(args, "contact", None) == "elastic"
            else ("rigid", "forced"),
            "stage": {"analysis": ("rigid", "elastic"), "operation": ("forced", "forced2d", "elastic2d"),
                      "report": ("rigid", "forced2d")}.get(getattr(args, "stage", None), ())}[args.command]
    # (name, family, compile needed, about how long on one core in this order); the first includes numba's own
    # start (about 5 s)
    kernels = [("steady-state", "rigid", lambda: fast.needs_compiling() or needs(fast_steady._steady), 15),
               ("elastic-contact", "elastic", lambda: needs(jenkins._run) or needs(jenkins._steady), 10),
               ("forced-response", "forced", forced.needs_compiling, 3),
               ("2D forced-response", "forced2d", forced2d.needs_compiling, 4),
               ("2D elastic-contact", "elastic2d", jenkins2d.needs_compiling, 2)]
    todo = [(name, family, sec) for name, family, need, sec in kernels if family in uses and need()]
    if todo and not _some_config_loads(args):
        return []  # nothing will simulate: the handler reports the mistake in its one line, without a compile
    if todo and not getattr(args, "quiet", False):
        what = ", ".join(name for name, _, _ in todo) + (" kernels" if len(todo) > 1 else " kernel")
        ahead = _ahead_workers(args) > 1 and len(todo) > 1
        sys.stderr.write(f"benchfit: compiling the simulator once ({what}, about {sum(s for _, _, s in todo)} s"
                         + (", partly in a second process" if ahead else "") + "); later runs reuse it\n")
    return [family for _, family, _ in todo]


def _some_config_loads(args):
    """Whether any campaign config the command names passes validation (True when it names none): a mistake in
    every one of them is reported before any kernel is compiled, and the compile note is not printed with it."""
    if args.command == "run":
        paths = list(args.configs)
    elif args.command == "stage":
        paths = [args.config]
    else:
        return True  # synth writes its config; operate reads a finished run's
    from benchfit.config import load_config
    from benchfit.errors import BenchfitError

    for path in paths:
        try:
            load_config(path)
        except (BenchfitError, OSError, ValueError):
            continue
        return True
    return False


def _ahead_workers(args):
    from benchfit.cpus import available_cpus

    n = getattr(args, "workers", None)
    return n if n is not None else available_cpus()


def _compile_ahead(args, families):
    """With a second CPU allowed (--workers, default all), the kernels this command reaches after the first are
    compiled in a second process while this one compiles the first and works on
    (:mod:`benchfit.simulate.compile_ahead`)."""
    if len(families) < 2 or _ahead_workers(args) < 2:
        return
    from benchfit.simulate import compile_ahead

    compile_ahead.start(families[1:])


def _one_line(exc):
    text = str(exc)
    return " ".join(text.split()) if "\n" in text else text


def _os_message(exc):
    if isinstance(exc, OSError):
        where = f"{exc.filename}: " if exc.filename else ""
        return f"{where}{exc.strerror or exc}"
    if isinstance(exc, json.JSONDecodeError):
        return f"not valid JSON (line {exc.lineno}: {exc.msg})"
    return str(exc)
