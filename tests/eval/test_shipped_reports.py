"""Every report under docs/results regenerates from its result folders through ``dipp report``
(the same tables, claims and numbers; only the date differs)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from dipp.eval.report import build_report

ROOT = Path(__file__).resolve().parents[2]
REPORTS = sorted((ROOT / "docs" / "results").glob("REPORT*.md"))


def _inputs(text: str) -> tuple[list[Path], Path | None, list[Path]]:
    folders = re.findall(r"^\| `(docs/results/[^`]+)` \|", text, re.M)
    sampling = re.search(r"From `(docs/results/[^`]+\.json)`", text)
    quality = re.findall(r"quality file `(docs/results/[^`]+\.json)`", text)
    return ([ROOT / f for f in folders], ROOT / sampling.group(1) if sampling else None, [ROOT / q for q in quality])


def _undated(text: str) -> str:
    return re.sub(r"^Date: \d{4}-\d{2}-\d{2}\.", "Date: -.", text, flags=re.M)


@pytest.mark.parametrize("report", REPORTS, ids=[p.name for p in REPORTS])
def test_the_report_regenerates_from_its_folders(report, tmp_path, monkeypatch):
    text = report.read_text()
    folders, sampling, quality = _inputs(text)
    assert folders, f"{report}: no result folders listed"
    monkeypatch.chdir(ROOT)  # the report names folders as given, relative to the repository
    again = build_report([f.relative_to(ROOT) for f in folders],
                         sampling=None if sampling is None else sampling.relative_to(ROOT),
                         figure_dir=tmp_path, report_dir=tmp_path, quality=[q.relative_to(ROOT) for q in quality])
    assert _undated(again).strip() == _undated(text).strip()
