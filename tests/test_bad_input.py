"""Bad input against the real command line: exit 2, one line, nothing outside -o touched.

Every case runs ``python -m anaglyph_caustics.cli`` in a subprocess in a temporary
working folder that also holds a sentinel tree (input images, a folder of someone else's
files, a lens folder). Each case asserts the exit code, that stderr is exactly one line
naming the problem, and that the checksums of everything outside the output folder are
unchanged. Races (two runs into one new folder, a file written into the output folder
during a run) and signals are made deterministic by stopping the run with SIGSTOP once its
temporary folder exists, acting, and letting it go on with SIGCONT.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import resource
import shlex
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import anaglyph_caustics

PROG = "anaglyph-caustics"
SRC = str(Path(anaglyph_caustics.__file__).resolve().parent.parent)
#: Generous guard for one command: these runs take seconds; a hang must not block CI.
TIMEOUT_S = 600


def _env():
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (SRC, env.get("PYTHONPATH")) if p)
    env.pop("COLUMNS", None)
    return env


def cli(args, cwd, **kw):
    """Run the command line; returns the CompletedProcess (text mode)."""
    return subprocess.run([sys.executable, "-m", "anaglyph_caustics.cli", *map(str, args)],
                          cwd=cwd, env=_env(), capture_output=True, text=True,
                          timeout=TIMEOUT_S, **kw)


def start(args, cwd):
    """Start the command line in the background (stdout/stderr captured)."""
    return subprocess.Popen([sys.executable, "-m", "anaglyph_caustics.cli", *map(str, args)],
                            cwd=cwd, env=_env(), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def one_line(res, code, pattern):
    """Assert the exit code and a single stderr line matching ``pattern`` (regex)."""
    err = res.stderr if isinstance(res.stderr, str) else res.stderr.decode()
    assert res.returncode == code, (res.returncode, err)
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1, err
    assert re.search(pattern, lines[0]), lines[0]
    assert "Traceback" not in err and "internal error" not in err
    return lines[0]


def digest(root: Path, skip=()) -> dict:
    """Relative path → sha256 (or "dir"/"link") of everything under ``root``.

    ``skip``: relative paths (the output folder) left out, with what is under them.
    """
    skip = {Path(s).as_posix() for s in skip}
    out = {}
    for dirpath, dirs, files in os.walk(root):
        here = Path(dirpath)
        for name in dirs + files:
            p = here / name
            rel = p.relative_to(root).as_posix()
            if rel in skip or any(rel.startswith(s + "/") for s in skip):
                continue
            if p.is_symlink():
                out[rel] = "link:" + os.readlink(p)
            elif p.is_dir():
                out[rel] = "dir"
            else:
                out[rel] = hashlib.sha256(p.read_bytes()).hexdigest()
    return out


def _write_png(path, a):
    import imageio.v3 as iio

    iio.imwrite(path, (np.clip(a, 0, 1) * 255).astype(np.uint8))


@pytest.fixture(scope="module")
def lens_template(tmp_path_factory):
    """One small designed lens folder (copied into each case that needs one)."""
    d = tmp_path_factory.mktemp("template")
    res = cli(["design", "--example", "circle", "--width", "8", "-o", d / "lens",
               "--formats", "svg", "-q"], cwd=d)
    assert res.returncode == 0, res.stderr
    return d / "lens"


@pytest.fixture
def work(tmp_path, lens_template):
    """A working folder with input images, someone else's folder and a lens folder."""
    rng = np.random.default_rng(0)
    _write_png(tmp_path / "intensity.png", 0.2 + 0.8 * rng.random((6, 8)))
    _write_png(tmp_path / "disparity.png", rng.random((6, 8)))
    other = tmp_path / "photos"
    (other / "2024").mkdir(parents=True)
    (other / "2024" / "beach.txt").write_text("someone's holiday")
    (other / "notes.md").write_text("# notes\n")
    shutil.copytree(lens_template, tmp_path / "lens")
    return tmp_path


