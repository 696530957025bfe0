"""``ledloc station`` on the simulated station: JSON contracts and clear refusals."""

import json

import numpy as np
import pytest

from ledloc_gui.cli import main


def run_json(capsys, *args):
    rc = main(["station", *args, "--json"])
    out = capsys.readouterr()
    return rc, (json.loads(out.out) if out.out.strip() else None), out.err


def test_calibrate_then_position(capsys):
    rc, cal, _ = run_json(capsys, "--seed", "2", "calibrate")
    assert rc == 0
    assert cal["params"]["alpha_deg"] == pytest.approx(cal["truth"]["alpha_deg"], abs=0.01)
    for key in ("max_error_um", "rms_error_um", "errors"):
        assert key in cal["verification"]
    assert len(cal["verification"]["errors"]) == 25 and cal["passed"] and cal["profile"]
    assert set(cal["truth"]) >= {"alpha_deg", "beta_deg", "gamma_deg", "scale_um_per_px"}
    rc, pos, _ = run_json(capsys, "--seed", "2", "position", "--chips", "9")
    assert rc == 0 and pos["calibrated"] and len(pos["errors"]) == 9
    assert pos["max_error_um"] < 3.0


def test_position_prints_the_error_map(capsys):
    assert main(["station", "--seed", "3", "position", "--chips", "4"]) == 0
    out = capsys.readouterr()
    assert "S-order positioning errors" in out.out and out.out.count("(") >= 4
    assert "no calibration profile" in out.err


@pytest.mark.parametrize("args,needle", [
    (["--recipe", "10mil", "position"], "unknown recipe '10mil'"),
    (["position", "--chips", "24"], "square number"),
    (["position", "--chips", "400"], "usable chips"),
    (["--camera", "sim", "--port", "/dev/ttyLEDLOC-NONE", "--wafer-swap", "position"], "simulated station only"),
    # half hardware, half simulator would pass the simulator's answers off as the hardware's
    (["--port", "/dev/ttyLEDLOC-NONE", "position"], "needs both --camera NAME and --port URL"),
    (["--camera", "folder", "position"], "needs both --camera NAME and --port URL"),
    (["--port", "", "position"], "--port is empty"),
    (["--sim", "--port", "/dev/ttyLEDLOC-NONE", "position"], "contradict"),
    (["record", "--frames", "3"], "record needs --out DIR"),
    (["budget", "--every", "2"], "--every is for record; budget does not use it"),
    (["position", "--pairs-out", "p.csv"], "--pairs-out is for calibrate; position does not use it"),
    (["--camera", "folder", "--camera-options", "bogus=1", "--port", "/dev/ttyLEDLOC-NONE", "position"],
     "the folder camera has no option 'bogus'"),
    (["--camera", "folder", "--camera-options", "rate=fast", "--port", "/dev/ttyLEDLOC-NONE", "position"],
     "rate='fast' is not a valid"),
    # counts that cannot work are refused before the table moves
    (["calibrate", "--chips", "2"], "at least 3 chips"),
    (["calibrate", "--method", "track", "--chips", "9"], "--chips is for the chips method"),
    (["repeatability", "--frames", "1"], "at least 2 still frames"),
    (["budget", "--returns", "1"], "at least 2 out-and-back moves"),
])
def test_bad_input_gets_one_clear_line(capsys, args, needle):
    rc = main(["station", *args])
    err = capsys.readouterr().err
    assert rc == 2 and needle in err and "Traceback" not in err


def test_options_the_action_does_not_use_are_told_as_ignored(capsys):
    # one set of options for every action is a script's way: they are not refused, but told
    rc = main(["station", "repeatability", "--frames", "2", "--chips", "9", "--returns", "3", "--model", "affine",
               "--far"])
    err = capsys.readouterr().err
    assert rc == 0 and "Traceback" not in err
    for words in ("--chips is for calibrate and position; repeatability does not use it (ignored)",
                  "--far is for position; repeatability does not use it (ignored)",
                  "--returns is for budget; repeatability does not use it (ignored)",
                  "--model is for calibrate; repeatability does not use it (ignored)"):
        assert f"ledloc station: warning: {words}" in err
    assert "--frames" not in err
    # ignored, so not refused either, whatever its value
    rc = main(["station", "repeatability", "--frames", "2", "--tolerance-um", "1e6"])
    assert rc == 0 and "--tolerance-um is for calibrate, position and budget" in capsys.readouterr().err


