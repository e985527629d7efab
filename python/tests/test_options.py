"""The Python options are the CLI's: same names, same defaults (docs/cli.md is the CLI's
--help, checked against the binary by tests/cli_doc.rs)."""

import re

import pytest

import velmap
from conftest import REPO


def cli_options(command):
    """{python_name: default text or None} of `velmap COMMAND --help` as docs/cli.md has it."""
    doc = (REPO / "docs" / "cli.md").read_text()
    section = doc.split(f"## velmap {command}\n", 1)[1].split("\n## ", 1)[0]
    opts = {}
    current = None
    for line in section.splitlines():
        m = re.match(r"\s+(?:-\w, )?--([a-z0-9-]+)", line)
        if m:
            current = m.group(1).replace("-", "_")
            opts[current] = None
            d = re.search(r"\[default: ([^\]]+)\]", line)
            if d:
                opts[current] = d.group(1)
        elif current:
            d = re.search(r"\[default: ([^\]]+)\]", line)
            if d:
                opts[current] = d.group(1)
    return opts


@pytest.mark.parametrize("command", ["map", "fit", "pair"])
def test_names_and_defaults_are_the_clis(command):
    py = velmap.options(command)
    cli = cli_options(command)
    # `--debug` (backtraces) and `--threads` are global CLI flags; Python has `threads=`.
    not_options = {"out", "force", "help", "threads", "json", "debug"}
    assert set(py) == set(cli) - not_options
    for name, o in py.items():
        if not o["flag"]:
            assert o["default"] == cli[name], name
        assert o["help"].strip(), f"{name} has no documentation"


def test_documented_units_in_docstrings():
    doc = velmap.map.__doc__
    assert "search_kms: Half-width of the velocity search range, km/s." in doc
    assert "Default: 800" in doc
    assert "delta:" in velmap.fit.__doc__ and "chains:" in velmap.fit.__doc__


def test_unknown_and_bad_options_name_the_option(cube):
    with pytest.raises(TypeError, match="unknown option 'serch_kms'"):
        velmap.map(cube, serch_kms=300)
    with pytest.raises(ValueError, match="crit-scale"):
        velmap.map(cube, crit_scale=-1.0)
    with pytest.raises(ValueError, match="technique"):
        velmap.map(cube, technique="nonsense")
    with pytest.raises(ValueError, match="threads"):
        velmap.map(cube, threads=0)
