"""src.doc_tables: every report table pasted into README.md and docs/results.md is rebuilt
exactly from the committed records (the "delete outputs/, rerun the report commands"
promise), and a tampered, unmarked or orphaned table is caught."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from src import doc_tables

ROOT = Path(__file__).resolve().parent.parent


@pytest.mark.parametrize("name", doc_tables.DEFAULT_FILES)
def test_every_pasted_table_equals_its_records(name):
    path = ROOT / name
    tables, problems = doc_tables.find_tables(path.read_text().splitlines(), name)
    assert problems == []
    assert len(tables) >= 4  # the docs do paste tables: the check is not vacuous
    assert doc_tables.check_file(path) == []


@pytest.fixture
def campaign(tmp_path) -> Path:
    """A copy of a committed campaign (Table 5's 10 records) outside the repository."""
    folder = tmp_path / "results" / "training_time"
    folder.mkdir(parents=True)
    shutil.copy(ROOT / "results" / "training_time" / "runs.jsonl", folder)
    return folder


def _doc(tmp_path: Path, body: list[str]) -> Path:
    path = tmp_path / "doc.md"
    path.write_text("\n".join(["# Results", "", *body, "", "The end."]) + "\n")
    return path


def test_a_changed_cell_is_reported_at_its_line_and_write_repairs_it(tmp_path, campaign):
    command = f"python -m src.report {campaign}"
    table = doc_tables.rebuild([str(campaign)])
    assert len(table) == 2 + 10 and table[0].startswith(doc_tables.REPORT_HEADER)
    tampered = list(table)
    tampered[5] = tampered[5].replace("(n=1)", "(n=2)", 1)
    assert tampered[5] != table[5]
    doc = _doc(tmp_path, [f"<!-- table: {command} -->", "", *tampered])
    messages = doc_tables.check_file(doc, root=tmp_path)
    assert len(messages) == 1
    # "# Results", "", marker, "" then the table: its row 5 is the file's line 5 + 5
    assert messages[0].startswith(f"{doc}:10: the table of {command}")
    assert "(n=2)" in messages[0] and table[5] in messages[0]
    assert doc_tables.check_file(doc, write=True, root=tmp_path) == []
    assert doc_tables.check_file(doc, root=tmp_path) == []
    lines = doc.read_text().splitlines()
    assert lines[4:16] == table and lines[-1] == "The end."


def test_a_relative_folder_is_read_under_the_root(tmp_path, campaign):
    doc = _doc(tmp_path, ["<!-- table: python -m src.report results/training_time -->",
                          *doc_tables.rebuild([str(campaign)])])
    assert doc_tables.check_file(doc, root=tmp_path) == []
    missing = _doc(tmp_path, ["<!-- table: python -m src.report results/nothing -->",
                              *doc_tables.rebuild([str(campaign)])])
    (message,) = doc_tables.check_file(missing, root=tmp_path)
    assert "results/nothing is not a folder" in message


def test_a_filter_that_keeps_nothing_names_the_marker(tmp_path, campaign):
    doc = _doc(tmp_path, [f"<!-- table: python -m src.report {campaign} --where dataset=nope -->",
                          *doc_tables.rebuild([str(campaign)])])
    (message,) = doc_tables.check_file(doc, root=tmp_path)
    assert message.startswith(f"{doc}:3: error: none of the 10 runs")


def test_unmarked_orphaned_and_foreign_markers_are_errors(tmp_path, campaign):
    table = doc_tables.rebuild([str(campaign)])
    doc = _doc(tmp_path, [*table, "", "<!-- table: python -m src.report results/x -->",
                          "", "text, not a table", "<!-- table: make report -->", "| a |"])
    messages = doc_tables.check_file(doc, root=tmp_path)
    assert len(messages) == 3
    assert any(m.startswith(f"{doc}:3: a report table without") for m in messages)
    assert any(m.startswith(f"{doc}:16: no table follows the marker") for m in messages)
    assert any(m.startswith(f"{doc}:19: the marker's command is not") for m in messages)


def test_the_command_line_exits_1_on_a_difference(tmp_path, campaign, capsys):
    table = doc_tables.rebuild([str(campaign)])
    doc = _doc(tmp_path, [f"<!-- table: python -m src.report {campaign} -->",
                          *table[:-1]])  # a row lost
    with pytest.raises(SystemExit) as err:
        doc_tables.main([str(doc)])
    assert err.value.code == 1
    assert "(11 pasted lines, 12 rebuilt)" in capsys.readouterr().out
    doc_tables.main([str(doc), "--write"])
    doc_tables.main([str(doc)])
    assert "1 tables in 1 files match their records" in capsys.readouterr().out


def test_write_leaves_a_matching_file_untouched(tmp_path, campaign):
    """--write rewrites only a file with a differing table: a matching file keeps its bytes
    (here without the final newline that a rewrite adds) and its modification time."""
    doc = tmp_path / "doc.md"
    body = "\n".join([f"<!-- table: python -m src.report {campaign} -->",
                      *doc_tables.rebuild([str(campaign)]), "no final newline"])
    doc.write_text(body)
    before = doc.stat().st_mtime_ns
    assert doc_tables.check_file(doc, write=True, root=tmp_path) == []
    assert doc.read_text() == body and doc.stat().st_mtime_ns == before
    doc.write_text(body.replace("(n=1)", "(n=3)", 1))
    assert doc_tables.check_file(doc, write=True, root=tmp_path) == []
    assert doc.read_text() == body + "\n"  # rewritten: the table repaired, a final newline
