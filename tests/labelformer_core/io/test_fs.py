"""The all-or-nothing folder write."""

import pytest

from labelformer_core.io.fs import committed_dir


def test_a_folder_appears_whole_or_not_at_all(tmp_path):
    (tmp_path / "log").mkdir()
    (tmp_path / "log" / "old.txt").write_text("old")
    with committed_dir(str(tmp_path), "log") as tmp:
        assert tmp.startswith(".log.tmp-")
        (tmp_path / tmp).mkdir()
        (tmp_path / tmp / "new.txt").write_text("new")
        assert (tmp_path / "log" / "old.txt").exists()  # readers still see the old folder
    assert [p.name for p in (tmp_path / "log").iterdir()] == ["new.txt"]  # replaced, not merged
    with pytest.raises(RuntimeError, match="disk full"):
        with committed_dir(str(tmp_path), "log") as tmp:
            (tmp_path / tmp).mkdir()
            raise RuntimeError("disk full")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["log"]  # no temporary left
    assert (tmp_path / "log" / "new.txt").read_text() == "new"