@pytest.mark.parametrize("baud,needle", [("99999999999", "too large"), ("0", "too small")])
def test_a_baud_rate_no_port_takes_is_refused_by_the_parser(capsys, baud, needle):
    with pytest.raises(SystemExit) as e:
        main(["station", "--baud", baud, "position"])
    err = capsys.readouterr().err
    assert e.value.code == 2 and needle in err and "Traceback" not in err


def test_a_profile_for_another_lens_is_refused(capsys, tmp_path, monkeypatch):
    from ledloc_gui.core.calibration import fit
    from ledloc_gui.core.recipes import ProfileStore
    from ledloc_gui.core.settings import data_dir

    uv = np.array([[0, 0], [100, 0], [0, 100], [100, 100]], float)
    res = fit(uv, uv * 25.0, "similarity")          # 25 µm/px: a different zoom
    ProfileStore("25mil", data_dir() / "profiles" / "sim-default-0").save(res)
    rc, pos, err = run_json(capsys, "position", "--chips", "4")
    assert rc == 0 and not pos["calibrated"]
    assert "does not fit this camera" in err


def test_hardware_that_cannot_be_opened_is_an_error_not_a_silent_simulator(capsys):
    rc = main(["station", "--camera", "sim", "--port", "/dev/ttyLEDLOC-NONE", "position"])
    err = capsys.readouterr().err
    assert rc == 2 and "/dev/ttyLEDLOC-NONE" in err and "simulated" not in err
    assert len(err.strip().splitlines()) == 1


def test_results_list_and_csv_export(capsys, tmp_path):
    assert main(["station", "--seed", "5", "position", "--chips", "4"]) == 0
    capsys.readouterr()
    assert main(["station", "--seed", "5", "budget", "--frames", "3", "--returns", "3"]) == 0
    capsys.readouterr()
    assert main(["results"]) == 0
    out = capsys.readouterr().out
    head, *rows = out.splitlines()
    assert head.split()[:6] == ["run", "started", "kind", "recipe", "status", "model"]
    pos = next(r for r in rows if "positioning" in r)
    assert " ok " in pos and "centred" in pos and "of 4" in pos and "µm" in pos
    assert any("budget" in r and "budget ±" in r for r in rows)          # each kind says its figures
    target = tmp_path / "chips.csv"
    assert main(["results", "--kind", "positioning", "--csv", str(target)]) == 0
    lines = target.read_text().splitlines()
    assert lines[0].startswith("run_id,started,kind") and len(lines) == 5


def test_results_without_a_store_are_no_runs_not_an_error(capsys, tmp_path):
    """A script's first day: no run recorded yet is a valid answer, in every form."""
    assert main(["results"]) == 0
    out = capsys.readouterr()
    assert "no runs match" in out.out and "no runs recorded yet" in out.err
    assert main(["results", "--json"]) == 0 and json.loads(capsys.readouterr().out) == []
    assert main(["results", "--csv", str(tmp_path / "r.csv"), "--json"]) == 0
    err = capsys.readouterr().err
    assert "--json is for the listing; --csv, whose rows go out as CSV, does not use it (ignored)" in err
    assert (tmp_path / "r.csv").read_text().startswith("run_id,started,kind,recipe,model,status,seq,chip")
    assert len((tmp_path / "r.csv").read_text().splitlines()) == 1
    try:
        rc = main(["results", "--recipe", ""])
    except SystemExit as exc:
        rc = exc.code
    assert rc == 2 and "the name is empty" in capsys.readouterr().err


def test_options_of_the_other_kind_of_station_are_told_as_ignored(capsys):
    rc = main(["station", "--baud", "9600", "--camera-options", "a=b", "repeatability", "--frames", "2"])
    err = capsys.readouterr().err
    assert rc == 0
    assert "--baud is for a controller on a serial port (--port); the simulated station does not use it" in err
    assert "--camera-options is for a camera plugin (--camera NAME); the simulated camera does not use it" in err
    try:
        rc = main(["station", "--recipe", "", "position"])
    except SystemExit as exc:
        rc = exc.code
    assert rc == 2 and "the name is empty" in capsys.readouterr().err


def test_a_profile_that_cannot_be_saved_does_not_lose_the_calibration(capsys, monkeypatch):
    from ledloc_gui.core.recipes import ProfileStore
    from ledloc_gui.core.results import ResultsStore

    def refuse(self, *a, **k):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(ProfileStore, "save", refuse)
    rc, cal, err = run_json(capsys, "--seed", "2", "calibrate")
    # the result is printed all the same, the problem said in one line, and the exit is not 0
    assert rc == 1 and cal["passed"] and cal["profile"] is None
    assert "profile could not be saved" in err and "Permission denied" in err and "Traceback" not in err
    from ledloc_gui.core.settings import data_dir

    runs = ResultsStore(data_dir() / "results.sqlite").runs(kind="calibration")
    assert runs[0].status == "failed" and "could not be saved" in runs[0].note


