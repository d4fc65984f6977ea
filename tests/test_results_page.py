"""RESULTS.md and the result folders it stands on: every table the page shows under a ``dipp report``
command is what that command prints today, every path it cites exists, and every run folder kept
under docs/results is cited by some page."""

from __future__ import annotations

import json
import re
import shlex
from pathlib import Path

import pytest

from dipp.eval.report import build_report

ROOT = Path(__file__).resolve().parents[1]
PAGE = ROOT / "RESULTS.md"
RESULTS = ROOT / "docs" / "results"


def _commands(text: str) -> list[tuple[list[str], list[str]]]:
    """(the ``dipp report`` command's words, the table rows and list items that follow it in its section)."""
    parts = re.split(r"```bash\n(.*?)```", text, flags=re.S)
    out = []
    for i in range(1, len(parts), 2):
        command = parts[i].replace("\\\n", " ")
        if not command.strip().startswith("dipp report"):
            continue
        section = parts[i + 1].split("\n## ")[0]  # a command's tables end with its section
        rows = [line for line in section.splitlines() if line.startswith(("|", "- "))]  # tables, target lists
        out.append((shlex.split(command)[2:], rows))
    return out


def _report(words: list[str], tmp_path: Path) -> str:
    folders, quality = [], []
    it = iter(words)
    for w in it:
        if w == "--quality":
            quality.append(Path(next(it)))
        else:
            assert not w.startswith("-"), f"an option the test does not read: {w}"
            folders.append(Path(w))
    return build_report(folders, quality=quality, figure_dir=tmp_path, report_dir=tmp_path)


COMMANDS = _commands(PAGE.read_text())


def test_the_page_gives_a_command_for_its_tables():
    assert len(COMMANDS) >= 5 and all(rows for _, rows in COMMANDS)


@pytest.mark.parametrize("words,rows", COMMANDS, ids=[f"command{i}" for i in range(len(COMMANDS))])
def test_each_table_is_what_its_command_prints(words, rows, tmp_path, monkeypatch):
    monkeypatch.chdir(ROOT)  # the commands name the folders relative to the repository
    printed = set(_report(words, tmp_path).splitlines())
    assert [row for row in rows if row not in printed] == []


def test_the_room_references_on_the_page_are_the_files():
    d = json.loads((RESULTS / "room-prior-1222" / "ds50k-val.json").read_text())
    text = PAGE.read_text()
    for key in ("room_type_hit", "goal_room_hit", "unseen_chance", "room_type_auc", "chance"):
        assert f"{d[key]:.3f}" in text, key


def _pages() -> list[Path]:
    return [PAGE, ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]


def test_every_path_the_page_cites_exists():
    cited = set(re.findall(r"(docs/(?:results|figures|experiments)/[A-Za-z0-9_./-]*[A-Za-z0-9_])", PAGE.read_text()))
    assert cited and sorted(p for p in cited if not (ROOT / p).exists()) == []


def test_every_kept_run_folder_is_cited_by_a_page():
    """A run folder counts as cited when a page names it (``docs/results/G/R`` or ```G/R```) or names the
    folder it is in as a whole (``docs/results/G``, ``docs/results/G/``, ``docs/results/G/*``)."""
    text = "\n".join(p.read_text() for p in _pages())
    runs = sorted({p.parent.relative_to(RESULTS) for p in RESULTS.rglob("summary.json")})
    assert runs

    def cited(run: Path) -> bool:
        group = re.escape(f"docs/results/{run.parts[0]}")
        whole = re.search(group + r"(/\*|/\.\.\.|/?(?=[\]`)\s,;]))", text)
        return f"docs/results/{run}" in text or f"`{run}`" in text or whole is not None

    assert [str(r) for r in runs if not cited(r)] == []
