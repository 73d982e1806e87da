"""docs/results.md is `pdejepa reproduce`'s report, not a hand-written page: its rerun line is the
documented command, it has every section, its side-by-side table is the committed
paper_vs_ours.csv as `reproduce` renders it, and every figure it links is committed."""

import re
from pathlib import Path

from pdejepa.reproduce.cli import read_csv, side_by_side
from pdejepa.reproduce.sections import SECTIONS

DOCS = Path(__file__).resolve().parents[1] / "docs"
RESULTS = DOCS / "results.md"
COMMAND = ("pdejepa reproduce --checkpoint src/pdejepa/checkpoints/cpu --out docs/reproduce --data data/paper.h5 "
           "--report docs/results.md")


def test_results_doc_is_the_reproduce_report_of_the_documented_command():
    text = RESULTS.read_text()
    assert text.startswith("# pdejepa reproduce\n")
    assert f"- rerun: `{COMMAND}`" in text.splitlines()
    assert COMMAND in (DOCS / "reproduce.md").read_text()
    headings = re.findall(r"^## (\d+)\. ", text, flags=re.M)
    assert headings == [str(i) for i in range(1, len(SECTIONS) + 2)]  # every section, then side by side
    assert "## Runs" in text and "(quick)" not in text


def test_results_doc_side_by_side_is_the_committed_csv():
    rows = read_csv(DOCS / "reproduce" / "paper_vs_ours.csv")
    assert len(rows) > 60
    lines = side_by_side(rows).lines
    text = RESULTS.read_text()
    start = text.index(lines[0])
    assert text[start:].startswith("\n".join(lines))


def test_every_figure_the_results_doc_links_is_committed():
    links = re.findall(r"!\[[^]]*\]\(([^)]+)\)", RESULTS.read_text())
    assert len(links) >= 8
    for link in links:
        assert (RESULTS.parent / link).is_file(), link
