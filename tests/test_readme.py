"""The README is a front page whose every statement holds: the two commands, the example, the command table,
the scenario list and the links."""

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).parents[1]
TEXT = (ROOT / "README.md").read_text()


def _commands():
    import click

    from slung.cli import main

    return set(main.list_commands(click.Context(main, info_name="slung")))


def test_readme_is_a_front_page():
    assert len(TEXT.splitlines()) < 200
    first = re.search(r"```bash\n(.*?)```", TEXT, re.S).group(1)
    assert first == 'pip install . && slung run\npip install ".[test]" && pytest\n'
    code = re.search(r"```python\n(.*?)```", TEXT, re.S).group(1)
    assert len(code.strip().splitlines()) <= 10


def test_readme_example_runs(tmp_path, monkeypatch):
    """The example runs as written, and what its comments promise holds."""
    code = re.search(r"```python\n(.*?)```", TEXT, re.S).group(1)
    monkeypatch.chdir(tmp_path)
    env = {}
    exec(compile(code, "README.md", "exec"), env)
    out = tmp_path / "runs" / "mine"
    for name in ("trajectory.parquet", "metrics.json", "config.toml"):
        assert (out / name).is_file(), name
    assert len(list((out / "figures").glob("*.png"))) == 6
    assert len(env["figs"]) == 6
    assert len(env["df"]) == 20_000 and env["result"].status == "ok"  # one row per control step of 20 s at 1 kHz


def test_command_table_lists_every_command():
    table = TEXT.split("## Command line", 1)[1].split("\n## ", 1)[0]
    named = set(re.findall(r"`slung ([a-z][a-z-]*)", table))
    assert named == _commands(), (named ^ _commands())


def test_command_table_options_exist():
    """Every option the table shows for a command is one that command accepts."""
    from click.testing import CliRunner

    from slung.cli import main

    table = TEXT.split("## Command line", 1)[1].split("\n## ", 1)[0]
    for row in table.splitlines():
        for cmd, rest in re.findall(r"`slung ([a-z][a-z-]*)([^`]*)`", row):
            helptext = CliRunner().invoke(main, [cmd, "--help"]).output
            for opt in re.findall(r"(--[a-z][a-z-]*)", rest):
                assert opt in helptext, (cmd, opt)


def test_scenario_list_is_the_built_in_one():
    import slung

    section = TEXT.split("## Scenarios", 1)[1].split("\n## ", 1)[0]
    listed = re.findall(r"^- `([a-z-]+)", section, re.M)
    assert listed == list(slung.scenarios.DESCRIPTIONS), listed


@pytest.mark.parametrize("target", sorted(set(re.findall(r"\]\(([^)#]+)(?:#[^)]*)?\)", TEXT))))
def test_links_resolve(target):
    assert not target.startswith("http"), target
    assert (ROOT / target).exists(), target