def unchanged_outside(work, out, before):
    assert digest(work, skip=[out] if out else ()) == before


INPUTS = ["intensity.png", "disparity.png"]


# ------------------------------------------------------------------------ data loss


def test_force_never_replaces_the_working_directory(work):
    before = digest(work)
    res = cli(["design", *INPUTS, "-o", ".", "--force", "--formats", "svg"], cwd=work)
    one_line(res, 2, "working directory")
    assert digest(work) == before


@pytest.mark.parametrize("out", ["", "sub/..", "lens/.."])
def test_empty_or_dot_dot_output_is_refused(work, out):
    before = digest(work)
    res = cli(["design", *INPUTS, "-o", out, "--force"], cwd=work)
    one_line(res, 2, r"-o is empty|working directory")
    assert digest(work) == before


def test_force_never_replaces_a_folder_this_tool_did_not_write(work):
    before = digest(work)
    res = cli(["design", *INPUTS, "-o", "photos", "--force"], cwd=work)
    one_line(res, 2, "not written by anaglyph-caustics")
    assert digest(work) == before


def test_sweep_into_its_own_lens_folder_keeps_the_lens(work):
    before = digest(work)
    res = cli(["sweep", "lens", "-o", "lens", "--force"], cwd=work)
    one_line(res, 2, "holds the input")
    assert digest(work) == before


def test_force_never_replaces_a_folder_holding_an_input(work):
    for name in INPUTS:
        shutil.copy(work / name, work / "lens" / name)
    before = digest(work)
    res = cli(["design", "lens/intensity.png", "lens/disparity.png", "-o", "lens", "--force"],
              cwd=work)
    one_line(res, 2, "holds the input")
    assert digest(work) == before


def test_force_replaces_a_lens_folder_of_this_tool(work):
    before = digest(work, skip=["lens"])
    res = cli(["design", *INPUTS, "-o", "lens", "--force", "--formats", "none", "-q"], cwd=work)
    assert res.returncode == 0 and res.stderr == "", res.stderr
    run = json.loads((work / "lens" / "run.json").read_text())
    assert run["source"]["intensity_file"].endswith("intensity.png")
    unchanged_outside(work, "lens", before)
    assert not [p for p in work.iterdir() if p.name.startswith(".")]


def test_folders_this_tool_wrote_are_replaced_again(work):
    # the rules above must not block the ordinary reruns: simulate replaces simulation/,
    # sweep --force replaces its sweep/ folder, report rewrites report.html
    before = digest(work, skip=["lens"])
    for args in (["simulate", "lens", "--photons", "2000", "-q"],
                 ["simulate", "lens", "--photons", "3000", "-q"],
                 ["sweep", "lens", "--intensities", "1", "--error-balances", "0.9", "-q"],
                 ["sweep", "lens", "--intensities", "1", "--error-balances", "0.8", "-q",
                  "--force"],
                 ["report", "lens", "-q"], ["report", "lens", "-q"]):
        res = cli(args, cwd=work)
        assert res.returncode == 0, (args, res.stderr)
    metrics = json.loads((work / "lens" / "simulation" / "metrics.json").read_text())
    assert metrics["photons"]["emitted"] == 3000
    sweep = json.loads((work / "lens" / "sweep" / "sweep.json").read_text())
    assert sweep["error_balances_omega_l"] == [0.8]
    assert not [p for p in (work / "lens").rglob(".*")]
    unchanged_outside(work, "lens", before)


def _wait_for_temporary(folder: Path, prefix: str, proc) -> Path:
    """Poll until the run's temporary folder exists (it lasts the whole run)."""
    while proc.poll() is None:
        found = [p for p in folder.glob(f".{prefix}.tmp-*") if p.is_dir()]
        if found:
            return found[0]
        time.sleep(0.01)
    raise AssertionError(f"the run ended before its temporary folder appeared: "
                         f"{proc.communicate()}")


