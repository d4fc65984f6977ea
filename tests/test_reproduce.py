"""The reproduce recipe: every planned command is a real dipp command with real options."""

from __future__ import annotations

from pathlib import Path

import pytest
import typer

from dipp.cli import app
from dipp.reproduce import FUSION_ALPHAS, ReproducePreset, plan, reproduce


def _parse(argv: list[str]) -> None:
    """Parse argv with the dipp command's own parser (no command runs): unknown options raise.
    (typer carries its own click, so this goes by the commands' methods, not click's classes.)"""
    cmd = typer.main.get_command(app)
    while hasattr(cmd, "get_command"):  # a group: descend by the next word
        name, argv = argv[0], argv[1:]
        sub = cmd.get_command(cmd.context_class(cmd), name)
        assert sub is not None, f"no command {name!r}"
        cmd = sub
    cmd.make_context(cmd.name, list(argv))


def test_the_parse_check_catches_a_wrong_option():
    _parse(["eval", "--agent", "fbe", "--episodes", "x", "--out", "y"])
    with pytest.raises(Exception, match="No such option"):
        _parse(["eval", "--agent", "fbe", "--episodes", "x", "--out", "y", "--bogus", "1"])


@pytest.mark.parametrize("preset", ["cpu", "paper"])
def test_every_planned_dipp_command_parses(tmp_path, preset):
    steps = plan(tmp_path, preset, per_category=3)
    names = [n for n, _ in steps]
    assert names[:4] == ["scenes", "dataset", "train-stage1+2", "train-stage2-only"] and names[-1] == "report"
    assert {f"eval-dipp-fusion-a{a}" for a in FUSION_ALPHAS} <= set(names)
    for _, argv in steps:
        if argv[0] == "dipp":
            _parse(argv[1:])
    report = dict(steps)["report"]
    for n in ("dipp-hier", "fbe", "oracle-potential", "random-nodes", "frontier-nodes", "dipp-fusion-a0.5-stage2-only"):
        assert str(tmp_path / "eval" / n) in report


def test_paper_preset_trains_through_accelerate_and_cpu_does_not(tmp_path):
    train = dict(plan(tmp_path, "paper"))["train-stage1+2"]
    assert train[:4] == ["accelerate", "launch", "-m", "dipp.train"] and "bf16" in train
    assert dict(plan(tmp_path, "cpu"))["train-stage1+2"][:2] == ["dipp", "train"]
    with pytest.raises(ValueError, match="unknown preset"):
        ReproducePreset.named("tpu")


def test_a_training_is_resumed_once_its_run_folder_exists(tmp_path):
    steps = ("train-stage1+2", "train-stage2-only", "train-regress")
    assert not any("--resume" in dict(plan(tmp_path, "cpu"))[name] for name in steps)  # --resume refuses a new run
    (tmp_path / "run-stage1+2").mkdir()
    assert ["--resume" in dict(plan(tmp_path, "cpu"))[name] for name in steps] == [True, False, False]


def test_dry_run_prints_and_finished_steps_are_skipped(tmp_path, monkeypatch):
    lines: list[str] = []
    reproduce(tmp_path, dry_run=True, echo=lines.append)
    assert any("\ndipp train " in line for line in lines)
    ran: list[list[str]] = []

    class Done:
        returncode = 0

    monkeypatch.setattr("dipp.reproduce.subprocess.run", lambda argv: ran.append(argv) or Done())
    (tmp_path / ".done").mkdir()
    (tmp_path / ".done" / "scenes").touch()
    reproduce(tmp_path, echo=lines.append)
    assert ran and ran[0][:3] == ["dipp", "dataset", "build"]  # scenes was done: skipped
    assert any("scenes: done earlier, skipped" in line for line in lines)
    ran.clear()
    reproduce(tmp_path, echo=lines.append)  # everything done now: nothing runs
    assert not ran


def test_the_cpu_recipe_trains_the_layout_models_and_evaluates_their_exports(tmp_path):
    steps = dict(plan(tmp_path, "cpu"))
    assert "cpu-layout" in steps["train-stage1+2"] and "regress-layout-cpu" in steps["train-regress"]
    for name, run in (("stage1+2", "run-stage1+2"), ("stage2-only", "run-stage2-only"), ("regress", "run-regress")):
        export = steps[f"export-{name}"]
        assert export[:3] == ["dipp", "model", "layout-fields"] and str(tmp_path / run) in export
        assert export[export.index("--split") + 1] == "train" and export[export.index("--weight") + 1] == "auto"
    # every evaluation and the figures read the exports, never a raw run
    for name, argv in steps.items():
        if name.startswith(("eval-", "quality-")) and "--checkpoint" in argv:
            assert Path(argv[argv.index("--checkpoint") + 1]).name.startswith("model-"), name
    names = list(steps)
    assert names.index("export-stage1+2") > names.index("train-regress") > names.index("train-stage1+2")
    # the paper's recipe has no layout heads: nothing to export, its runs are evaluated as they are
    paper = dict(plan(tmp_path, "paper"))
    assert not any(n.startswith("export-") for n in paper)
    assert str(tmp_path / "run-stage1+2") in paper["eval-dipp-hier"]