def test_a_results_store_that_cannot_be_written_does_not_cost_the_profile(capsys, monkeypatch):
    import sqlite3

    from ledloc_gui.core.results import ResultsStore

    def refuse(self, run):
        raise sqlite3.OperationalError("attempt to write a readonly database")

    with monkeypatch.context() as m:
        m.setattr(ResultsStore, "record", refuse)
        rc, cal, err = run_json(capsys, "--seed", "2", "calibrate")
    assert rc == 1 and cal["passed"] and cal["profile"]
    assert "could not be recorded" in err and "readonly" in err
    rc, pos, _ = run_json(capsys, "--seed", "2", "position", "--chips", "4")
    assert pos["calibrated"]                          # the saved profile is the one in use


@pytest.mark.parametrize("action", [["position", "--chips", "4"], ["budget", "--frames", "3", "--returns", "3"],
                                    ["repeatability", "--frames", "3"]])
def test_a_results_store_that_cannot_be_written_does_not_cost_a_job_its_results(capsys, monkeypatch, action):
    import sqlite3

    from ledloc_gui.core.results import ResultsStore

    def refuse(self, run):
        raise sqlite3.OperationalError("attempt to write a readonly database")

    monkeypatch.setattr(ResultsStore, "record", refuse)
    rc, out, err = run_json(capsys, "--seed", "4", *action)
    assert rc == 1 and out is not None, "the results are printed all the same"
    assert out["problems"] and "could not be recorded" in out["problems"][0]
    assert "could not be recorded" in err and "readonly" in err and "Traceback" not in err
    if action[0] == "budget":
        assert out["budget"]["systematic_error_um"] > 0


def test_a_budget_that_cannot_be_saved_is_still_reported(capsys, monkeypatch):
    from ledloc_gui.core.recipes import ProfileStore

    def refuse(self, budget):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(ProfileStore, "save_budget", refuse)
    rc, out, err = run_json(capsys, "--seed", "4", "budget", "--frames", "3", "--returns", "3")
    assert rc == 1 and out["budget"]["systematic_error_um"] > 0
    assert "error budget could not be saved" in err and "Permission denied" in err and "Traceback" not in err


def test_position_says_how_many_chips_fine_positioning_centred(capsys):
    rc, pos, _ = run_json(capsys, "--preset", "paper", "position", "--chips", "9")
    assert pos["centred"] == sum(1 for c in pos["chips"] if c["success"])
    assert rc == (0 if pos["centred"] == 9 else 3)
    assert pos["tolerance_um"] == 1.0 and pos["frames_per_check"] == 1, "no budget measured: one frame a check"
    assert main(["station", "--preset", "paper", "position", "--chips", "9"]) == rc
    out = capsys.readouterr().out
    line = next(ln for ln in out.splitlines() if ln.startswith("fine positioning:"))
    assert ("all 9 chips centred" in line) if pos["centred"] == 9 else (f"{pos['centred']} of 9 chips" in line)


def test_position_far_runs_the_chips_farthest_from_the_point_and_lists_where_they_lay(capsys):
    rc, grid, _ = run_json(capsys, "--seed", "3", "position", "--chips", "9")
    rc_far, far, _ = run_json(capsys, "--seed", "3", "position", "--chips", "9", "--far")
    assert far["far"] and not grid["far"] and len(far["errors"]) == 9
    # a grid over the field has its middle row and column; the far chips lie out at its corners
    assert np.hypot(*np.array(far["uv_px"]).T).min() > np.median(np.hypot(*np.array(grid["uv_px"]).T))
    main(["station", "--seed", "3", "position", "--chips", "4", "--far"])
    out = capsys.readouterr().out
    assert "the 4 chips farthest from the localization point" in out
    rows = [ln for ln in out.splitlines() if ln.lstrip().startswith("S") and "px out:" in ln]
    assert len(rows) == 4 and rows[0].split()[0] == "S1"


