import os

import pytest

from anaglyph_caustics._atomic import atomic_file, atomic_folder, final_name
from anaglyph_caustics.errors import InputError


class Boom(RuntimeError):
    pass


def _siblings(path):
    return sorted(p.name for p in path.parent.iterdir())


def test_success_renames_into_place(tmp_path):
    out = tmp_path / "lens"
    with atomic_folder(out) as tmp:
        assert tmp.parent == out.parent and tmp != out
        assert not out.exists()  # nothing visible until the end
        (tmp / "a.txt").write_text("hello")
    assert (out / "a.txt").read_text() == "hello"
    assert _siblings(out) == ["lens"]  # no temporary left


def test_failure_leaves_nothing(tmp_path):
    out = tmp_path / "lens"
    with pytest.raises(Boom):
        with atomic_folder(out) as tmp:
            (tmp / "half.txt").write_text("half")
            raise Boom()
    assert not out.exists()
    assert list(tmp_path.iterdir()) == []


def test_failure_removes_created_parents(tmp_path):
    out = tmp_path / "x" / "y" / "lens"
    with pytest.raises(Boom):
        with atomic_folder(out):
            raise Boom()
    assert list(tmp_path.iterdir()) == []


def test_existing_folder_refused_without_overwrite(tmp_path):
    out = tmp_path / "lens"
    out.mkdir()
    (out / "old.txt").write_text("old")
    with pytest.raises(InputError, match="--force"):
        with atomic_folder(out):
            pass
    assert (out / "old.txt").read_text() == "old"


def test_failure_keeps_old_folder_with_overwrite(tmp_path):
    out = tmp_path / "lens"
    out.mkdir()
    (out / "old.txt").write_text("old")
    with pytest.raises(Boom):
        with atomic_folder(out, overwrite=True) as tmp:
            (tmp / "new.txt").write_text("new")
            # the old folder stays complete while the new one is being written
            assert (out / "old.txt").read_text() == "old"
            raise Boom()
    assert sorted(os.listdir(out)) == ["old.txt"]
    assert _siblings(out) == ["lens"]


def test_overwrite_replaces_at_the_end(tmp_path):
    out = tmp_path / "lens"
    out.mkdir()
    (out / "old.txt").write_text("old")
    with atomic_folder(out, overwrite=True) as tmp:
        (tmp / "new.txt").write_text("new")
    assert sorted(os.listdir(out)) == ["new.txt"]
    assert _siblings(out) == ["lens"]


def test_file_in_the_way_is_refused(tmp_path):
    out = tmp_path / "lens"
    out.write_text("not a folder")
    with pytest.raises(InputError, match="is a file"):
        with atomic_folder(out, overwrite=True):
            pass


def test_atomic_file(tmp_path):
    f = tmp_path / "r.html"
    f.write_text("old")
    with pytest.raises(Boom):
        with atomic_file(f) as tmp:
            tmp.write_text("half")
            raise Boom()
    assert f.read_text() == "old"
    assert _siblings(f) == ["r.html"]
    with atomic_file(f) as tmp:
        tmp.write_text("new")
    assert f.read_text() == "new"
    assert _siblings(f) == ["r.html"]


def test_permissions_are_the_usual_ones(tmp_path):
    mask = os.umask(0o022)
    try:
        with atomic_folder(tmp_path / "lens") as tmp:
            pass
        assert (tmp_path / "lens").stat().st_mode & 0o777 == 0o755
        with atomic_file(tmp_path / "f.txt") as tmp:
            tmp.write_text("x")
        assert (tmp_path / "f.txt").stat().st_mode & 0o777 == 0o644
    finally:
        os.umask(mask)


def test_final_name_inside_the_block(tmp_path):
    with atomic_folder(tmp_path / "my.lens") as tmp:
        assert tmp.name != "my.lens" and final_name(tmp) == "my.lens"
    assert final_name(tmp_path / "my.lens") == "my.lens"
