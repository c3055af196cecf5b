"""train_mapgr stopped from outside, as a user stops it: SIGKILL while validating, Ctrl-C (a
real SIGINT to the process group) during a step or a validation, and `--resume` of a run
that is already complete. Every expected validation ends up in metrics.json and predictions/,
an interrupt prints one line and exits 130 with a checkpoint of whole steps."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
from dataclasses import replace
from pathlib import Path
from typing import Any

import pytest
import torch

from mapdata.cli import train_mapgr
from mapdata.mapgr import train as train_module
from mapdata.mapgr.checkpoint import CHECKPOINT_NAME, METRICS_NAME, PREDICTIONS_DIR
from mapdata.mapgr.config import ModelConfig
from tests.conftest import MAPGR_TINY_MODEL, REPO_ROOT

pytestmark = pytest.mark.slow

STEPS, VAL_EVERY = 12, 3
VALIDATION_STEPS = [3, 6, 9, 12]
# The CLI with the conftest's tiny model (train_mapgr has no flag for each of its sizes);
# HOLD_AT stalls the run where the test stops it: "validate:N" before step N's predictions
# are written (long enough to be killed there), "step:N" for a few seconds inside step N.
DRIVER = """
import os, sys, time
from dataclasses import replace
from mapdata.cli import train_mapgr
from mapdata.mapgr import train as train_module
from mapdata.mapgr import train as train_module
from mapdata.mapgr.config import ModelConfig
from tests.conftest import MAPGR_TINY_MODEL

make_config = train_mapgr.config_from_args
train_mapgr.config_from_args = lambda args: replace(
    make_config(args), model=ModelConfig(**MAPGR_TINY_MODEL)
)
kind, _, at = os.environ.get("HOLD_AT", "none:0").partition(":")
if kind == "validate":
    save = train_module.save_predictions
    def held_save(predictions, path):
        if path.name == f"step_{int(at):07d}.parquet":
            print(f"HOLD validating {at}", flush=True)
            time.sleep(600)
        return save(predictions, path)
    train_module.save_predictions = held_save
elif kind == "step":
    indices = train_module.StepSampler.indices
    def held_indices(self, step):
        if step == int(at):
            print(f"HOLD step {at}", flush=True)
            time.sleep(4)
        return indices(self, step)
    train_module.StepSampler.indices = held_indices
sys.exit(train_mapgr.main(sys.argv[1:]))
"""


def _args(cache: Path, out: Path) -> list[str]:
    return [
        *("--data", str(cache), "--val-data", str(cache), "--out", str(out)),
        *("--steps", str(STEPS), "--val-every", str(VAL_EVERY), "--batch-size", "2"),
        *("--lr", "3e-3", "--warmup-steps", "2", "--log-every", "1", "--threads", "1"),
        "--quiet",
    ]


def _start(args: list[str], hold_at: str = "none:0") -> subprocess.Popen[str]:
    env = {**os.environ, "PYTHONPATH": str(REPO_ROOT), "HOLD_AT": hold_at}
    return subprocess.Popen(
        [sys.executable, "-c", DRIVER, *args],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,  # its own process group, as a terminal's foreground job
    )


def _stop_on_marker(run: subprocess.Popen[str], marker: str, signum: int) -> tuple[str, str]:
    """Wait for `marker` on the run's stdout, send `signum` to its process group, and return
    what it printed (stdout, stderr)."""
    assert run.stdout is not None
    try:
        line = run.stdout.readline()  # the driver prints nothing else before its marker
        assert line.strip() == marker, (line, run.communicate(timeout=60))
        os.killpg(run.pid, signum)
        stdout, stderr = run.communicate(timeout=120)
    finally:
        if run.poll() is None:
            os.killpg(run.pid, signal.SIGKILL)
            run.wait()
    return line + stdout, stderr


def _finish(args: list[str]) -> str:
    run = _start([*args, "--resume"])
    stdout, stderr = run.communicate(timeout=300)
    assert run.returncode == 0, stderr[-3000:]
    return stdout


def _tiny_model(patch: pytest.MonkeyPatch) -> None:
    """In-process train_mapgr with the driver's tiny model."""
    make_config = train_mapgr.config_from_args
    patch.setattr(
        train_mapgr,
        "config_from_args",
        lambda args: replace(make_config(args), model=ModelConfig(**MAPGR_TINY_MODEL)),
    )


@pytest.fixture
def tiny_cli(monkeypatch: pytest.MonkeyPatch) -> None:
    _tiny_model(monkeypatch)


def _validated(out: Path) -> list[int]:
    return [entry["step"] for entry in json.loads((out / METRICS_NAME).read_text())["val"]]


def _predictions(out: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted((out / PREDICTIONS_DIR).iterdir())}


def _checkpoint(out: Path) -> dict[str, Any]:
    return torch.load(out / CHECKPOINT_NAME, weights_only=True)


def _same_weights(left: Path, right: Path) -> bool:
    a, b = _checkpoint(left)["model"], _checkpoint(right)["model"]
    return a.keys() == b.keys() and all(torch.equal(a[key], b[key]) for key in a)


