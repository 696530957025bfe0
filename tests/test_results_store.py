"""The results store keeps every run whole, reads it back, exports CSV, refuses bad input."""

import csv
import io
import threading

import pytest

from ledloc_gui.core.results import ChipRecord, ResultsStore, Run


def sample_run(kind="positioning", n=3, status="ok"):
    return Run(kind=kind, recipe="25mil", model="similarity", status=status,
               params={"alpha_deg": 2.78, "scale_um_per_px": 6.0},
               summary={"max_error_um": 4.2},
               chips=[ChipRecord(f"R1C{i}", u_px=10.0 * i, v_px=-5.0 * i, x_um=60.0 * i, y_um=-30.0 * i,
                                 err_x_um=0.1 * i, err_y_um=-0.2 * i, extra={"corrections": i}) for i in range(n)])


def test_a_run_round_trips_with_its_chips(tmp_path):
    store = ResultsStore(tmp_path / "results.sqlite")
    rid = store.record(sample_run())
    back = store.run(rid)
    assert back.kind == "positioning" and back.recipe == "25mil" and back.params["alpha_deg"] == 2.78
    assert [c.chip for c in back.chips] == ["R1C0", "R1C1", "R1C2"]
    assert back.chips[2].err_y_um == pytest.approx(-0.4) and back.chips[2].extra == {"corrections": 2}
    store.close()
    again = ResultsStore(tmp_path / "results.sqlite")
    assert again.run(rid).summary == {"max_error_um": 4.2}, "the store survives a restart"


def test_listing_filters_and_orders_newest_first(tmp_path):
    store = ResultsStore(tmp_path / "r.sqlite")
    a = store.record(sample_run("calibration"))
    b = store.record(sample_run("positioning", status="cancelled"))
    assert [r.id for r in store.runs()] == [b, a]
    assert [r.id for r in store.runs(kind="calibration")] == [a]
    assert store.runs(kind="positioning")[0].status == "cancelled"


def test_a_failing_write_leaves_nothing_half_written(tmp_path):
    store = ResultsStore(tmp_path / "r.sqlite")
    bad = sample_run()
    bad.chips.append(ChipRecord("broken", u_px="not a number"))
    with pytest.raises(ValueError):
        store.record(bad)
    assert store.runs() == []


def test_bad_kind_or_status_is_refused(tmp_path):
    store = ResultsStore(tmp_path / "r.sqlite")
    with pytest.raises(ValueError, match="unknown run kind"):
        store.record(sample_run(kind="lunch"))
    with pytest.raises(ValueError, match="unknown run status"):
        store.record(sample_run(status="meh"))


def test_csv_export_has_one_row_per_chip(tmp_path):
    store = ResultsStore(tmp_path / "r.sqlite")
    store.record(sample_run(n=2))
    store.record(sample_run(kind="verification", n=3))
    rows = list(csv.DictReader(io.StringIO(store.export_csv())))
    assert len(rows) == 5
    assert rows[-1]["kind"] == "verification" and float(rows[-1]["err_x_um"]) == pytest.approx(0.2)


def test_records_from_several_threads(tmp_path):
    store = ResultsStore(tmp_path / "r.sqlite")
    threads = [threading.Thread(target=lambda: [store.record(sample_run(n=2)) for _ in range(10)]) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(store.runs(limit=1000)) == 40


def test_one_damaged_run_keeps_the_rest_readable_and_nan_is_stored_as_null(tmp_path, monkeypatch, capsys):
    import json
    import sqlite3

    from ledloc_gui.cli import main

    monkeypatch.setenv("LEDLOC_DATA_DIR", str(tmp_path))
    store = ResultsStore(tmp_path / "results.sqlite")
    good = store.record(sample_run())
    odd = sample_run()
    odd.summary = {"max_error_um": float("nan"), "rms_um": float("inf")}
    nan_id = store.record(odd)
    bad = store.record(sample_run())
    store.close()
    db = sqlite3.connect(tmp_path / "results.sqlite")
    db.execute("UPDATE runs SET summary = '{not json' WHERE id = ?", (bad,))
    db.execute("UPDATE runs SET started = 1e300 WHERE id = ?", (good,))
    db.commit()
    db.close()
    store = ResultsStore(tmp_path / "results.sqlite")
    runs = {r.id: r for r in store.runs()}
    assert set(runs) == {good, nan_id, bad}, "every run is listed"
    assert runs[bad].summary == {} and "its stored figures are damaged" in runs[bad].note
    assert runs[nan_id].summary == {"max_error_um": None, "rms_um": None}
    assert runs[good].summary == {"max_error_um": 4.2} and runs[good].note == ""
    store.close()
    assert main(["results"]) == 0
    out = capsys.readouterr().out
    assert "its stored figures are damaged" in out and "damaged (1e+300)" in out
    assert main(["results", "--csv", "-"]) == 0, "the per-chip export takes the damaged rows too"
    assert "damaged (1e+300)" in capsys.readouterr().out
    assert main(["results", "--json"]) == 0
    listed = json.loads(capsys.readouterr().out, parse_constant=lambda c: pytest.fail(f"{c} in the JSON"))
    assert len(listed) == 3
