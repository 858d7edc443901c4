"""Entry point of the ``kinetosis`` command.

Exit codes: 0 ok, 1 a check failed or a partial result (labelled in every output), 2 bad input
(message on stderr), 3 internal error (a bug: one clear line instead of a traceback; set
``KINETOSIS_TRACEBACK=1`` for the traceback), 130 interrupted.
"""
import os
import argparse
import importlib
import sys
from pathlib import Path

import kinetosis_ros
from kinetosis_ros import cli as cli_package
from kinetosis_ros.errors import InputError, raised_because_of


INTERNAL_ERROR = 3


def build_parser(command=None):
    """The ``kinetosis`` parser with every subcommand, or -- given the ``command`` about to
    run -- with only the module named after it when that module registers it: a command then
    imports only what it needs (``kinetosis score`` does not import the flight-control design
    tools and their scipy modules, ~1 s of start-up)."""
    parser = argparse.ArgumentParser(
        prog="kinetosis",
        description="Kinetosis (motion sickness) models, requirements and tools for rotorcraft AFCS.",
        epilog="example: kinetosis score bags/graph_new_seed1_lockstep_60s   "
               "(kinetosis COMMAND --help: each command's options and an example)",
    )
    parser.add_argument("--version", action="version", version=kinetosis_ros.__version__)
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND",
                                       help="one of these (kinetosis COMMAND --help)")
    if command is not None and _is_command_module(command):   # without listing the package
        _register(command, subparsers)
        if command in subparsers.choices:
            return _show_defaults(parser)
    import pkgutil

    names = sorted(m.name for m in pkgutil.iter_modules(cli_package.__path__)
                   if m.name not in ("main", "common", command))  # not commands
    for name in names:
        _register(name, subparsers)
    return _show_defaults(parser)


def _is_command_module(name):
    """A module ``cli/<name>.py`` exists (pkgutil's listing imports inspect: ~25 ms)."""
    return name not in ("main", "common") and name.isidentifier() and any(
        (Path(p) / f"{name}.py").is_file() for p in cli_package.__path__)


def _show_defaults(parser):
    """Every option's default in its --help: ' (default X)' appended where the help text does
    not state it already (flags, None and suppressed defaults say nothing); sub-parsers too."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in set(action.choices.values()):
                _show_defaults(sub)
            continue
        if (action.option_strings and action.help not in (None, argparse.SUPPRESS)
                and not any(action.default is v for v in (None, False, True, argparse.SUPPRESS))
                and "default" not in action.help):
            action.help += " (default %(default)s)"
    return parser


def _register(module_name, subparsers):
    module = importlib.import_module(f"{cli_package.__name__}.{module_name}")
    register = getattr(module, "register", None)
    if register is not None:
        register(subparsers)


BLAS_ONE_THREAD = ("score",)
"""Commands that run threads of their own (the scorer reads ahead, a cabin's streams run on
every core): OpenBLAS's threads, which spin after each call, would compete with them (a
12-seat score took twice the CPU and a second longer).  Set before numpy is imported; an
``OPENBLAS_NUM_THREADS`` of the user's wins."""


def main(argv=None):
    words = sys.argv[1:] if argv is None else list(argv)
    command = words[0] if words and not words[0].startswith("-") else None
    if command in BLAS_ONE_THREAD and "numpy" not in sys.modules:
        os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    parser = build_parser(command)
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help(sys.stderr)
        return 2
    from kinetosis_ros.cli.output import WRITTEN, report_written

    WRITTEN.clear()
    interrupts = []
    previous = _count_interrupts(interrupts)
    try:
        code = int(args.func(args) or 0)
        report_written(args.command)
        return code
    except KeyboardInterrupt:
        print(f"kinetosis {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # The reader (e.g. `| head`) went away: not an error of ours.
        sys.stderr.close()
        return 0
    except Exception as exc:  # noqa: BLE001 - every error gets its exit code and one line
        return _failure(args.command, exc, interrupted=bool(interrupts))
    finally:
        if previous is not None:
            import signal

            signal.signal(signal.SIGINT, previous)


def _count_interrupts(interrupts):
    """Python's Ctrl-C (KeyboardInterrupt), noting each in ``interrupts``: C code that a Ctrl-C
    interrupts may report an error of its own with no link to it (pybind11, in `kinetosis
    graph`'s rclpy node: "RuntimeError: Unable to convert call argument '0' to Python
    object").  Returns the handler replaced, or None where there is none to replace (another
    thread; a handler that is not Python's default one)."""
    import signal
    import threading

    if (threading.current_thread() is not threading.main_thread()
            or signal.getsignal(signal.SIGINT) is not signal.default_int_handler):
        return None

    def interrupt(signum, frame):
        interrupts.append(signum)
        raise KeyboardInterrupt

    return signal.signal(signal.SIGINT, interrupt)


def _failure(command, exc, interrupted=False):
    """Exit code and message of a command that raised ``exc`` (``interrupted``: after a
    Ctrl-C)."""
    if interrupted or raised_because_of(exc, KeyboardInterrupt) is not None:
        # Interrupted, and the cleanup on the way out failed too (or C code reported the
        # interrupt as its own error): still an interrupted run, with what failed said.
        print(f"kinetosis {command}: interrupted (and then {type(exc).__name__}: {exc})",
              file=sys.stderr)
        return 130
    if isinstance(exc, InputError):
        print(f"kinetosis {command}: error: {exc}", file=sys.stderr)
        return 2
    if isinstance(exc, OSError):
        # The OS refused a file operation the subcommand did not anticipate (disk full, ...).
        where = f" ({exc.filename})" if getattr(exc, "filename", None) else ""
        print(f"kinetosis {command}: error: {exc.strerror or exc}{where}", file=sys.stderr)
        return 2
    # Last resort: a bug.  Known classes are handled at their source.
    if os.environ.get("KINETOSIS_TRACEBACK"):
        raise exc
    print(f"kinetosis {command}: internal error: {type(exc).__name__}: {exc} "
          "(a bug: please report it with the command line; KINETOSIS_TRACEBACK=1 shows "
          "the traceback)", file=sys.stderr)
    return INTERNAL_ERROR


def entry():
    """The ``kinetosis`` command: :func:`main`, then the end of the process without the
    interpreter's teardown of every module (0.03-0.1 s of each command; 2.5 % of a 24-bag
    fleet on a Dask cluster).  Exit handlers, threads and the standard streams are finished
    as by ``sys.exit``: :func:`kinetosis_ros.processes.exit_skipping_finalisation`."""
    from kinetosis_ros.processes import exit_skipping_finalisation

    exit_skipping_finalisation(main())


if __name__ == "__main__":
    entry()