def test_chips_not_centred_exit_3_with_the_results_printed(capsys):
    """A script must tell "ran, but missed" from "done" (0) and from bad input (2)."""
    rc, pos, err = run_json(capsys, "--seed", "7", "--tolerance-um", "0.01", "position", "--chips", "1")
    assert rc == 3 and pos["centred"] == 0 and len(pos["errors"]) == 1
    assert "Traceback" not in err
    rc, pos, _ = run_json(capsys, "--seed", "7", "--tolerance-um", "2.5", "position", "--chips", "1")
    assert rc == 0 and pos["centred"] == 1


def test_a_calibration_that_fails_its_verification_exits_3_and_saves_nothing(capsys, monkeypatch):
    from ledloc_gui.core.station import calibration_flow

    monkeypatch.setattr(calibration_flow.FlowResult, "passed", property(lambda self: False))
    rc, cal, _ = run_json(capsys, "--seed", "2", "calibrate")
    assert rc == 3 and not cal["passed"] and not cal["profile"]
    assert main(["station", "--seed", "2", "calibrate"]) == 3
    assert "FAIL: the verification misses the error budget" in capsys.readouterr().out


def test_the_exit_codes_are_in_the_help(capsys):
    with pytest.raises(SystemExit):
        main(["station", "--help"])
    assert "3 ran but missed its goal" in " ".join(capsys.readouterr().out.split())


def test_a_swapped_wafer_keeps_profiles_of_its_own(capsys):
    """Each call is a fresh process: the swapped station starts from the profile the station had
    before the swap (which the drift watch then finds off), and what is calibrated after the swap
    stays with the swapped wafer."""
    base = ["--seed", "4"]
    rc, cal, _ = run_json(capsys, *base, "calibrate")
    assert rc == 0 and cal["passed"]
    rc, pos, _ = run_json(capsys, *base, "--wafer-swap", "position")
    assert pos["calibrated"] and "drifted" in pos["drift"]
    assert rc == (0 if pos["centred"] == len(pos["chips"]) else 3), "a drifted profile may leave chips short"
    assert main(["results", "--kind", "positioning", "--json"]) == 0
    runs = json.loads(capsys.readouterr().out)
    assert runs[0]["status"] == "ok" and "drifted" in runs[0]["note"], "the listing says it, not a bare ok"
    rc, swapped, _ = run_json(capsys, *base, "--wafer-swap", "calibrate")
    assert rc == 0 and swapped["passed"] and swapped["profile"] != cal["profile"]
    rc, pos, _ = run_json(capsys, *base, "position", "--chips", "9")
    assert rc == 0 and pos["max_error_um"] < 6.0, "the unswapped wafer still has its own profile"
    rc, pos, _ = run_json(capsys, *base, "--wafer-swap", "position", "--chips", "9")
    assert rc == 0 and pos["max_error_um"] < 6.0 and "drifted" not in pos["drift"]


def test_a_swap_whose_profiles_cannot_be_written_says_so(capsys, monkeypatch):
    import ledloc_gui.core.recipes as recipes

    assert run_json(capsys, "--seed", "6", "calibrate")[0] == 0

    def refuse(path, data):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(recipes, "write_atomic", refuse)
    rc, pos, err = run_json(capsys, "--seed", "6", "--wafer-swap", "position", "--chips", "1")
    assert rc == 0 and not pos["calibrated"]
    assert "could not be copied" in err and "Permission denied" in err


def test_budget_is_measured_and_fine_positioning_then_averages_its_noise(capsys):
    rc, b, _ = run_json(capsys, "--preset", "paper", "--seed", "5", "budget", "--frames", "5", "--returns", "3")
    assert rc == 0 and b["budget"]["systematic_error_um"] > 0
    sigma = b["image"]["sigma_um"]
    assert b["frames_per_check"] == min(16, int(np.ceil((3 * sigma / 1.0) ** 2))) > 1
    rc, pos, _ = run_json(capsys, "--preset", "paper", "--seed", "5", "position", "--chips", "1")
    assert rc == 0 and pos["frames_per_check"] == b["frames_per_check"], "the next call reads the measured noise"
    assert main(["station", "--preset", "paper", "--seed", "5", "budget", "--frames", "5", "--returns", "3"]) == 0
    assert "fine positioning averages" in capsys.readouterr().out


