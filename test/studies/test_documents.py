"""The registry of generated documents (``./dev docs``): every document it names exists with
its markers, writing replaces only the generated part, and bad names are refused."""

import shutil
from pathlib import Path

import pytest

from viscobeam_ros.studies import documents
from viscobeam_ros.studies.documents import DOCUMENTS, Document, DocumentError, find

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize("doc", DOCUMENTS, ids=lambda d: d.name)
def test_every_document_exists_with_its_markers(doc):
    text = (ROOT / doc.path).read_text(encoding="utf-8")
    if doc.markers is not None:
        begin, end = doc.markers
        assert text.count(begin) == 1 and text.count(end) == 1, doc.name
        assert text.index(begin) < text.index(end)


def test_names_are_unique():
    assert len({d.name for d in DOCUMENTS}) == len(DOCUMENTS)


def test_write_replaces_only_the_part_between_the_markers(tmp_path):
    doc = find("pd-parameters")
    shutil.copytree(ROOT / "docs", tmp_path / "docs")
    before = (tmp_path / doc.path).read_text(encoding="utf-8")
    doc.write(tmp_path, "| new | table |\n")
    after = (tmp_path / doc.path).read_text(encoding="utf-8")
    begin, end = doc.markers
    assert after.split(begin)[0] == before.split(begin)[0]
    assert after.split(end)[1] == before.split(end)[1]
    assert after.split(begin)[1].split(end)[0] == "| new | table |\n"


def test_a_document_without_its_markers_is_refused(tmp_path):
    (tmp_path / "doc.md").write_text("no markers here\n", encoding="utf-8")
    doc = Document("x", "doc.md", lambda root: "", ("<!-- x -->\n", "<!-- /x -->\n"))
    with pytest.raises(DocumentError, match="no <!-- x --> ... <!-- /x --> markers"):
        doc.write(tmp_path, "text")
    assert (tmp_path / "doc.md").read_text(encoding="utf-8") == "no markers here\n"


def test_the_command_lists_and_refuses_unknown_names(capsys):
    assert documents.main(["--list"]) == 0
    out = capsys.readouterr().out
    assert all(d.name in out for d in DOCUMENTS) and "(slow)" in out
    with pytest.raises(SystemExit) as exit_:
        documents.main(["no-such-document"])
    assert exit_.value.code == 2
    assert "unknown document 'no-such-document'" in capsys.readouterr().err


def test_the_command_regenerates_a_cheap_document_in_place(tmp_path, monkeypatch, capsys):
    shutil.copytree(ROOT / "config", tmp_path / "config")
    (tmp_path / "docs").mkdir()
    (tmp_path / "config" / "default.yaml").write_text("stale\n", encoding="utf-8")
    monkeypatch.setattr(documents, "SOURCE_ROOT", tmp_path)
    assert documents.main(["default-config"]) == 0
    assert (tmp_path / "config" / "default.yaml").read_text(encoding="utf-8") == \
        (ROOT / "config" / "default.yaml").read_text(encoding="utf-8")
    assert "wrote config/default.yaml (default-config)" in capsys.readouterr().out
