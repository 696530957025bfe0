"""Recipes: shipped and custom, saved atomically, exported and imported; bad ones refused."""

import json

import pytest

from ledloc_gui.core.recipe_store import RecipeStore
from ledloc_gui.core.recipes import SHIPPED, Recipe


def test_shipped_recipes_are_always_there(tmp_path):
    store = RecipeStore(tmp_path / "recipes")
    assert {"25mil", "35mil"} <= set(store.names())
    assert store.get("35mil").chip_width_um == 889.0


def test_a_custom_recipe_is_created_used_exported_and_imported(tmp_path):
    store = RecipeStore(tmp_path / "a")
    r = Recipe("45mil blue", 1143.0, 1000.0, 1300.0, 1150.0, nominal_scale_um_per_px=12.0, exposure_ms=3.5)
    store.save(r)
    again = RecipeStore(tmp_path / "a")
    assert again.get("45mil blue") == r
    out = tmp_path / "export.json"
    again.export("45mil blue", out)
    other = RecipeStore(tmp_path / "b")
    assert other.import_file(out) == r
    with pytest.raises(ValueError, match="exists already"):
        other.import_file(out)
    assert other.import_file(out, replace=True) == r


@pytest.mark.parametrize("kw,needle", [
    (dict(chip_width_um=-5), "chip width above 0 and at most 50000 µm"),
    (dict(table_accuracy_um=float("nan")), "table accuracy 0 or more"),
    (dict(systematic_error_um=-1.0), "systematic error above 0"),
    (dict(exposure_ms=-5.0), "exposure above 0 and at most 10000 ms"),
    (dict(chip_width_um=99_000.0), "chip width above 0 and at most 50000 µm"),
    (dict(pitch_x_um=600.0), "pitch larger than the chip"),
    (dict(name="bad/name"), "a name: letters, digits"),
    (dict(nominal_scale_um_per_px=0), "lens scale above 0 and at most 1000 µm/px"),
])
def test_impossible_sizes_are_refused_with_what_is_wrong(kw, needle):
    base = dict(name="x", chip_width_um=635.0, chip_height_um=550.0, pitch_x_um=760.0, pitch_y_um=680.0)
    with pytest.raises(ValueError, match=needle):
        Recipe(**{**base, **kw})


def test_a_damaged_recipe_file_is_reported_and_nothing_else_is_lost(tmp_path):
    store = RecipeStore(tmp_path / "r")
    store.save(Recipe("good", 635.0, 550.0, 760.0, 680.0))
    bad = store.dir / "broken.json"
    bad.write_text('{"format": "ledloc-recipe", "version": 1, "recipe": {"name": "broken", "chip_')
    names = store.names()
    assert "good" in names and "broken" not in names
    assert "damaged" in store.problems[0] and bad.exists()
    (store.dir / "wrongtype.json").write_text(json.dumps({"format": "ledloc-recipe", "version": 1, "recipe": {
        "name": "wrongtype", "chip_width_um": "wide", "chip_height_um": 1, "pitch_x_um": 2, "pitch_y_um": 2}}))
    store.names()
    assert any("must be a number" in p for p in store.problems)


def test_importing_something_that_is_not_a_recipe_is_refused(tmp_path):
    f = tmp_path / "x.json"
    f.write_text(json.dumps({"format": "something else"}))
    with pytest.raises(ValueError, match="not a ledloc recipe file"):
        RecipeStore(tmp_path / "r").import_file(f)
    assert RecipeStore(tmp_path / "r").names() == list(SHIPPED)


def test_shipped_recipes_cannot_be_deleted_but_saved_ones_can(tmp_path):
    store = RecipeStore(tmp_path / "r")
    with pytest.raises(ValueError, match="shipped"):
        store.delete("25mil")
    store.save(Recipe("tmp", 635.0, 550.0, 760.0, 680.0))
    store.delete("tmp")
    assert "tmp" not in store.names()