def test_the_swapped_station_follows_the_unswapped_until_it_has_its_own(tmp_path):
    from ledloc_gui.core.files import write_json_atomic
    from ledloc_gui.core.recipes import ProfileStore

    src, dst = ProfileStore("25mil", tmp_path / "base"), ProfileStore("25mil", tmp_path / "swap1")
    src.dir.mkdir(parents=True)
    write_json_atomic(src.dir / "p1.json", {"model": "similarity"})
    write_json_atomic(src.active_path, {"active": "p1.json"})
    src.save_budget({"systematic_error_um": 7.0, "image_sigma_um": 1.1})
    assert dst.follow(src) == []
    assert dst.active_file().name == "p1.json" and dst.load_budget() == 7.0
    assert dst.budget_figure("image_sigma_um") == 1.1
    # the unswapped station recalibrates and remeasures: the swapped one, still inheriting, follows
    write_json_atomic(src.dir / "p2.json", {"model": "physical"})
    write_json_atomic(src.active_path, {"active": "p2.json"})
    src.save_budget({"systematic_error_um": 8.0, "image_sigma_um": 1.2})
    dst.follow(src)
    assert dst.active_file().name == "p2.json" and dst.load_budget() == 8.0
    # its own budget measured after the swap stays; the unswapped one losing its profile takes the copy away
    dst.save_budget({"systematic_error_um": 9.0, "image_sigma_um": 1.3})
    src.active_path.unlink()
    dst.follow(src)
    assert dst.active_file() is None and dst.load_budget() == 9.0
    # a profile calibrated after the swap is its own too
    write_json_atomic(dst.dir / "own.json", {"model": "affine"})
    write_json_atomic(dst.active_path, {"active": "own.json", "saved": 0})
    write_json_atomic(src.active_path, {"active": "p1.json"})
    dst.follow(src)
    assert dst.active_file().name == "own.json"


def test_the_tolerance_can_be_set_for_a_run(capsys):
    rc, pos, _ = run_json(capsys, "--seed", "7", "--tolerance-um", "2.5", "position", "--chips", "1")
    assert rc == 0 and pos["tolerance_um"] == 2.5
    for bad in ("0", "-1", "nan", "5000"):
        try:
            rc = main(["station", "--tolerance-um", bad, "position"])
        except SystemExit as exc:          # argparse's own refusals exit from parse_args
            rc = exc.code
        err = capsys.readouterr().err
        assert rc == 2 and "tolerance" in err and "Traceback" not in err, (bad, err)


def test_a_refused_argument_leaves_nothing_written(capsys):
    from ledloc_gui.core.settings import data_dir

    assert main(["station", "--preset", "paper", "--seed", "8", "--wafer-swap", "position", "--chips", "3"]) == 2
    assert "square number" in capsys.readouterr().err
    assert not list((data_dir() / "profiles").glob("sim-paper-8*"))


def test_a_damaged_results_database_is_named_and_the_job_still_runs(capsys):
    from ledloc_gui.core.settings import data_dir

    db = data_dir() / "results.sqlite"
    db.parent.mkdir(parents=True, exist_ok=True)
    db.write_bytes(b"\x13garbage" * 512)
    rc, pos, err = run_json(capsys, "--seed", "4", "position", "--chips", "4")
    assert rc == 1 and len(pos["errors"]) == 4
    assert f"{db} is damaged" in err and "move it aside" in err and "Traceback" not in err
    assert db.read_bytes().startswith(b"\x13garbage"), "the damaged file is left for someone to look at"
    rc, _, err = run_json(capsys, "--seed", "4", "budget", "--frames", "3", "--returns", "3")
    assert rc == 1 and err.count(f"{db} is damaged") == 1, "told once, though three runs went unrecorded"
    assert main(["results"]) == 2
    err = capsys.readouterr().err
    assert str(db) in err and "Traceback" not in err and len(err.strip().splitlines()) == 1


def test_results_are_listed_from_a_store_that_cannot_be_written(capsys, monkeypatch):
    import sqlite3

    from ledloc_gui.core import results

    assert main(["station", "--seed", "5", "position", "--chips", "4"]) == 0
    capsys.readouterr()
    opened = []
    real = sqlite3.connect

    def spy(target, *a, **k):
        opened.append(str(target))
        return real(target, *a, **k)

    monkeypatch.setattr(results.sqlite3, "connect", spy)
    assert main(["results"]) == 0
    assert "positioning" in capsys.readouterr().out
    assert opened and all("mode=ro" in t or "immutable=1" in t for t in opened), "listing opens read-only"