@pytest.fixture(scope="module")
def straight(mapgr_cache: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The same run, uninterrupted (in-process)."""
    out = tmp_path_factory.mktemp("straight") / "run"
    with pytest.MonkeyPatch.context() as patch:
        _tiny_model(patch)
        assert train_mapgr.main(_args(mapgr_cache, out)) == 0
    return out


def test_sigkill_while_validating_then_resume_validates_every_step(
    mapgr_cache: Path, tmp_path: Path, straight: Path
) -> None:
    out = tmp_path / "run"
    args = _args(mapgr_cache, out)
    # Killed while validating step 6, resumed, killed again while validating step 9.
    for step in (6, 9):
        run = _start([*args, "--resume"] if step == 9 else args, f"validate:{step}")
        _stop_on_marker(run, f"HOLD validating {step}", signal.SIGKILL)
        assert run.returncode == -signal.SIGKILL
        assert _checkpoint(out)["step"] == step
        assert step not in _validated(out)
    _finish(args)
    assert _validated(out) == VALIDATION_STEPS
    expected = [f"step_{step:07d}.parquet" for step in VALIDATION_STEPS]
    assert sorted(_predictions(out)) == expected
    # Validated late on the step's own checkpoint: the same predictions and scores.
    assert _predictions(out) == _predictions(straight)
    metrics = [json.loads((d / METRICS_NAME).read_text()) for d in (out, straight)]
    scores = [[(e["step"], e["mAP_1"], e["mAP_2"]) for e in m["val"]] for m in metrics]
    assert scores[0] == scores[1]
    assert _same_weights(out, straight)


@pytest.mark.parametrize("where", ["step", "validate"])
def test_ctrl_c_prints_one_line_exits_130_and_resume_completes(
    mapgr_cache: Path, tmp_path: Path, straight: Path, where: str
) -> None:
    out = tmp_path / "run"
    args = _args(mapgr_cache, out)
    # Inside step 4 (index 4: steps 4 and 5 of 12 are done when it runs), or in step 6's
    # validation.
    at = 4 if where == "step" else 6
    run = _start(args, f"{where}:{at}")
    marker = f"HOLD step {at}" if where == "step" else f"HOLD validating {at}"
    _, stderr = _stop_on_marker(run, marker, signal.SIGINT)
    assert run.returncode == 130, stderr[-3000:]
    assert "Traceback" not in stderr and "KeyboardInterrupt" not in stderr, stderr[-3000:]
    (line,) = [text for text in stderr.splitlines() if "interrupted" in text]
    assert stderr.strip().endswith(line)
    found = re.fullmatch(
        rf"train_mapgr: interrupted at step (\d+) of {STEPS}(?: while validating step \d+)?; "
        rf"checkpoint {re.escape(str(out / CHECKPOINT_NAME))} holds step (\d+); "
        r"rerun with --resume to continue(?: \(it validates step \d+ first\))?",
        line,
    )
    assert found, line
    step, saved = int(found[1]), int(found[2])
    # A signal inside step 4 lets that step finish: the checkpoint holds whole steps.
    assert step == saved and step >= (at + 1 if where == "step" else at)
    assert (f"while validating step {at}" in line) == (where == "validate")
    checkpoint = _checkpoint(out)
    assert checkpoint["step"] == step
    logged = json.loads((out / METRICS_NAME).read_text())["train"]
    assert [entry["step"] for entry in logged] == list(range(step))
    _finish(args)
    assert _validated(out) == VALIDATION_STEPS
    assert _predictions(out) == _predictions(straight)
    assert _same_weights(out, straight)


def test_resume_of_a_complete_run_says_so_and_exits_0(
    mapgr_cache: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], tiny_cli: None
) -> None:
    out = tmp_path / "run"
    args = ["--data", str(mapgr_cache), "--val-data", str(mapgr_cache), "--out", str(out)]
    args += ["--steps", "4", "--val-every", "2", "--batch-size", "2", "--threads", "1", "--quiet"]
    assert train_mapgr.main(args) == 0
    before = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    final_loss = json.loads((out / METRICS_NAME).read_text())["train"][-1]["loss"]
    capsys.readouterr()
    assert train_mapgr.main([*args, "--resume"]) == 0
    text = capsys.readouterr().out
    assert "nan" not in text.lower()
    assert f"the run in {out} is already complete (4 of 4 steps done, loss {final_loss:.4f}" in (
        text
    )
    assert text.rstrip().endswith("; nothing to do")
    assert {p: p.read_bytes() for p in out.rglob("*") if p.is_file()} == before


def test_resume_at_a_missed_final_validation_reports_it(
    mapgr_cache: Path,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
    tiny_cli: None,
) -> None:
    out = tmp_path / "run"
    args = ["--data", str(mapgr_cache), "--val-data", str(mapgr_cache), "--out", str(out)]
    args += ["--steps", "2", "--batch-size", "2", "--threads", "1", "--quiet"]

    def full_disk(*args: object, **kwargs: object) -> None:
        raise OSError(28, "No space left on device")

    save = train_module.save_predictions
    monkeypatch.setattr(train_module, "save_predictions", full_disk)
    assert train_mapgr.main(args) == 1
    monkeypatch.setattr(train_module, "save_predictions", save)
    capsys.readouterr()
    assert train_mapgr.main([*args, "--resume"]) == 0
    text = capsys.readouterr().out
    assert "already complete (2 of 2 steps done" in text and "nan" not in text.lower()
    assert text.rstrip().endswith("; validated step 2, which it had missed")
    assert _validated(out) == [2]
