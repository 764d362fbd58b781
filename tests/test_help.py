"""`--help` of every command at several terminal widths (typer.testing.CliRunner, COLUMNS).

The truths here come from the commands' own docstrings and the Typer parameters, read
independently of the help formatter: every example line of a docstring must come out as one
unbroken line, usage lines show metavars (no ``{CARD}``, no ``<list[float]>``), and the
command list is never cut with an ellipsis.
"""
from __future__ import annotations

import inspect
import re

import pytest
import typer.main
from typer.testing import CliRunner

from plyfit.cli import app

WIDTHS = (40, 80, 120, 200)
COMMANDS = (["simulate"], ["fit"], ["report"], ["diagnose"], ["interlayer"], ["interlayer", "generate"],
            ["interlayer", "inspect"], ["interlayer", "compress"])


def _command(path: list[str]):
    cmd = typer.main.get_command(app)
    for name in path:
        cmd = cmd.commands[name]
    return cmd


def _help(path: list[str], width: int) -> str:
    res = CliRunner().invoke(app, [*path, "--help"], env={"COLUMNS": str(width)}, terminal_width=width)
    assert res.exit_code == 0, res.output
    return res.output


def _examples(cmd) -> list[str]:
    """Example lines of a docstring: indented lines that start with 'plyfit '."""
    text = inspect.cleandoc(cmd.help or "")
    return [ln.strip() for ln in text.splitlines() if ln.startswith((" ", "\t")) and ln.strip().startswith("plyfit ")]


@pytest.mark.parametrize("width", WIDTHS)
@pytest.mark.parametrize("path", COMMANDS, ids=" ".join)
def test_examples_are_never_rewrapped(path, width):
    cmd = _command(path)
    examples = _examples(cmd)
    if len(path) == 1 and path[0] != "interlayer":
        assert examples, f"plyfit {path[0]} --help has no example"
    lines = [ln.strip() for ln in _help(path, width).splitlines()]
    for ex in examples:
        assert ex in lines, f"example {ex!r} broken at {width} columns"


@pytest.mark.parametrize("width", (80, 200))
@pytest.mark.parametrize("path", COMMANDS, ids=" ".join)
def test_usage_and_arguments_show_metavars(path, width):
    out = _help(path, width)
    assert not re.search(r"\{[A-Z_]+", out), "no {CARD} placeholders"
    assert not re.search(r"<(list\[|path>|str>|int>|float>)", out), "no <type> placeholders"
    cmd = _command(path)
    usage = out.split("\n\n")[0].replace("\n", " ")
    for p in cmd.params:
        if p.param_type_name == "argument":
            name = p.metavar or p.name.upper()
            assert name in usage
        elif p.param_type_name == "option" and not p.is_flag:
            options = out.split("Options:")[1].splitlines()
            record = next(ln for ln in options if ln.strip().startswith("-") and max(p.opts, key=len) in ln)
            mv = record.split(max(p.opts, key=len), 1)[1].split()[0]
            assert re.fullmatch(r"[A-Z_.,|a-z0-9]+", mv) and not mv.startswith("<"), record


@pytest.mark.parametrize("width", WIDTHS)
@pytest.mark.parametrize("path", [[], ["interlayer"]], ids=["plyfit", "interlayer"])
def test_command_list_is_complete(path, width):
    out = _help(path, width)
    assert "…" not in out and "..." not in out.split("Commands:")[1]
    listing = " ".join(out.split("Commands:")[1].split())
    from plyfit.cli.app import SHORT_HELP
    group = _command(path)
    for name, cmd in group.commands.items():
        short = SHORT_HELP.get(name) or inspect.cleandoc(cmd.help or "").split("\n\n")[0]
        assert " ".join(short.split()) in listing, (name, width)
        if width >= 80:   # fits one line next to the name at the usual width
            assert any(ln.strip().startswith(name) and ln.rstrip().endswith(short.split()[-1])
                       for ln in out.splitlines()), (name, width)


def test_wide_terminal_uses_the_width_for_prose():
    narrow, wide = _help(["fit"], 80), _help(["fit"], 200)
    assert max(map(len, wide.splitlines())) > 80 >= max(len(ln) for ln in narrow.splitlines()
                                                         if not ln.strip().startswith("plyfit "))


def test_gitignore_covers_the_readme_example_outputs():
    """Every `--out X` / `> X` target of the README's shell examples is ignored by git."""
    from pathlib import Path
    root = Path(__file__).resolve().parent.parent
    readme = (root / "README.md").read_text(encoding="utf-8")
    blocks = re.findall(r"```bash\n(.*?)```", readme, re.S)
    targets = set()
    for block in blocks:
        for line in block.splitlines():
            if line.strip().startswith("#") or "plyfit" not in line:
                continue
            targets |= set(re.findall(r"(?:--out|-o)\s+([\w./-]+)", line))
            targets |= set(re.findall(r">\s*([\w./-]+)", line))
    assert {"fit_peek", "sim", "sim_ramp", "diag_concealed", "il10", "il48", "my_h.csv", "V25.csv"} <= targets
    patterns = {ln.strip().strip("/") for ln in (root / ".gitignore").read_text().splitlines()
                if ln.strip() and not ln.startswith("#")}
    missing = sorted(t for t in targets if t.split("/")[0] not in patterns)
    assert not missing, f".gitignore lacks {missing}"


def test_the_command_line_starts_without_plotting_or_fitting_modules():
    """`plyfit --help` and every worker process (spawned workers import the command line's
    main module) load the command line without matplotlib.pyplot (~0.4 s) or the fit engine:
    those are imported by the command that needs them."""
    import subprocess
    import sys
    code = ("import sys, plyfit.cli; "
            "print(sorted(m for m in ('matplotlib.pyplot', 'plyfit.fit.engine', 'scipy.optimize') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"