def test_damaged_profile_files_are_told_and_set_aside_not_overwritten(capsys):
    from ledloc_gui.core.settings import data_dir

    d = data_dir() / "profiles" / "sim-default-4" / "25mil"
    d.mkdir(parents=True)
    (d / "active.json").write_text("garbage")
    (d / "budget.json").write_text('{"x":')
    rc, pos, err = run_json(capsys, "--seed", "4", "position", "--chips", "4")
    assert rc == 0 and not pos["calibrated"]
    assert f"{d / 'active.json'} is damaged" in err and f"{d / 'budget.json'} is damaged" in err
    assert "6 µm stands in" in err
    assert "no calibration profile for this recipe yet" not in err, "a damaged one is no missing one"
    rc, cal, _ = run_json(capsys, "--seed", "4", "calibrate")
    assert rc == 0 and cal["profile"]
    aside = sorted(p.name for p in d.iterdir() if ".damaged-" in p.name)
    assert len(aside) == 1 and aside[0].startswith("active.json.damaged-")
    assert (d / aside[0]).read_text() == "garbage"


def test_a_damaged_recipe_file_is_told(capsys):
    from ledloc_gui.core.settings import data_dir

    d = data_dir() / "recipes"
    d.mkdir(parents=True)
    (d / "25mil.json").write_text("junk")
    (d / "mychip.json").write_text("junk")
    rc, _, err = run_json(capsys, "--seed", "4", "--recipe", "25mil", "position", "--chips", "4")
    assert rc == 0 and f"{d / '25mil.json'} is damaged" in err and "shipped 25mil recipe is used" in err
    rc = main(["station", "--recipe", "mychip", "position"])
    err = capsys.readouterr().err
    assert rc == 2 and "unknown recipe 'mychip'" in err and f"{d / 'mychip.json'} is damaged" in err


def test_an_empty_results_file_lists_no_runs(capsys):
    from ledloc_gui.core.settings import data_dir

    db = data_dir() / "results.sqlite"
    db.parent.mkdir(parents=True, exist_ok=True)
    db.write_bytes(b"")                            # made, never written
    assert main(["results"]) == 0
    assert "no runs match" in capsys.readouterr().out


def test_ctrl_c_during_a_job_stops_the_table(capsys, monkeypatch):
    """Closing the port stops nothing (a controller runs its queued moves to the end): an
    interrupted job halts the table first."""
    import ledloc_gui.commands.station as station_cmd

    seen = {}

    def interrupted(args, station, devices):
        seen["devices"] = devices
        devices.stage.move_to(10_000.0, 10_000.0, wait=False)     # a long coarse move under way
        raise KeyboardInterrupt

    monkeypatch.setattr(station_cmd, "_do", interrupted)
    rc = main(["station", "--seed", "1", "position"])
    err = capsys.readouterr().err
    assert rc == 130 and "interrupted" in err and "the table was stopped at X " in err
    sim = seen["devices"].station
    sim.clock.sleep(30.0)                 # long enough for the whole move, had it gone on
    assert not sim.table.is_moving()
    assert np.hypot(*(np.asarray(sim.table.encoder()) - 10_000.0)) > 100_000


def test_a_swap_to_a_wafer_of_bigger_chips_is_calibrated_with_their_recipe(capsys, tmp_path):
    """The paper's Fig. 20: after a swap to 35 mil chips the station recalibrates on them; the
    flow's correspondences go out as pairs, for the paper's own method."""
    pairs = tmp_path / "pairs.csv"
    rc, cal, _ = run_json(capsys, "--preset", "paper", "--wafer-swap", "--chip", "35mil", "calibrate",
                          "--pairs-out", str(pairs))
    assert rc == 0 and cal["recipe"] == "35mil" and cal["passed"]
    assert cal["params"]["alpha_deg"] == pytest.approx(cal["truth"]["alpha_deg"], abs=0.05)
    assert cal["pairs"] == str(pairs)
    rows = pairs.read_text().splitlines()
    assert rows[0] == "u_px,v_px,x_um,y_um" and len(rows) - 1 >= 5 + 9
    scale = cal["truth"]["scale_um_per_px"]
    assert main(["calibrate", str(pairs), "--model", "paper", "--scale-um-per-px", f"{scale}", "--json"]) == 0
    paper = json.loads(capsys.readouterr().out)
    # the first-order alpha of the station's own pairs is the truth's
    assert paper["params"]["alpha_first_order_deg"] == pytest.approx(cal["truth"]["alpha_deg"], abs=0.05)


