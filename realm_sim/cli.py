"""realm-sim: the Ameca face-and-neck twin driven by REALM; one sub-command per module in realm_sim/commands/.

Usage:
    realm-sim --help
    realm-sim play motion.npz --out runs/clip1 --video

Each command module has a docstring (its first line is the help text, the rest its usage),
`add_arguments(parser)` and `run(args) -> int`. An `InputError` (or an OSError, e.g. an output
that cannot be written) becomes a one-line message on stderr and exit code 2, as do usage errors;
Ctrl-C and SIGTERM unwind (temporary outputs removed) and exit 130 and 143.
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import signal
import sys
import threading

from realm_sim import __version__, commands
from realm_sim.errors import InputError


def _command_modules() -> dict[str, str]:
    """Command name (module name with '-' for '_') -> module path, sorted."""
    names = sorted(m.name for m in pkgutil.iter_modules(commands.__path__) if not m.name.startswith("_"))
    return {name.replace("_", "-"): f"{commands.__name__}.{name}" for name in names}


class _Parser(argparse.ArgumentParser):
    """argparse with its usage errors on one line (exit code 2), like every other error of the CLI."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser(argv: list[str]) -> argparse.ArgumentParser:
    parser = _Parser(prog="realm-sim", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"realm-sim {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    modules = _command_modules()
    # Import only the command being run (imports such as torch are slow); list the rest by name.
    chosen = next((a for a in argv if not a.startswith("-")), None)
    for name, path in modules.items():
        if name == chosen or chosen not in modules:
            module = importlib.import_module(path)
            doc = (module.__doc__ or name).strip()
            p = sub.add_parser(name, help=doc.splitlines()[0], description=doc,
                               formatter_class=argparse.RawDescriptionHelpFormatter)
            module.add_arguments(p)
            p.set_defaults(_run=module.run)
        else:
            sub.add_parser(name, add_help=False)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser(argv)
    args = parser.parse_args(argv)
    # SIGTERM (kill, timeout) unwinds like Ctrl-C, so temporary outputs are removed on the way out
    main_thread = threading.current_thread() is threading.main_thread()  # only it may set handlers
    previous = signal.signal(signal.SIGTERM, _terminated) if main_thread else None
    try:
        return int(args._run(args) or 0)
    except (InputError, OSError) as err:  # bad input, or an output the user named that cannot be written
        print(f"realm-sim {args.command}: error: {err}", file=sys.stderr)
        return 2
    except _Terminated:
        print(f"realm-sim {args.command}: terminated", file=sys.stderr)
        return 128 + signal.SIGTERM
    except KeyboardInterrupt:
        print(f"realm-sim {args.command}: interrupted", file=sys.stderr)
        return 130
    finally:
        if main_thread:
            signal.signal(signal.SIGTERM, previous)


class _Terminated(BaseException):
    """Raised in the main thread by SIGTERM; like KeyboardInterrupt, no `except Exception` catches it."""


def _terminated(signum, frame):
    raise _Terminated()


if __name__ == "__main__":
    sys.exit(main())
