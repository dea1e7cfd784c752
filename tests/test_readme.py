"""Every train.py command the README shows is accepted as written: its flags, its overrides,
the files it names and the env it builds (``train.py --print-config``: nothing compiles)."""

import re
import shlex
from pathlib import Path

import pytest

import train

ROOT = Path(__file__).resolve().parents[1]


def _train_commands() -> list[str]:
    """The README's ``python train.py`` lines (continuations joined), but resumes, which need
    a run of their own, and the indented multi-host ones, which need a coordinator."""
    commands = []
    for block in re.findall(r"```bash\n(.*?)```", (ROOT / "README.md").read_text(), re.S):
        for line in block.replace("\\\n", " ").splitlines():
            if line.startswith("python train.py") and "--resume" not in line:
                commands.append(line)
    return commands


COMMANDS = _train_commands()


def test_the_readme_shows_train_commands():
    assert len(COMMANDS) >= 10


@pytest.mark.parametrize("command", COMMANDS,
                         ids=[" ".join(shlex.split(c, comments=True)[2:]) for c in COMMANDS])
def test_readme_train_command_is_accepted(command, monkeypatch, capsys):
    monkeypatch.chdir(ROOT)  # the paths it names are the checkout's
    argv = shlex.split(command, comments=True)[2:]
    assert train.main([*argv, "--print-config"]) == 0, capsys.readouterr().err