def test_two_runs_into_one_new_folder_one_loses_with_exit_2(work):
    before = digest(work)
    args = ["design", *INPUTS, "-o", "out/cc", "--formats", "none", "-q"]
    slow = start(args, work)
    try:
        _wait_for_temporary(work / "out", "cc", slow)
        slow.send_signal(signal.SIGSTOP)  # the slow run has checked: no out/cc yet
        fast = cli(args, cwd=work)  # the second run finishes first
        assert fast.returncode == 0, fast.stderr
        first = digest(work / "out" / "cc")
    finally:
        slow.send_signal(signal.SIGCONT)
    out, err = slow.communicate(timeout=TIMEOUT_S)
    one_line(subprocess.CompletedProcess(args, slow.returncode, out, err), 2,
             "appeared while this run was working")
    assert digest(work / "out" / "cc") == first  # the winner's result is intact
    assert sorted(p.name for p in (work / "out").iterdir()) == ["cc"]
    unchanged_outside(work, "out", before)


def test_file_written_into_the_old_folder_during_a_force_run_is_kept(work):
    before = digest(work, skip=["lens"])
    proc = start(["design", *INPUTS, "-o", "lens", "--force", "--formats", "none", "-q"], work)
    try:
        _wait_for_temporary(work, "lens", proc)
        proc.send_signal(signal.SIGSTOP)
        (work / "lens" / "my-notes.txt").write_text("written while the run was going")
    finally:
        proc.send_signal(signal.SIGCONT)
    out, err = proc.communicate(timeout=TIMEOUT_S)
    one_line(subprocess.CompletedProcess([], proc.returncode, out, err), 2,
             "changed while this run was working")
    assert (work / "lens" / "my-notes.txt").read_text() == "written while the run was going"
    assert (work / "lens" / "lens.json").is_file()
    unchanged_outside(work, "lens", before)
    assert not [p for p in work.iterdir() if p.name.startswith(".")]


@pytest.mark.parametrize("sig, code, word", [(signal.SIGTERM, 143, "terminated"),
                                             (signal.SIGINT, 130, "interrupted")])
def test_signal_during_a_design_removes_the_temporary_folder(work, sig, code, word):
    before = digest(work)
    proc = start(["design", *INPUTS, "-o", "new", "-q"], work)
    _wait_for_temporary(work, "new", proc)
    proc.send_signal(sig)
    out, err = proc.communicate(timeout=TIMEOUT_S)
    one_line(subprocess.CompletedProcess([], proc.returncode, out, err), code, word)
    assert digest(work) == before  # no output folder, no temporary folder


@pytest.mark.parametrize("sig, code, word, delay", [
    (signal.SIGINT, 130, "interrupted", 0.0),
    (signal.SIGINT, 130, "interrupted", 0.5),
    (signal.SIGINT, 130, "interrupted", 2.0),
    (signal.SIGTERM, 143, "terminated", 1.0),
])
def test_signal_while_tracing_is_an_interrupt_not_an_internal_error(work, sig, code, word,
                                                                     delay):
    before = digest(work)
    proc = start(["simulate", "lens", "--photons", "2e9", "--seed", "3", "-q"], work)
    _wait_for_temporary(work / "lens", "simulation", proc)
    # the signal lands at different points: loading, compiled tracer code, between
    # batches (only the outcome is asserted, not where it landed)
    time.sleep(delay)
    proc.send_signal(sig)
    out, err = proc.communicate(timeout=TIMEOUT_S)
    one_line(subprocess.CompletedProcess([], proc.returncode, out, err), code, word)
    assert digest(work) == before


def test_killed_run_leaves_a_temporary_folder_that_the_next_run_removes(work):
    proc = start(["design", *INPUTS, "-o", "new", "-q", "--formats", "none"], work)
    tmp = _wait_for_temporary(work, "new", proc)
    proc.kill()
    proc.communicate(timeout=TIMEOUT_S)
    assert tmp.is_dir()  # SIGKILL cannot be handled
    res = cli(["design", *INPUTS, "-o", "new", "-q", "--formats", "none"], cwd=work)
    assert res.returncode == 0, res.stderr
    assert not [p for p in work.iterdir() if p.name.startswith(".")]


