import argparse
import json
import math

import numpy as np
import pytest

from anaglyph_caustics import cli
from anaglyph_caustics.errors import InputError

COMMANDS = ("design", "simulate", "report", "sweep", "demo", "examples")
# options whose help need not name a default (switches and message controls)
SWITCHES = {"--help", "--quiet", "--verbose", "--force", "--rescale", "--output", "--example"}


def _subparsers():
    parser = cli.build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return sub.choices


def run(argv, capsys):
    rc = cli.main(argv)
    out, err = capsys.readouterr()
    return rc, out, err


def _one_line_error(err):
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, err
    assert lines[0].startswith("anaglyph-caustics: error: ")
    assert "Traceback" not in err
    return lines[0]


# ----------------------------------------------------------------------------- help


@pytest.mark.parametrize("command", COMMANDS)
def test_help_exits_zero_and_documents_options(command, capsys):
    rc, out, err = run([command, "--help"], capsys)
    assert rc == 0
    assert "--quiet" in out and "--verbose" in out
    sub = _subparsers()[command]
    for action in sub._actions:
        opts = [o for o in action.option_strings if o.startswith("--")]
        if not opts or opts[0] in SWITCHES:
            continue
        text = action.help or ""
        assert "default" in text, f"{command} {opts[0]}: help names no default: {text!r}"
        for suffix, unit in (("-mm", "mm"), ("-deg", "degrees"), ("-nm", "nm")):
            if opts[0].endswith(suffix):
                assert unit in text, f"{opts[0]}: help names no unit {unit}"
        assert "library default" not in text, f"{opts[0]}: default not found in the library"


def test_design_help_shows_library_defaults(capsys):
    rc, out, _ = run(["design", "--help"], capsys)
    text = " ".join(out.split())
    assert "(default 200 mm)" in text  # Setup.screen_distance = 0.2 m
    assert "(default 40 degrees)" in text  # DesignParameters.max_angle = 40°
    assert "(default 0.9)" in text  # error balance


def test_top_level_help_and_version(capsys):
    rc, out, _ = run(["--help"], capsys)
    assert rc == 0
    for c in COMMANDS:
        assert c in out
    assert "Exit codes" in out
    rc, out, _ = run(["--version"], capsys)
    assert rc == 0 and "anaglyph-caustics" in out


def test_no_command_is_a_usage_error(capsys):
    rc, _, err = run([], capsys)
    assert rc == 2 and "usage" in err


# ------------------------------------------------------------------ conversions


def test_screens_parser_list_and_range():
    assert cli.parse_screens_mm("150,200") == pytest.approx([0.15, 0.2])
    assert cli.parse_screens_mm("180:220:5") == pytest.approx([0.18, 0.19, 0.2, 0.21, 0.22])
    for bad in ("180:220", "a,b", "-5,10", "1:2:0"):
        with pytest.raises(argparse.ArgumentTypeError):
            cli.parse_screens_mm(bad)


def test_design_parameters_convert_units_to_si():
    p = cli.build_parser()
    args = p.parse_args(["design", "--example", "circle", "-o", "x",
                         "--screen-distance-mm", "300", "--pixel-size-mm", "2",
                         "--max-angle-deg", "35", "--lambda-cyan-nm", "490",
                         "--lambda-red-nm", "630", "--intensity", "1.5",
                         "--error-balance", "0.8", "--max-disparity-mm", "3"])
    dp = cli.design_parameters(args)
    assert dp.setup.screen_distance == pytest.approx(0.3)
    assert dp.setup.pixel_size == pytest.approx(2e-3)
    assert dp.max_angle == pytest.approx(math.radians(35))
    assert dp.glasses.wavelength_cyan == pytest.approx(490e-9)
    assert dp.glasses.wavelength_red == pytest.approx(630e-9)
    assert dp.overall_intensity == 1.5 and dp.error_balance == 0.8
    assert dp.max_disparity == pytest.approx(3e-3)


def test_simulation_parameters_convert_units_to_si():
    p = cli.build_parser()
    args = p.parse_args(["simulate", "lens", "--photons", "1000", "--seed", "3",
                         "--sun-deg", "0.5", "--screens", "190:210:3", "--side-faces", "glued"])
    sp = cli.simulation_parameters(args)
    assert sp.photons == 1000 and sp.seed == 3
    assert sp.sun_diameter == pytest.approx(math.radians(0.5))
    assert sp.screen_distances == pytest.approx((0.19, 0.2, 0.21))
    assert sp.side_faces == "glued"
    assert sp.supersample == 2  # the default
    args = p.parse_args(["simulate", "lens", "--supersample", "4"])
    assert cli.simulation_parameters(args).supersample == 4
    assert sp.ghost_light is True  # the default: all light
    args = p.parse_args(["simulate", "lens", "--no-ghost-light"])
    assert cli.simulation_parameters(args).ghost_light is False