def test_a_recipe_for_other_chips_than_the_wafers_says_what_the_image_shows(capsys):
    assert main(["station", "--preset", "paper", "--recipe", "35mil", "calibrate"]) == 2
    err = capsys.readouterr().err
    assert "usable chips" in err and "most chips measure about" in err and "check the chip size" in err
    assert main(["station", "--camera", "opencv", "--port", "/dev/null", "--chip", "35mil", "position"]) == 2
    assert "--chip is for the simulated station" in capsys.readouterr().err
    # no chip of the recipe's size in any still frame: the detector's finding is passed on
    assert main(["station", "--chip", "35mil", "--recipe", "25mil", "repeatability", "--frames", "2"]) == 2
    err = capsys.readouterr().err
    assert "No chip was found in all 2 still frames (no chip of 63.5 x 55 px found" in err
    assert "the blobs in the image measure about" in err


def test_repeatability_gives_one_chips_centre_frame_by_frame(capsys):
    """The paper's Fig. 5: one chip's coordinates in each still frame."""
    rc, rep, _ = run_json(capsys, "--preset", "paper", "repeatability", "--frames", "6")
    assert rc == 0
    t = rep["track"]
    assert len(t["x_px"]) == len(t["y_px"]) == 6
    assert np.mean(t["x_px"]) == pytest.approx(t["mean_px"][0], abs=1e-9)
    # the chip nearest the localization point (the image centre), spread as the frame's chips are
    assert np.hypot(t["mean_px"][0] - 639.5, t["mean_px"][1] - 511.5) < 100
    assert 0 < np.ptp(t["x_px"]) <= rep["range_max_px"] + 1e-9


def test_record_writes_frames_the_folder_camera_replays_with_their_table_positions(capsys, tmp_path):
    from ledloc_gui.hardware.cameras.folder_camera import FolderCamera

    rc, out, _ = run_json(capsys, "--seed", "3", "record", "--frames", "3", "--out", str(tmp_path / "rec"))
    assert rc == 0 and out["frames"] == 3 and out["files"] == [f"frame_00000{i}.png" for i in range(3)]
    with FolderCamera(path=str(tmp_path / "rec"), rate=0, loop=False) as cam:
        f = cam.grab()
    assert f.meta["table_um"] == pytest.approx((150_000.0, 150_000.0), abs=0.01)
    assert f.image.shape == (1024, 1280)
    # the same folder again: refused before anything is set up, the recording kept
    assert main(["station", "record", "--frames", "2", "--out", str(tmp_path / "rec")]) == 2
    assert "already holds a recording of 3 frames" in capsys.readouterr().err
    assert len(list((tmp_path / "rec").glob("frame_*.png"))) == 3


def test_record_every_s_on_the_simulated_station_spaces_its_frames_in_its_own_time(capsys, tmp_path):
    import csv

    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "notes.txt").write_text("x")
    assert main(["station", "record", "--frames", "2", "--out", str(tmp_path / "other")]) == 2
    assert "is not empty (1 file in it)" in capsys.readouterr().err
    rc, out, _ = run_json(capsys, "record", "--frames", "3", "--every", "2", "--out", str(tmp_path / "rec"))
    assert rc == 0
    with open(tmp_path / "rec" / "frames.csv", newline="") as fh:
        t = [float(r["timestamp_s"]) for r in csv.DictReader(fh)]
    assert np.diff(t) == pytest.approx([2.0, 2.0], abs=0.05)


