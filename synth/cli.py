"""``synth``: the command line. Thin: every subcommand lives in ``synth/commands/<name>.py`` and
exposes ``add_parser(subparsers)`` and ``run(args) -> int``.

Errors are handled here, once, for every command: whatever goes wrong, the command prints one
line on stderr, ``synth COMMAND: error: MESSAGE`` naming the file or the key, and never a
traceback. Exit codes:

== ==========================================================================================
0  success
1  runtime failure: a sample failed, the storage refused a write (permission, disk full),
   or an internal error (a bug: the line says so)
2  bad input: config, arguments, input files (missing, a folder, not UTF-8, empty, truncated,
   corrupt)
130 interrupted (Ctrl-C); resumable state is left as it was
== ==========================================================================================

``synth --debug COMMAND ...`` (or ``SYNTH_DEBUG=1``) lets an internal error raise with its full
traceback, for a bug report.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from collections.abc import Sequence

from synth import __version__
from synth.errors import SynthError

#: Subcommands listed first in ``--help``; every other module of ``synth/commands`` follows.
FIRST_COMMANDS = ("generate", "render", "pattern", "ppn")
#: Environment variable that shows the traceback of an internal error (as ``--debug`` does).
DEBUG_ENV = "SYNTH_DEBUG"
EXIT_INTERRUPTED = 130


class SynthArgumentParser(argparse.ArgumentParser):
    """argparse with a one-line error: ``synth train: error: ... (see `synth train --help`)``
    instead of the usage block plus the error."""

    def error(self, message: str):  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {message} (see `{self.prog} --help`)\n")


class DefaultsOnceHelpFormatter(argparse.HelpFormatter):
    """Adds ``(default: X)`` to an option's help only where it tells something: not for
    required options, flags, options whose default is None or empty, or a help text that
    already names its default."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        default = action.default
        if (
            "default" in text.lower()
            or action.required
            or not action.option_strings
            or default is None
            or default is argparse.SUPPRESS
            or isinstance(default, bool)
            or (isinstance(default, (list, tuple, str)) and len(default) == 0)
            or action.nargs == 0
        ):
            return text
        return text + " (default: %(default)s)"


def _formatter(base: type[argparse.HelpFormatter]) -> type[argparse.HelpFormatter]:
    """A command's formatter with :class:`DefaultsOnceHelpFormatter`'s defaults (argparse's
    ``ArgumentDefaultsHelpFormatter`` prints ``(default: None)`` and repeats named defaults)."""
    if issubclass(base, DefaultsOnceHelpFormatter):
        return base
    if base is argparse.ArgumentDefaultsHelpFormatter:
        base = argparse.HelpFormatter
    return type(f"DefaultsOnce{base.__name__}", (DefaultsOnceHelpFormatter, base), {})


def command_names() -> list[str]:
    """Every subcommand: one module per command in ``synth/commands``."""
    import pkgutil

    import synth.commands

    found = sorted(m.name for m in pkgutil.iter_modules(synth.commands.__path__) if not m.name.startswith("_"))
    return [n for n in FIRST_COMMANDS if n in found] + [n for n in found if n not in FIRST_COMMANDS]


def build_parser() -> argparse.ArgumentParser:
    parser = SynthArgumentParser(
        prog="synth",
        description="Physically based synthetic data for colour active stereo (RGB phase speckle, spectral Mitsuba 3).",
        epilog=f"Errors are one line and exit 2 (bad input) or 1 (runtime); --debug or {DEBUG_ENV}=1 shows the "
               "traceback of an internal error.",
    )
    parser.add_argument("--version", action="version", version=f"synth {__version__}")
    parser.add_argument("--debug", action="store_true", help="let an internal error raise with its traceback")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in command_names():
        module = importlib.import_module(f"synth.commands.{name}")
        p = module.add_parser(sub)
        p.formatter_class = _formatter(p.formatter_class)
        p.set_defaults(_run=module.run, _interrupt_hint=getattr(module, "INTERRUPT_HINT", ""))
    return parser


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


def error_line(command: str, exc: BaseException) -> tuple[str, int]:
    """The message and exit code of an exception that ended ``command``."""
    prog = f"synth {command}"
    if isinstance(exc, SynthError):
        return f"{prog}: error: {_one_line(exc)}", exc.exit_code
    if isinstance(exc, OSError):
        from synth.io.text import os_reason

        where = " ".join(os.fspath(f) for f in (exc.filename, exc.filename2) if f)
        return f"{prog}: error: {where + ': ' if where else ''}{os_reason(exc)}", 1
    if isinstance(exc, MemoryError):
        return f"{prog}: error: out of memory; use a smaller resolution, fewer workers or a smaller batch", 1
    detail = _one_line(exc)
    return (f"{prog}: internal error: {type(exc).__name__}{': ' + detail if detail else ''} "
            f"(a bug in synth; rerun with `synth --debug {command} ...` or {DEBUG_ENV}=1 for the traceback)"), 1


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help, --version, or a one-line usage error (exit 2)
        return exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 2)
    if not getattr(args, "_run", None):
        parser.print_help()
        return 2
    debug = bool(args.debug or os.environ.get(DEBUG_ENV, "").strip() not in ("", "0"))
    try:
        code = int(args._run(args) or 0)
        # a buffered stdout that cannot be written (disk full, closed pipe) fails here, as this
        # command's OS error (one line, exit 1), not in the interpreter's flush at exit (exit 120)
        sys.stdout.flush()
        return code
    except KeyboardInterrupt:
        hint = args._interrupt_hint
        print(f"synth {args.command}: interrupted" + (f"; {hint}" if hint else ""), file=sys.stderr)
        return EXIT_INTERRUPTED
    except Exception as exc:  # noqa: BLE001 - the one place where every error becomes one line
        if debug and not isinstance(exc, SynthError):
            raise
        line, code = error_line(args.command, exc)
        try:
            sys.stdout.flush()
        except (OSError, ValueError):
            _discard_stdout()
        print(line, file=sys.stderr)
        return code


def _discard_stdout() -> None:
    """Point a stdout that cannot be written at the null device, so that the interpreter's own
    flush at exit does not fail again over the same buffered text (the recipe of the Python
    documentation's note on SIGPIPE)."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        try:
            os.dup2(devnull, sys.stdout.fileno())
        finally:
            os.close(devnull)
    except (OSError, ValueError):  # no file descriptor (an in-process caller's stream)
        pass


if __name__ == "__main__":
    sys.exit(main())