def test_replacing_a_symlink_leaves_no_hidden_link(work):
    (work / "link").symlink_to("lens")
    before = digest(work, skip=["link"])
    res = cli(["design", *INPUTS, "-o", "link", "--force", "--formats", "none", "-q"], cwd=work)
    assert res.returncode == 0, res.stderr
    assert not (work / "link").is_symlink() and (work / "link" / "lens.json").is_file()
    unchanged_outside(work, "link", before)  # the link's target, lens/, is as it was
    assert not [p for p in work.iterdir() if p.name.startswith(".")]


# ------------------------------------------------------------------------ resources


@pytest.mark.parametrize("args, pattern", [
    (["--pixel-size-mm", "1e6"], r"--pixel-size-mm must be .* got 1e\+06"),
    (["--pixel-size-mm", "1e-9"], r"--pixel-size-mm must be .* got 1e-09"),
    (["--screen-distance-mm", "1e12"], r"--screen-distance-mm must be"),
    (["--max-iterations", "1e12"], r"would need \d+(\.\d)? TiB of memory"),
])
def test_huge_design_is_refused_up_front(work, args, pattern):
    before = digest(work)
    res = cli(["design", *INPUTS, "-o", "new", *args], cwd=work)
    one_line(res, 2, pattern)
    assert digest(work) == before


@pytest.mark.parametrize("args, pattern", [
    (["--screens", "100:300:100000"], r"COUNT must be at most"),
    (["--photons", "1e15"], r"would take about .* years.*--photons-ok"),
    (["--seed", "99999999999999999999999"], r"--seed must be .* got 99999999999999999999999"),
    (["--sun-deg", "200"], r"--sun-deg must be from 0 to 10°"),
])
def test_huge_simulation_is_refused_up_front(work, args, pattern):
    before = digest(work)
    res = cli(["simulate", "lens", *args], cwd=work)
    line = one_line(res, 2, pattern)
    assert "radians" not in line
    assert digest(work) == before


# ------------------------------------------------------------------------ the system's


def test_output_under_a_file_is_exit_2(work):
    (work / "afile").write_text("x")
    before = digest(work)
    res = cli(["design", *INPUTS, "-o", "afile/lens"], cwd=work)
    one_line(res, 2, r"cannot create .*afile/lens")
    assert digest(work) == before


@pytest.fixture
def read_only(work):
    """Make a folder unwritable (chmod; as root, which ignores modes, chattr +i)."""
    made = []

    def make(folder):
        folder = Path(folder)
        if os.geteuid() != 0:
            folder.chmod(0o555)
            made.append(("chmod", folder))
            return
        if shutil.which("chattr") is None:
            pytest.skip("running as root without chattr: no way to make a folder read-only")
        r = subprocess.run(["chattr", "+i", str(folder)], capture_output=True)
        if r.returncode != 0:
            pytest.skip(f"chattr +i is not supported here: {r.stderr.decode().strip()}")
        made.append(("chattr", folder))

    yield make
    for how, folder in made:
        if how == "chmod":
            folder.chmod(0o755)
        else:
            subprocess.run(["chattr", "-i", str(folder)], check=True)


@pytest.mark.parametrize("command", [["design", *INPUTS, "-o", "ro/new", "-q"],
                                     ["simulate", "ro", "--photons", "2e9", "-q"],
                                     ["report", "ro", "-q"]])
def test_read_only_folder_is_exit_2_before_the_work(work, read_only, command):
    shutil.copytree(work / "lens", work / "ro")
    read_only(work / "ro")
    before = digest(work)
    # simulate with 2e9 photons would trace for minutes before writing: the check comes
    # first, so this returns at once with the error
    res = cli(command, cwd=work)
    one_line(res, 2, r"cannot (create|write)")
    assert digest(work) == before


def _edit_lens(work, change):
    path = work / "lens" / "lens.json"
    d = json.loads(path.read_text())
    change(d)
    path.write_text(json.dumps(d))


