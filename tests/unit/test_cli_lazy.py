"""Facts about the command line's lazy imports: ``tubefly --help`` lists every command
without importing the simulator, and the help it shows for lazily imported commands is
their own."""

from __future__ import annotations

import importlib
import inspect
import subprocess
import sys

from tubefly.cli import _LAZY_COMMANDS


def test_lazy_commands_show_their_own_help() -> None:
    for name, (module, attr, first_line) in _LAZY_COMMANDS.items():
        cmd = getattr(importlib.import_module(module), attr)
        assert cmd.name == name
        assert inspect.cleandoc(cmd.help or "").splitlines()[0] == first_line


def test_help_imports_neither_numpy_nor_numba() -> None:
    code = (
        "import sys\n"
        "from click.testing import CliRunner\n"
        "from tubefly.cli import main\n"
        "out = CliRunner().invoke(main, ['--help']).output\n"
        "assert all(n in out for n in ('fly', 'world', 'sweep', 'sweep-report', 'bench'))\n"
        "print(sorted(m for m in ('numpy', 'numba', 'pydantic', 'rich') if m in sys.modules))\n"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert res.stdout.strip() == "[]"
