"""The ``shared-control`` command line.

Each command is one module in :data:`COMMAND_PACKAGES` that defines ``COMMAND`` (the words a user
types, e.g. ``"reproduce banana"``), ``add_arguments(parser)`` and ``main(args) -> int``; its
docstring's first line is the help text. Commands are discovered, so adding one touches no other
file. Command modules keep heavy imports (mujoco, matplotlib, rerun) inside ``main``: building the
parser imports every command module.

Any :class:`~shared_control.errors.SharedControlError` becomes one paragraph on stderr and exit
code 2; nothing else is caught, so a bug still shows its traceback.

:func:`main` is the process entry point: it configures numba's kernel cache
(:func:`shared_control.configure_numba_cache`) before any command module is imported.
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys
from collections.abc import Sequence
from types import ModuleType

from shared_control import __version__, configure_numba_cache
from shared_control.errors import SharedControlError

#: Packages whose modules are commands. A module there without ``COMMAND`` is a helper, not a command.
COMMAND_PACKAGES = ("shared_control.commands", "shared_control.reproduce", "shared_control.bench")


def discover_commands() -> dict[str, ModuleType]:
    """``{"reproduce banana": module, ...}`` for every command module, sorted by its words."""
    found: dict[str, ModuleType] = {}
    for package_name in COMMAND_PACKAGES:
        package = importlib.import_module(package_name)
        for info in pkgutil.iter_modules(package.__path__):
            if info.name.startswith("_"):
                continue
            module = importlib.import_module(f"{package_name}.{info.name}")
            words = getattr(module, "COMMAND", None)
            if words is None:
                continue
            if words in found:
                raise RuntimeError(f"command {words!r} is defined by {found[words].__name__} and {module.__name__}")
            found[words] = module
    return dict(sorted(found.items()))


def _first_line(doc: str | None) -> str:
    return (doc or "").strip().splitlines()[0] if doc and doc.strip() else ""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="shared-control",
        description="Simulator for uncertainty-aware haptic shared control in robot teleoperation.",
    )
    parser.add_argument("--version", action="version", version=f"shared-control {__version__}")
    top = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    groups: dict[str, argparse._SubParsersAction] = {}
    for words, module in discover_commands().items():
        help_text = _first_line(module.__doc__)
        parts = words.split()
        if len(parts) == 1:
            sub = top.add_parser(parts[0], help=help_text, description=module.__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
        else:
            group, name = parts
            if group not in groups:
                gp = top.add_parser(group, help=f"{group} commands")
                groups[group] = gp.add_subparsers(dest="subcommand", metavar="WHAT", required=True)
            sub = groups[group].add_parser(name, help=help_text, description=module.__doc__,
                                           formatter_class=argparse.RawDescriptionHelpFormatter)
        module.add_arguments(sub)
        sub.set_defaults(_main=module.main)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command ``argv`` (default: ``sys.argv[1:]``); returns the exit code."""
    configure_numba_cache()  # before build_parser imports the command modules
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args._main(args) or 0)
    except SharedControlError as exc:
        print(f"shared-control: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("shared-control: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
