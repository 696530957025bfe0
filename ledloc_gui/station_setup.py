"""Putting a Station together from opened devices: the recipe, its profiles, the results store.

Shared by ``ledloc station`` and the desktop application so both run the same station.
"""

from __future__ import annotations

from .core.recipe_store import RecipeStore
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


def build_station(devices: Devices, recipe_name: str | None = None, results: ResultsStore | None = None) -> Station:
    st = devices.station
    recipe = recipe_for(devices, recipe_name)
    if st is not None:
        # a simulated station keeps its own profiles: its camera is not the real one
        root = data_dir() / "profiles" / f"sim-{st.preset_name}-{st.seed}"
        clock = st.clock
        wd = None if st.camera.telecentric else st.camera.working_distance_um
    else:
        root, clock, wd = data_dir() / "profiles", RealClock(), None
    if results is None:
        results = ResultsStore(data_dir() / "results.sqlite")
    return Station(devices.camera, devices.stage, clock, recipe, ProfileStore(recipe.name, root), results,
                   working_distance_um=wd)