@pytest.mark.parametrize("where", ["under-a-file", "a-folder"])
def test_a_pairs_file_that_cannot_be_written_is_refused_before_the_calibration_runs(capsys, tmp_path, where):
    from ledloc_gui.core.settings import data_dir

    (tmp_path / "a-file").write_text("")
    (tmp_path / "a-folder").mkdir()
    target = tmp_path / "a-file" / "pairs.csv" if where == "under-a-file" else tmp_path / "a-folder"
    assert main(["station", "calibrate", "--pairs-out", str(target)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("ledloc station: --pairs-out:") and len(err.strip().splitlines()) == 1
    # nothing ran: no profile saved, no run recorded
    assert not list(data_dir().rglob("*.json")) and not list(data_dir().rglob("*.sqlite*"))
    assert main(["station", "budget", "--pairs-out", str(tmp_path / "p.csv")]) == 2
    assert "--pairs-out is for calibrate" in capsys.readouterr().err


def test_a_pairs_file_the_disk_cannot_take_after_the_calibration_is_told_with_its_results(capsys, tmp_path,
                                                                                         monkeypatch):
    """The path passed its check before the run; the disk filled during it. The calibration (and
    its saved profile) is what the run was for: printed, and the lost file told (exit 1)."""
    import errno

    import ledloc_gui.core.files as files

    real = files.write_atomic

    def full(path, data, *a, **k):
        if str(path).endswith("pairs.csv"):
            raise OSError(errno.ENOSPC, "No space left on device")
        return real(path, data, *a, **k)

    monkeypatch.setattr(files, "write_atomic", full)
    rc, cal, err = run_json(capsys, "--seed", "2", "calibrate", "--pairs-out", str(tmp_path / "pairs.csv"))
    assert rc == 1 and cal["passed"] and cal["profile"] and "pairs" not in cal
    assert any("--pairs-out" in p and "No space left on device" in p for p in cal["problems"])
    assert "No space left on device" in err and "Traceback" not in err


def test_the_pairs_check_takes_what_the_writer_takes():
    """/dev/stdout (or a pipe) is written in place, and a link is followed: the check before the
    run must not refuse what the write after it does."""
    import os

    from ledloc_gui.commands._io import check_output_file

    check_output_file("/dev/null", "--pairs-out")
    if os.path.exists("/dev/stdout"):
        check_output_file("/dev/stdout", "--pairs-out")


def test_record_refuses_a_wait_of_more_than_a_day(capsys, tmp_path):
    with pytest.raises(SystemExit) as exc:
        main(["station", "record", "--frames", "2", "--every", "1e308", "--out", str(tmp_path / "rec")])
    assert exc.value.code == 2 and "more than a day" in capsys.readouterr().err
    assert not (tmp_path / "rec").exists()


def test_table_jobs_refuse_recorded_frames_and_one_image_again_is_no_spread(capsys, tmp_path):
    import cv2

    from ledloc_gui.hardware.sim.protocol_simgrbl import url_for
    from ledloc_gui.hardware.sim.station import SimStation

    st = SimStation("default", seed=2)
    img, _ = st.frame("fast")
    cv2.imwrite(str(tmp_path / "still.png"), img)
    base = ["station", "--camera", "folder", "--camera-options", f"path={tmp_path / 'still.png'}",
            "--port", url_for(st)]
    for action in ("position", "budget", "calibrate"):
        assert main(base + [action]) == 2
        err = capsys.readouterr().err
        assert "recorded frames, which do not follow the table: use a live camera" in err, action
        assert len(err.strip().splitlines()) == 1
    assert main(base + ["repeatability", "--frames", "3"]) == 2
    assert "one and the same recorded image: it shows no repeatability" in capsys.readouterr().err


def test_the_simulators_options_given_for_hardware_are_told_as_ignored():
    import argparse

    from ledloc_gui.commands.station import _not_for_this_station

    args = argparse.Namespace(baud=9600, camera_options="", preset="paper", seed=3)
    said = _not_for_this_station(args, sim=False)
    assert said == ["--preset is for the simulated station; a station on hardware does not use it",
                    "--seed is for the simulated station; a station on hardware does not use it"]
    assert _not_for_this_station(argparse.Namespace(baud=115200, camera_options="", preset="default", seed=0),
                                 sim=False) == []


def test_a_budget_of_zero_on_a_noise_free_station_is_told_not_saved(capsys):
    from ledloc_gui.core.settings import data_dir

    rc = main(["station", "--preset", "ideal", "budget", "--frames", "2", "--returns", "2"])
    out = capsys.readouterr()
    assert rc == 3 and "the error budget came out 0 µm" in out.err and "neither saved nor used" in out.err
    assert "(not used: 6 µm stays in force)" in out.out and "from now on" not in out.out
    rc, d, _ = run_json(capsys, "--preset", "ideal", "budget", "--frames", "2", "--returns", "2")
    assert rc == 3 and d["budget_used"] is False and d["budget_in_force_um"] == 6.0
    assert not list(data_dir().rglob("budget.json"))
    main(["station", "--preset", "ideal", "repeatability", "--frames", "2"])
    assert "damaged" not in capsys.readouterr().err


def test_results_say_the_budget_a_calibration_passed_by_and_whether_it_was_saved(capsys):
    assert main(["station", "--seed", "5", "calibrate", "--no-save"]) == 0
    capsys.readouterr()
    assert main(["results", "--kind", "calibration"]) == 0
    row = capsys.readouterr().out.splitlines()[1]
    assert "passed (±6.00 µm)" in row and "not saved" in row
    assert main(["results", "--json"]) == 0
    (run,) = json.loads(capsys.readouterr().out)
    assert run["ended"] >= run["started"] and "alpha_deg" in run["params"]
    assert run["summary"]["budget_um"] == 6.0 and run["summary"]["saved_profile"] is None