def test_the_demo_samples_the_facets_first_unless_told():
    from anaglyph_caustics import api

    p = cli.build_parser()
    kw = dict(photons_default=api.DEMO_PHOTONS, fill_weight_default=api.DEMO_FILL_WEIGHT)
    sp = cli.simulation_parameters(p.parse_args(["demo"]), **kw)
    assert (sp.photons, sp.fill_weight) == (8_000_000, 0.03)
    sp = cli.simulation_parameters(p.parse_args(["demo", "--fill-weight", "1"]), **kw)
    assert sp.fill_weight == 1.0  # uniform emission on request
    # simulate keeps uniform emission as its default
    assert cli.simulation_parameters(p.parse_args(["simulate", "lens"])).fill_weight == 1.0


# ------------------------------------------------------------------- bad input


def _tiny_pair(tmp_path, shape=(6, 8), disp_shape=None, nan=False):
    rng = np.random.default_rng(1)
    inten = rng.uniform(0.2, 1.0, shape)
    disp = rng.uniform(-1.0, 1.0, disp_shape or shape)
    if nan:
        disp[2, 3] = np.nan
    pi, pd = tmp_path / "i.npy", tmp_path / "d.npy"
    np.save(pi, inten)
    np.save(pd, disp)
    return str(pi), str(pd)


def _bad(capsys, tmp_path, argv, match):
    out_dir = tmp_path / "out"
    # --quiet silences the stage lines, so stderr holds only the error
    rc, out, err = run(argv + ["-o", str(out_dir), "-q"], capsys)
    assert rc == 2, err
    assert out == ""
    line = _one_line_error(err)
    assert match in line.lower(), line
    assert not out_dir.exists()
    assert not any(p.name.startswith(".out") for p in tmp_path.iterdir())
    return line


def test_missing_file(tmp_path, capsys):
    _, pd = _tiny_pair(tmp_path)
    _bad(capsys, tmp_path, ["design", str(tmp_path / "nope.png"), pd], "does not exist")


def test_mismatched_sizes(tmp_path, capsys):
    pi, pd = _tiny_pair(tmp_path, disp_shape=(6, 9))
    _bad(capsys, tmp_path, ["design", pi, pd], "same size")


def test_nan_in_disparity(tmp_path, capsys):
    pi, pd = _tiny_pair(tmp_path, nan=True)
    _bad(capsys, tmp_path, ["design", pi, pd], "nan")


def test_negative_screen_distance(tmp_path, capsys):
    pi, pd = _tiny_pair(tmp_path)
    _bad(capsys, tmp_path, ["design", pi, pd, "--screen-distance-mm", "-200"], "screen distance")


def test_unreachable_disparity(tmp_path, capsys):
    pi, pd = _tiny_pair(tmp_path)
    # 50 mm of disparity at z_h = 200 mm needs α far above 40° (d(40°) ≈ 5.6 mm)
    line = _bad(capsys, tmp_path, ["design", pi, pd, "--max-disparity-mm", "50"], "disparit")
    assert "rescale" in line.lower() or "reach" in line.lower()


def test_one_image_only(tmp_path, capsys):
    pi, _ = _tiny_pair(tmp_path)
    _bad(capsys, tmp_path, ["design", pi], "two images")


def test_unknown_example(tmp_path, capsys):
    _bad(capsys, tmp_path, ["design", "--example", "nosuch"], "unknown example")


def test_not_a_number(tmp_path, capsys):
    _bad(capsys, tmp_path, ["design", "--example", "circle", "--intensity", "abc"], "not a number")


def test_existing_output_needs_force(tmp_path, capsys):
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    (out_dir / "keep.txt").write_text("x")
    rc, _, err = run(["design", "--example", "circle", "-o", str(out_dir), "-q"], capsys)
    assert rc == 2
    assert "--force" in _one_line_error(err)
    assert (out_dir / "keep.txt").exists()


def test_simulate_missing_folder(tmp_path, capsys):
    rc, _, err = run(["simulate", str(tmp_path / "nolens")], capsys)
    assert rc == 2 and "does not exist" in _one_line_error(err)