_BROKEN = [
    (lambda d: d["format"].update(version=0), "format version 0"),
    (lambda d: d["format"].update(version=-1), "format version -1"),
    (lambda d: d["format"].update(version=1.5), "format version 1.5"),
    (lambda d: d["indices"].update(cyan=d["indices"]["cyan"] + 0.01), "disagrees with its "
                                                                       "material"),
    (lambda d: d["wavelengths"].update(red_m=600e-9), "disagrees with its parameters"),
    (lambda d: d["pixels"]["alpha"].pop(), "pixel column 'alpha'"),
    (lambda d: d["setup"].update(image_shape="x"), "lens.json is broken"),
]
#: The geometry is read by simulate and report (sweep relaxes the design only).
_BROKEN_GEOMETRY = (lambda d: d["geometry"].update(rows="oops"), "geometry is broken")


@pytest.mark.parametrize("command, change, pattern", [
    *[(c, ch, pat) for c in ("simulate", "report", "sweep") for ch, pat in _BROKEN],
    *[(c, *_BROKEN_GEOMETRY) for c in ("simulate", "report")],
])
def test_broken_lens_json_is_exit_2_for_every_reader(work, command, change, pattern):
    _edit_lens(work, change)
    before = digest(work)
    extra = ["--photons", "1000"] if command == "simulate" else []
    res = cli([command, "lens", "-q", *extra], cwd=work)
    one_line(res, 2, pattern)
    assert digest(work) == before


def test_deeply_nested_lens_json_is_exit_2(work):
    (work / "lens" / "lens.json").write_text("[" * 100_000 + "]" * 100_000)
    before = digest(work)
    for command in ("simulate", "report", "sweep"):
        res = cli([command, "lens", "-q"], cwd=work)
        one_line(res, 2, "lens.json")
    assert digest(work) == before


# ------------------------------------------------------------------------ messages


@pytest.mark.parametrize("args, pattern", [
    (["--screen-distance-mm", "-5"], r"--screen-distance-mm must be greater than 0 .*mm.* "
                                     r"got -5$"),
    (["--intensity", "0"], r"--intensity must be greater than 0 \(S, e\.g\. 1\), got 0$"),
    (["--formats", ""], r"give at least one format"),
    (["--lambda-cyan-nm", "600", "--lambda-red-nm", "600.1"], r"only 0\.1 nm apart"),
    (["--kerf-mm", "50"], r"--kerf-mm must be from 0 to 2 mm"),
])
def test_design_values_out_of_range_name_their_flag(work, args, pattern):
    before = digest(work)
    res = cli(["design", *INPUTS, "-o", "new", *args], cwd=work)
    line = one_line(res, 2, pattern)
    assert "dimensionless" not in line and "0.005" not in line
    assert digest(work) == before


def test_unreadable_input_says_so(work, monkeypatch):
    # root reads any file whatever its mode, so the failing open is simulated in-process
    from anaglyph_caustics import inputs
    from anaglyph_caustics.errors import InputError

    def refuse(path, *a, **k):
        raise PermissionError(13, "Permission denied", str(path))

    monkeypatch.setattr(inputs, "open", refuse, raising=False)
    with pytest.raises(InputError, match=r"cannot read the intensity file .*Permission denied"):
        inputs.load_intensity(work / "intensity.png")


def test_library_warnings_stay_off_stderr_without_verbose(work, monkeypatch, capsys):
    import warnings

    from anaglyph_caustics import api, cli
    from anaglyph_caustics.errors import InputError

    def warn_then_fail(*a, **k):
        warnings.warn("overflow encountered in multiply", RuntimeWarning, stacklevel=1)
        raise InputError("the image is all NaN; give a real image")

    monkeypatch.setattr(api, "design_lens", warn_then_fail)
    monkeypatch.chdir(work)
    assert cli.main(["design", *INPUTS, "-o", "new", "-q"]) == 2
    err = capsys.readouterr().err
    assert err.splitlines() == [f"{PROG}: error: the image is all NaN; give a real image"]
    with pytest.warns(RuntimeWarning, match="overflow"):  # shown with -v
        assert cli.main(["design", *INPUTS, "-o", "new", "-q", "-v"]) == 2


