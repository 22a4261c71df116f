"""The README's commands work as written: the set-up makes a virtual environment inside the clone and
installs what exists, the main job's command line is accepted (``--check``), the test command is the
one CI runs, every other ``zenfdi`` command shown is accepted, the output it explains has the shape
the code prints, and every page it links to exists."""

from __future__ import annotations

import re
import shlex
import subprocess
import tomllib
from pathlib import Path

import pytest

from tests.conftest import ROOT
from zenfdi.cli import main

README = (ROOT / "README.md").read_text()


def section(title: str) -> str:
    start = README.index(f"## {title}\n")
    end = README.find("\n## ", start + 1)
    return README[start : end if end > 0 else None]


def commands(block: str) -> list[str]:
    """The commands of a fenced shell block: comments and blank lines left out, continuations joined."""
    joined = block.replace("\\\n", " ")
    return [line.strip() for line in joined.splitlines() if line.strip() and not line.strip().startswith("#")]


def bash_blocks(text: str) -> list[str]:
    return re.findall(r"```bash\n(.*?)```", text, flags=re.S)


def two_commands() -> tuple[str, str]:
    blocks = bash_blocks(section("Two commands"))
    assert len(blocks) == 1, "one shell block in Two commands"
    found = commands(blocks[0])
    assert len(found) == 2, found
    return found[0], found[1]


def ci_test_command() -> str:
    lines = [line.strip() for line in (ROOT / ".ci" / "run").read_text().splitlines()]
    tests = [line for line in lines if "pytest" in line and not line.startswith("#")]
    assert len(tests) == 1, tests
    return tests[0]


def test_the_set_up_is_a_venv_inside_the_clone_and_installs_what_exists():
    setup, _ = two_commands()
    steps = setup.split(" && ")
    assert re.fullmatch(r"git clone \S+( \S+)? zenfdi", steps[0]), steps[0]
    assert steps[1:5] == ["cd zenfdi", "python3 -m venv .venv", ". .venv/bin/activate", 'pip install -e ".[test]"']
    extras = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["optional-dependencies"]
    assert "test" in extras
    assert steps[5].startswith("zenfdi run "), steps[5]
    # the whole line is valid shell as written (the clone's URL is the user's to fill in)
    checked = subprocess.run(["bash", "-n", "-c", setup], capture_output=True, text=True, timeout=10)
    assert checked.returncode == 0, checked.stderr


def test_the_main_job_is_accepted_as_written(tmp_path, monkeypatch, capsys):
    setup, _ = two_commands()
    argv = shlex.split(setup.split(" && ")[-1])
    (tmp_path / "configs").symlink_to(ROOT / "configs")  # a fresh clone: the configs, no results yet
    monkeypatch.chdir(tmp_path)
    assert main([*argv[1:], "--check"]) == 0
    assert '"scenario": "paper-simulation"' in capsys.readouterr().out
    assert not (tmp_path / "results").exists()


def test_the_test_command_is_what_ci_runs():
    _, tests = two_commands()
    activate, command = tests.split(" && ")
    assert activate == ". .venv/bin/activate"
    assert command == ci_test_command()


@pytest.mark.parametrize("line", [c for b in bash_blocks(README) for c in commands(b) if c.startswith("zenfdi ")])
def test_every_other_zenfdi_command_of_the_readme_is_accepted(line, tmp_path, monkeypatch, capsys):
    (tmp_path / "configs").symlink_to(ROOT / "configs")
    monkeypatch.chdir(tmp_path)
    assert main([*shlex.split(line)[1:], "--check"]) == 0, line


def shape(line: str) -> str:
    """A printed line with its numbers, paths and runner left out: what a run of the same scenario keeps."""
    line = re.sub(r"runner=\w+", "runner=R", line)
    line = re.sub(r"results in \S+", "results in DIR", line)
    return re.sub(r"-?\d+(\.\d+)?", "N", line)


def test_the_output_the_readme_explains_is_the_shape_the_code_prints(tmp_path, capsys):
    shown = re.findall(r"```\n(threshold=.*?)```", section("Two commands"), flags=re.S)
    assert len(shown) == 1
    assert main(["simulate", str(ROOT / "configs" / "paper-simulation.yaml"), "--out", str(tmp_path / "run"),
                 "--no-figures", "--no-mcap"]) == 0  # fmt: skip
    printed = [
        line for line in capsys.readouterr().out.splitlines() if line.startswith(("threshold=", "  ", "results"))
    ]
    assert [shape(line) for line in shown[0].splitlines()] == [shape(line) for line in printed]
    explained = section("What the output means")
    for term in ("Y_i", "μ_ik", "proven=True", "detected by [1:21.34", "observer:time", "max_age"):
        assert term in explained, term


def test_the_readme_is_short_and_every_page_it_links_exists():
    assert len(README.splitlines()) <= 220
    for link in re.findall(r"\]\(([^)#]+)(?:#[^)]*)?\)", README):
        if link.startswith("http"):
            continue
        assert (ROOT / link).exists(), link


def test_every_docs_page_links_to_pages_that_exist():
    for page in sorted((ROOT / "docs").glob("*.md")):
        for link in re.findall(r"\]\(([^)#]+)(?:#[^)]*)?\)", page.read_text()):
            if link.startswith("http"):
                continue
            assert (page.parent / link).exists(), f"{page.name}: {link}"


def test_the_license_is_the_one_pyproject_names():
    text = (ROOT / "LICENSE").read_text()
    assert text.startswith("MIT License") and "the zenfdi authors" in text
    assert tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["license"] == {"text": "MIT"}


def test_readme_lines_given_as_paths_exist():
    for path in re.findall(r"`((?:configs|docs|tests|bench)/[\w./-]+\.(?:yaml|md|py|png|json))`", README):
        assert Path(ROOT / path).exists(), path