def test_report_folder_without_lens(tmp_path, capsys):
    rc, _, err = run(["report", str(tmp_path)], capsys)
    assert rc == 2 and "lens.json" in _one_line_error(err)


def test_error_is_one_line_after_the_stage_lines(tmp_path, capsys):
    rc, _, err = run(["design", str(tmp_path / "a.png"), str(tmp_path / "b.png"),
                      "-o", str(tmp_path / "o")], capsys)
    assert rc == 2
    errors = [ln for ln in err.splitlines() if "error" in ln]
    assert len(errors) == 1 and errors[0] == err.splitlines()[-1]
    assert errors[0].startswith("anaglyph-caustics: error: ") and "Traceback" not in err


def test_internal_error_is_exit_1_with_traceback_only_when_verbose(tmp_path, capsys,
                                                                    monkeypatch):
    from anaglyph_caustics import design as design_mod

    def broken(*a, **k):
        raise RuntimeError("kaputt")

    monkeypatch.setattr(design_mod, "design", broken)
    out_dir = tmp_path / "out"
    rc, _, err = run(["design", "--example", "circle", "--width", "8", "-o", str(out_dir),
                      "-q"], capsys)
    assert rc == 1
    line = _one_line_error(err)
    assert "internal error" in line and "kaputt" in line and "--verbose" in line
    assert not out_dir.exists()
    rc, _, err = run(["design", "--example", "circle", "--width", "8", "-o", str(out_dir),
                      "--verbose"], capsys)
    assert rc == 1 and "Traceback" in err
    assert not out_dir.exists()


def test_input_error_type_maps_to_2(monkeypatch, capsys, tmp_path):
    from anaglyph_caustics import design as design_mod

    def refuse(*a, **k):
        raise InputError("the thing is wrong;\n fix it")

    monkeypatch.setattr(design_mod, "design", refuse)
    rc, _, err = run(["design", "--example", "circle", "--width", "8",
                      "-o", str(tmp_path / "o"), "-q"], capsys)
    assert rc == 2
    assert _one_line_error(err) == "anaglyph-caustics: error: the thing is wrong; fix it"


# ------------------------------------------------------------------ success


EXPECTED = {"lens.json", "lens.npz", "run.json", "preview.png", "history.json", "rows.svg",
            "rows.dxf", "lens.stl", "lens.3mf", "inputs/intensity.npy", "inputs/cue.npy"}


@pytest.fixture(scope="module")
def tiny_lens(tmp_path_factory):
    out = tmp_path_factory.mktemp("cli") / "lens"
    rc = cli.main(["design", "--example", "circle", "--width", "12", "-o", str(out), "--quiet"])
    assert rc == 0
    return out


def test_design_writes_expected_files(tiny_lens):
    files = {p.relative_to(tiny_lens).as_posix() for p in tiny_lens.rglob("*") if p.is_file()}
    assert EXPECTED <= files, EXPECTED - files
    assert not {"lens.ply", "lens.obj"} & files  # on request only
    run_json = json.loads((tiny_lens / "run.json").read_text())
    assert run_json["command"][:2] == ["anaglyph-caustics", "design"]
    assert run_json["parameters"]["design"]["setup"]["screen_distance_m"] == 0.2
    # for an example the pixel size follows the example's width (caustic ≈ z_h wide)
    assert run_json["parameters"]["design"]["setup"]["pixel_size_m"] == pytest.approx(0.2 / 12)
    from anaglyph_caustics.exchange.lens_json import design_from_dict, read_lens_json

    d = design_from_dict(read_lens_json(tiny_lens / "lens.json"))
    assert d.shape[1] == 12


def test_formats_all_and_export_write_the_same_solid(tiny_lens, tmp_path, capsys):
    out = tmp_path / "all"
    rc, _, _ = run(["design", "--example", "circle", "--width", "12", "-o", str(out), "-q",
                    "--formats", "all"], capsys)
    assert rc == 0
    assert {"lens.ply", "lens.obj"} <= {p.name for p in out.iterdir()}
    obj, ply = tmp_path / "lens.obj", tmp_path / "lens.ply"
    rc, o, _ = run(["export", str(tiny_lens), str(obj), str(ply)], capsys)
    assert rc == 0 and "lens.obj" in o and "lens.ply" in o
    assert obj.read_bytes() == (out / "lens.obj").read_bytes()
    assert ply.read_bytes() == (out / "lens.ply").read_bytes()
    # an existing file is kept without --force, and replaced with it
    ply.write_bytes(b"mine")
    rc, _, err = run(["export", str(tiny_lens), str(ply), "-q"], capsys)
    assert rc == 2 and "already exists; give --force" in _one_line_error(err)
    assert ply.read_bytes() == b"mine"
    assert cli.main(["export", str(tiny_lens), str(ply), "-q", "--force"]) == 0
    assert ply.read_bytes() == (out / "lens.ply").read_bytes()
    rc, _, err = run(["export", str(tiny_lens), str(tmp_path / "lens.step"), "-q"], capsys)
    assert rc == 2 and "cannot tell the format of lens.step" in _one_line_error(err)
    assert not (tmp_path / "lens.step").exists()