def test_printed_commands_are_shell_quoted(work):
    name = "x $(touch PWNED) 'y"
    res = cli(["design", *INPUTS, "-o", name, "--formats", "none"], cwd=work)
    assert res.returncode == 0, res.stderr
    hints = re.findall(r"`([^`]*)`", res.stdout)
    assert hints and all(shlex.split(h)[-1] == name for h in hints), res.stdout
    res = cli(["report", name, "-q"], cwd=work)
    assert res.returncode == 0, res.stderr
    import html

    page = (work / name / "report.html").read_text()
    shown = re.search(r"<h3>command</h3><p><code>(.*?)</code>", page).group(1)
    assert name in shlex.split(html.unescape(shown))
    assert not (work / "PWNED").exists()


# ------------------------------------------------------------------------ property


#: Out-of-range values for options of ``design`` (any of them alone must be refused).
BAD_VALUES = {
    "--screen-distance-mm": ["-5", "0", "1e12", "nan", "inf", "abc"],
    "--pixel-size-mm": ["1e6", "1e-9", "0", "-1"],
    "--row-height-mm": ["1e-9", "1e9", "-3"],
    "--max-angle-deg": ["0", "90", "-10", "89"],
    "--max-disparity-mm": ["0", "-1"],
    "--screen-depth": ["-0.1", "1.5"],
    "--intensity": ["0", "-1", "1e400"],
    "--error-balance": ["0", "1", "2"],
    "--step-cap": ["0", "-1"],
    "--max-iterations": ["0", "2e9", "1e30", "1.5"],
    "--lambda-cyan-nm": ["0", "1e9", "-486"],
    "--lambda-red-nm": ["10", "1e7"],
    "--subdivisions": ["0", "100000"],
    "--tooth-mm": ["0", "-1"],
    "--kerf-mm": ["50", "-1"],
    "--bolt-diameter-mm": ["-2"],
    "--width": ["1", "1000000"],
    "--formats": ["", "gif"],
    "--min-prism-width-mm": ["-0.3"],
    "--sheet-mm": ["0 400", "-600 400"],
}

_bad_options = st.dictionaries(st.sampled_from(sorted(BAD_VALUES)), st.just(None),
                               min_size=1, max_size=3).flatmap(
    lambda d: st.fixed_dictionaries({k: st.sampled_from(BAD_VALUES[k]) for k in d}))


def _run_measured(args, cwd):
    """Run the CLI under a 16 GiB address-space guard; (returncode, stderr, peak RSS bytes)."""

    def limit():
        resource.setrlimit(resource.RLIMIT_AS, (16 << 30, 16 << 30))

    proc = subprocess.Popen([sys.executable, "-m", "anaglyph_caustics.cli", *args], cwd=cwd,
                            env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            preexec_fn=limit)
    err = proc.stderr.read().decode()
    _, status, usage = os.wait4(proc.pid, 0)
    proc.returncode = os.waitstatus_to_exitcode(status)
    proc.stderr.close()
    return proc.returncode, err, usage.ru_maxrss * 1024  # ru_maxrss is in KiB on Linux


@settings(max_examples=8, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(options=_bad_options)
def test_random_out_of_range_options_are_exit_2_in_bounded_memory(tmp_path, options):
    args = ["design", "--example", "circle", "-o", "new"]
    for flag, value in options.items():
        if " " in value:  # an option of two values
            args += [flag, *value.split()]
        else:
            args += [f"{flag}={value}"]
    code, err, peak = _run_measured(args, tmp_path)
    assert code == 2, (args, err)
    assert len([line for line in err.splitlines() if line.strip()]) == 1, err
    assert peak < 2 << 30, (args, peak)
    assert not (tmp_path / "new").exists()
    assert list(tmp_path.iterdir()) == []
