"""scripts/dev.py's argument handling (`test --fast` skips slow tests), with the venv set-up
and every subprocess replaced: nothing is installed or run."""

from __future__ import annotations

import importlib.util
import subprocess
from pathlib import Path
from types import ModuleType
from typing import Any

import pytest

from tests.conftest import REPO_ROOT


@pytest.fixture
def dev(monkeypatch: pytest.MonkeyPatch) -> ModuleType:
    spec = importlib.util.spec_from_file_location("dev_script", REPO_ROOT / "scripts" / "dev.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    monkeypatch.setattr(module, "setup", lambda: None)
    return module


def commands(dev: ModuleType, monkeypatch: pytest.MonkeyPatch, argv: list[str]) -> list[list]:
    """The commands `dev.py ARGV` runs (each answered with exit 0), and checks the exit 0."""
    ran: list[list[str]] = []

    def fake_run(cmd: list[str], **kwargs: Any) -> subprocess.CompletedProcess[str]:
        ran.append([str(part) for part in cmd])
        return subprocess.CompletedProcess(cmd, 0)

    monkeypatch.setattr(dev.subprocess, "run", fake_run)
    assert dev.main(argv) == 0
    return ran


def pytest_part(command: list[str]) -> list[str]:
    assert command[0].endswith(str(Path(".venv") / "bin" / "python"))
    assert command[1:3] == ["-m", "pytest"]
    return command[3:]


def test_fast_leaves_out_the_slow_tests(dev: ModuleType, monkeypatch: pytest.MonkeyPatch) -> None:
    (command,) = commands(dev, monkeypatch, ["test", "--fast"])
    assert pytest_part(command) == ["-m", "not slow"]


def test_without_fast_every_test_runs(dev: ModuleType, monkeypatch: pytest.MonkeyPatch) -> None:
    (command,) = commands(dev, monkeypatch, ["test", "-q", "tests/test_types.py"])
    assert pytest_part(command) == ["-q", "tests/test_types.py"]


def test_fast_combines_with_a_marker_and_keeps_other_arguments(
    dev: ModuleType, monkeypatch: pytest.MonkeyPatch
) -> None:
    (command,) = commands(dev, monkeypatch, ["test", "-x", "--fast", "-m", "not ray", "-q"])
    assert pytest_part(command) == ["-x", "-m", "(not ray) and not slow", "-q"]


def test_ci_runs_lint_then_the_whole_suite(
    dev: ModuleType, monkeypatch: pytest.MonkeyPatch
) -> None:
    lint_check, lint_format, tests = commands(dev, monkeypatch, ["ci"])
    assert lint_check[1:] == ["-m", "ruff", "check", "."]
    assert lint_format[1:] == ["-m", "ruff", "format", "--check", "."]
    assert pytest_part(tests) == []


def test_an_unknown_task_prints_the_usage_and_exits_2(
    dev: ModuleType, capsys: pytest.CaptureFixture[str]
) -> None:
    assert dev.main(["tset"]) == 2
    assert "--fast" in capsys.readouterr().out


def test_pip_says_what_it_installs_and_shows_its_progress(
    dev: ModuleType, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    ran: list[list[str]] = []
    monkeypatch.setattr(dev.subprocess, "run", lambda cmd, **kwargs: ran.append(list(cmd)))
    dev._pip("Ray", "-r", "requirements/ray.txt")
    (command,) = ran
    assert command[1:4] == ["-m", "pip", "install"] and "-q" not in command  # pip's progress
    out = capsys.readouterr().out.splitlines()
    assert out[0] == "== installing Ray"
    assert out[1] == "+ install --disable-pip-version-check -r requirements/ray.txt"
    assert out[2].startswith("== installed Ray in ") and out[2].endswith(" s")
