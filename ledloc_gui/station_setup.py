"""Putting a Station together from opened devices: the recipe, its profiles, the results store.

Shared by ``ledloc station`` and the desktop application so both run the same station.
"""

from __future__ import annotations

import json
from pathlib import Path

from .core.recipe_store import RecipeStore
from .core.files import write_atomic, write_json_atomic
from .core.recipes import SHIPPED, ProfileStore, Recipe
from .core.results import ResultsStore
from .core.settings import data_dir
from .core.station.station import Station
from .hardware.devices import Devices
from .hardware.sim.clock import RealClock


def recipe_for(devices: Devices, name: str | None = None) -> Recipe:
    """The recipe by name, or the simulated wafer's chip type; on the simulated station the
    nominal scale and table accuracy come from its lens and table data sheets."""
    st = devices.station
    if name:
        try:
            recipe = RecipeStore().get(name)
        except KeyError as exc:
            raise ValueError(str(exc).strip('"')) from None
    else:
        recipe = SHIPPED.get(st.wafer.spec.chip.name, SHIPPED["25mil"]) if st is not None else SHIPPED["25mil"]
    if st is not None:
        recipe = recipe.with_(nominal_scale_um_per_px=st.config.camera.scale_um_per_px,
                              table_accuracy_um=st.config.table.accuracy_um)
    return recipe


def _inherit(src: ProfileStore, dst: ProfileStore) -> None:
    """Give dst src's active profile and budget, unless dst has its own (calibrated or measured
    since): a swapped wafer starts from the calibration the station had before the swap."""
    def own(path: Path) -> bool:
        try:
            return "inherited_from" not in json.loads(path.read_text())
        except (OSError, ValueError, TypeError):
            return False
    active = src.active_file()
    dst.dir.mkdir(parents=True, exist_ok=True)
    if active is not None and not own(dst.active_path):
        write_atomic(dst.dir / active.name, active.read_bytes())
        write_json_atomic(dst.active_path, {"active": active.name, "inherited_from": str(src.dir)})
    if src.budget_path.exists() and not own(dst.budget_path):
        try:
            budget = json.loads(src.budget_path.read_text())
        except (OSError, ValueError):
            return
        if isinstance(budget, dict):
            write_json_atomic(dst.budget_path, {**budget, "inherited_from": str(src.dir)})


def _sim_profiles(st, recipe: str) -> tuple[ProfileStore, str]:
    """A simulated station keeps its own profiles (its camera is not the real one), and each
    wafer swap of it is another state of the station, with profiles of its own. And what kept
    the swapped one from the profile before the swap, if anything."""
    base = ProfileStore(recipe, data_dir() / "profiles" / f"sim-{st.preset_name}-{st.seed}")
    if not st.swaps:
        return base, ""
    swapped = ProfileStore(recipe, data_dir() / "profiles" / f"sim-{st.preset_name}-{st.seed}-swap{st.swaps}")
    try:
        _inherit(base, swapped)
    except OSError as exc:
        return swapped, (f"The profile from before the wafer swap could not be copied to {swapped.dir} "
                         f"({exc.strerror or exc}); the swapped station starts without it.")
    return swapped, ""


def build_station(devices: Devices, recipe_name: str | None = None, results: ResultsStore | None = None) -> Station:
    st = devices.station
    recipe = recipe_for(devices, recipe_name)
    problem = ""
    if st is not None:
        profiles, problem = _sim_profiles(st, recipe.name)
        clock = st.clock
        wd = None if st.camera.telecentric else st.camera.working_distance_um
    else:
        profiles, clock, wd = ProfileStore(recipe.name, data_dir() / "profiles"), RealClock(), None
    if results is None:
        results = ResultsStore(data_dir() / "results.sqlite")
    station = Station(devices.camera, devices.stage, clock, recipe, profiles, results, working_distance_um=wd)
    if problem:
        station.messages.insert(0, problem)
    return station
