import os

import pytest

from anaglyph_caustics import _atomic
from anaglyph_caustics._atomic import atomic_file, atomic_folder, final_name, written_by_this_tool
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


def _ours(folder):
    """A folder with this tool's marker, so that overwrite may replace it."""
    folder.mkdir()
    (folder / "run.json").write_text('{"package": "anaglyph-caustics"}')
    (folder / "old.txt").write_text("old")


def test_failure_keeps_old_folder_with_overwrite(tmp_path):
    out = tmp_path / "lens"
    _ours(out)
    with pytest.raises(Boom):
        with atomic_folder(out, overwrite=True) as tmp:
            (tmp / "new.txt").write_text("new")
            # the old folder stays complete while the new one is being written
            assert (out / "old.txt").read_text() == "old"
            raise Boom()
    assert sorted(os.listdir(out)) == ["old.txt", "run.json"]
    assert _siblings(out) == ["lens"]


def test_overwrite_replaces_at_the_end(tmp_path):
    out = tmp_path / "lens"
    _ours(out)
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


# ---------------------------------------------------------------- what may be replaced


@pytest.fixture(params=["renameat2", "fallback"])
def rename_mode(request, monkeypatch):
    """Run a test with Linux's renameat2 and with the fallback used where it is missing."""
    if request.param == "fallback":
        monkeypatch.setattr(_atomic, "_RENAMEAT2", None)
    elif _atomic._RENAMEAT2 is None:
        pytest.skip("this C library has no renameat2; the fallback case covers this system")
    return request.param


def test_marker_recognises_this_tools_folders(tmp_path):
    assert not written_by_this_tool(tmp_path / "absent")
    plain = tmp_path / "plain"
    plain.mkdir()
    (plain / "run.json").write_text('{"package": "someone-else"}')
    assert not written_by_this_tool(plain)
    (plain / "lens.json").write_text('{"format": {"name": "another lens"}}')
    assert not written_by_this_tool(plain)
    lens = tmp_path / "lens"
    lens.mkdir()
    (lens / "lens.json").write_text('{\n "format": {\n  "name": "anaglyph-caustics lens"}}')
    assert written_by_this_tool(lens)
    sweep = tmp_path / "sweep"
    sweep.mkdir()
    (sweep / "sweep.json").write_text('{"package": {"name": "anaglyph-caustics"}}')
    assert written_by_this_tool(sweep)


def test_overwrite_refuses_a_folder_this_tool_did_not_write(tmp_path):
    out = tmp_path / "photos"
    out.mkdir()
    (out / "holiday.jpg").write_text("precious")
    with pytest.raises(InputError, match="not written by anaglyph-caustics"):
        with atomic_folder(out, overwrite=True):
            pass
    assert (out / "holiday.jpg").read_text() == "precious"
    assert _siblings(out) == ["photos"]


def test_working_directory_and_its_ancestors_are_never_replaced(tmp_path, monkeypatch):
    work = tmp_path / "a" / "work"
    _ours(tmp_path / "a")
    work.mkdir()
    (work / "run.json").write_text('{"package": "anaglyph-caustics"}')
    monkeypatch.chdir(work)
    for target in (".", work, tmp_path / "a", "sub/..", ""):
        with pytest.raises(InputError):
            with atomic_folder(target, overwrite=True):
                pass
    assert (work / "run.json").is_file() and (tmp_path / "a" / "old.txt").is_file()


def test_a_folder_holding_an_input_is_never_replaced(tmp_path):
    out = tmp_path / "lens"
    _ours(out)
    with pytest.raises(InputError, match="holds the input"):
        with atomic_folder(out, overwrite=True, inputs=[out / "old.txt"]):
            pass
    with pytest.raises(InputError, match="holds the input"):
        with atomic_folder(out, overwrite=True, inputs=[out]):
            pass
    assert (out / "old.txt").read_text() == "old"


def test_folder_that_appears_during_the_run_is_kept(tmp_path, rename_mode):
    out = tmp_path / "lens"
    with pytest.raises(InputError, match="appeared while this run was working"):
        with atomic_folder(out) as tmp:
            (tmp / "mine.txt").write_text("mine")
            out.mkdir()  # another run got there first
            (out / "theirs.txt").write_text("theirs")
    assert sorted(os.listdir(out)) == ["theirs.txt"]
    assert _siblings(out) == ["lens"]


def test_empty_folder_that_appears_during_the_run_is_kept(tmp_path, rename_mode):
    out = tmp_path / "lens"
    with pytest.raises(InputError, match="appeared"):
        with atomic_folder(out) as tmp:
            (tmp / "mine.txt").write_text("mine")
            out.mkdir()
    assert os.listdir(out) == []
    assert _siblings(out) == ["lens"]