def test_quiet_prints_nothing(tmp_path, capsys):
    out = tmp_path / "q"
    rc, o, e = run(["design", "--example", "circle", "--width", "8", "-o", str(out),
                    "--quiet", "--formats", "svg"], capsys)
    assert rc == 0 and o == "" and e == ""
    assert (out / "rows.svg").is_file() and not (out / "lens.stl").exists()


def test_summary_names_files_and_stage_times(tmp_path, capsys):
    out = tmp_path / "s"
    rc, o, e = run(["design", "--example", "circle", "--width", "8", "-o", str(out),
                    "--formats", "none"], capsys)
    assert rc == 0
    assert "lens.json" in o and "preview.png" in o and "Open first" in o
    assert "design" in o and " s" in o  # stage timings
    assert "design ..." in e  # stage lines on stderr (not a TTY: no bar)


def test_force_replaces(tiny_lens, tmp_path, capsys):
    out = tmp_path / "f"
    assert cli.main(["design", "--example", "circle", "--width", "8", "-o", str(out),
                     "-q", "--formats", "none"]) == 0
    assert cli.main(["design", "--example", "circle", "--width", "12", "-o", str(out),
                     "-q", "--formats", "none", "--force"]) == 0
    from anaglyph_caustics.exchange.lens_json import design_from_dict, read_lens_json

    assert design_from_dict(read_lens_json(out / "lens.json")).shape[1] == 12


def test_examples_lists_names(capsys):
    rc, out, _ = run(["examples"], capsys)
    assert rc == 0
    for name in ("motorcycle", "circle", "planes", "shapes"):
        assert name in out
    rc, out, _ = run(["examples", "--quiet"], capsys)
    assert rc == 0 and out == ""


def test_docs_cli_md_documents_every_option():
    from pathlib import Path

    doc = (Path(__file__).resolve().parents[1] / "docs" / "cli.md").read_text()
    for command, sub in _subparsers().items():
        assert f"## `anaglyph-caustics {command}`" in doc
        for action in sub._actions:
            for opt in action.option_strings:
                if opt.startswith("--") and opt != "--help":
                    assert f"`{opt}" in doc or f", {opt}" in doc, f"{command} {opt} not in cli.md"


def test_demo_writes_design_simulation_and_report(tmp_path, capsys):
    out = tmp_path / "demo"
    rc, o, e = run(["demo", "--example", "circle", "--width", "8", "--photons", "20000",
                    "--screens", "190:210:3", "-o", str(out)], capsys)
    assert rc == 0, e
    for name in ("lens.json", "run.json", "preview.png", "lens.stl", "rows.svg",
                 "simulation/metrics.json", "simulation/anaglyph.png", "report.html"):
        assert (out / name).is_file(), name
    assert f"Open first: {out / 'report.html'}" in o
    for stage in ("design", "fabrication files", "simulation", "report"):
        assert f"{stage} " in o.split("Time:")[1]
    assert "not simulated yet" not in (out / "report.html").read_text()
    metrics = json.loads((out / "simulation" / "metrics.json").read_text())
    assert metrics["photons"]["emitted"] == 20000  # --photons reached the tracer
    # the demo's importance-sampled emission is recorded with the simulation, and the
    # report says how to read its photon counts
    assert metrics["parameters"]["fill_weight"] == 0.03
    assert "Importance-sampled emission (fill_weight 0.03)" in (out / "report.html").read_text()


def test_demo_failure_leaves_no_folder(tmp_path, capsys, monkeypatch):
    from anaglyph_caustics.simulation import run as simulation_run

    def broken(*a, **k):
        raise RuntimeError("tracer down")

    monkeypatch.setattr(simulation_run, "simulate", broken)
    out = tmp_path / "demo"
    rc, _, err = run(["demo", "--example", "circle", "--width", "8", "-o", str(out), "-q"],
                     capsys)
    assert rc == 1 and "tracer down" in err
    assert list(tmp_path.iterdir()) == []
