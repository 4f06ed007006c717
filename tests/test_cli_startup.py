"""``twin --help`` and ``twin --version`` start at once: they import no sub-command module and
none of the heavy libraries (numpy, mujoco, rerun, matplotlib, dask, scipy)."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

import twin
from twin.cli import COMMAND_HELP, COMMANDS, build_parser

HEAVY = ("numpy", "mujoco", "rerun", "matplotlib", "dask", "scipy", "pyarrow", "mcap")

LOADED = """
import json, sys
import twin.cli
try:
    twin.cli.main(sys.argv[1:])
except SystemExit:
    pass
print(json.dumps(sorted(sys.modules)), file=sys.stderr)
"""


def modules_loaded_by(*argv: str) -> tuple[str, list[str]]:
    """stdout of ``twin ARGV`` run in a fresh interpreter, and the modules it had loaded."""
    result = subprocess.run([sys.executable, "-c", LOADED, *argv], capture_output=True,
                            text=True, timeout=60, check=True)
    return result.stdout, json.loads(result.stderr.strip().splitlines()[-1])


@pytest.mark.parametrize("argv", [("--help",), ("--version",), ()])
def test_top_level_imports_nothing_heavy(argv):
    _, modules = modules_loaded_by(*argv)
    heavy = [m for m in modules if m.split(".")[0] in HEAVY]
    assert heavy == []
    commands = [m for m in modules if m.startswith("twin.cli.") and m != "twin.cli.parse_error"]
    assert commands == []  # parse_error: the one-line argparse error, standard library only


def test_help_lists_every_command_with_its_line():
    out, _ = modules_loaded_by("--help")
    flat = " ".join(out.split())
    for name, line in COMMAND_HELP.items():
        assert name in out
        assert " ".join(line.split()) in flat, name


def test_version_prints_the_package_version():
    out, _ = modules_loaded_by("--version")
    assert out.strip() == f"twin {twin.__version__}"


def test_package_version_is_the_installed_distributions():
    import importlib.metadata

    assert twin.__version__ == importlib.metadata.version("khepera-twin")


def test_each_command_module_registers_the_help_line_of_the_table():
    """The stubs ``twin --help`` shows and the real parsers say the same thing."""
    parser = build_parser(full=True)
    subparsers = parser._subparsers._group_actions[0]
    registered = {action.dest: action.help for action in subparsers._choices_actions}
    assert tuple(registered) == COMMANDS
    assert registered == COMMAND_HELP


@pytest.mark.parametrize("name", ["plot", "view"])
def test_a_command_word_imports_only_its_module_and_its_help_nothing_heavy(name):
    _, modules = modules_loaded_by(name, "--help")
    assert f"twin.cli.{name}" in modules
    others = {f"twin.cli.{other}" for other in COMMANDS} - {f"twin.cli.{name}"}
    assert others.isdisjoint(modules)
    assert [m for m in modules if m.split(".")[0] in HEAVY] == []