def test_file_added_to_the_old_folder_during_the_run_is_kept(tmp_path, rename_mode):
    out = tmp_path / "lens"
    _ours(out)
    with pytest.raises(InputError, match="changed while this run was working"):
        with atomic_folder(out, overwrite=True) as tmp:
            (tmp / "new.txt").write_text("new")
            (out / "notes.txt").write_text("written meanwhile")
    assert (out / "notes.txt").read_text() == "written meanwhile"
    assert (out / "old.txt").read_text() == "old"
    assert _siblings(out) == ["lens"]


def test_overwrite_works_with_either_rename(tmp_path, rename_mode):
    out = tmp_path / "lens"
    _ours(out)
    with atomic_folder(out, overwrite=True) as tmp:
        (tmp / "new.txt").write_text("new")
    assert os.listdir(out) == ["new.txt"]
    assert _siblings(out) == ["lens"]


def test_replacing_a_symlink_leaves_no_hidden_link(tmp_path, rename_mode):
    target = tmp_path / "real"
    _ours(target)
    link = tmp_path / "lens"
    link.symlink_to(target)
    with atomic_folder(link, overwrite=True) as tmp:
        (tmp / "new.txt").write_text("new")
    assert not link.is_symlink() and os.listdir(link) == ["new.txt"]
    assert (target / "old.txt").read_text() == "old"  # the link's target is not touched
    assert sorted(p.name for p in tmp_path.iterdir()) == ["lens", "real"]


def test_stale_temporary_folder_of_a_dead_run_is_removed(tmp_path):
    import json
    import socket
    import subprocess
    import sys

    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True, check=True)
    pid = int(dead.stdout)
    stale = tmp_path / f".lens.tmp-{pid}-abcd"
    stale.mkdir()
    (stale / "half.txt").write_text("half")
    owner = {"package": "anaglyph-caustics", "host": socket.gethostname(), "pid": pid}
    (tmp_path / f".lens.tmp-{pid}-abcd.owner").write_text(json.dumps(owner))
    os.utime(stale, (0, 0))
    # a look-alike of someone else (no owner file) and one of a live process stay
    other = tmp_path / ".notes.tmp-1-x"
    other.mkdir()
    os.utime(other, (0, 0))
    live = tmp_path / f".lens.tmp-{os.getppid()}-efgh"
    live.mkdir()
    (tmp_path / f".lens.tmp-{os.getppid()}-efgh.owner").write_text(
        json.dumps({**owner, "pid": os.getppid()}))
    os.utime(live, (0, 0))
    with atomic_folder(tmp_path / "lens"):
        pass
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        ["lens", other.name, live.name, live.name + ".owner"])


def test_parent_that_is_a_file_is_an_input_error(tmp_path):
    (tmp_path / "file").write_text("x")
    with pytest.raises(InputError, match="cannot create"):
        with atomic_folder(tmp_path / "file" / "lens"):
            pass
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"]


def test_older_simulation_and_sweep_folders_inside_a_lens_count_as_this_tools(tmp_path):
    lens = tmp_path / "lens"
    _ours(lens)
    (lens / "simulation").mkdir()
    (lens / "simulation" / "metrics.json").write_text('{"photons": {"emitted": 5}}')
    (lens / "sweep").mkdir()
    (lens / "sweep" / "sweep.json").write_text('{"runs": []}')
    assert written_by_this_tool(lens / "simulation") and written_by_this_tool(lens / "sweep")
    loose = tmp_path / "simulation"
    loose.mkdir()
    (loose / "metrics.json").write_text('{"photons": {"emitted": 5}}')
    assert not written_by_this_tool(loose)  # not inside a lens folder of this tool


def test_an_error_beside_the_files_is_raised_once_they_have_stopped():
    """``api._beside_thread`` (the demo's fabrication files beside its simulation): an
    error in this thread is raised only once the worker has stopped, so that nothing
    writes into the temporary folder that ``atomic_folder`` then removes."""
    import threading
    import time

    from anaglyph_caustics import api

    started, finished = threading.Event(), threading.Event()

    def work():
        started.set()
        time.sleep(0.2)
        finished.set()
        return "files"

    def beside():
        started.wait(5)
        raise Boom("beside")

    with pytest.raises(Boom, match="beside"):
        api._beside_thread(work, beside)
    assert started.is_set() and finished.is_set()

    def broken():
        raise InputError("files")

    ran = []
    with pytest.raises(InputError, match="files"):
        api._beside_thread(broken, lambda: ran.append(1))
    assert ran == [1]  # this thread's work ran to its end
    assert api._beside_thread(lambda: 42, lambda: None) == 42
