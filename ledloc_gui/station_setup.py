"""Putting a Station together from opened devices: the recipe, its profiles, the results store.

Shared by ``ledloc station`` and the desktop application so both run the same station.
"""

from __future__ import annotations

from .core.recipe_store import RecipeStore
from .core.recipes import SHIPPED, ProfileStore, Recipe
from .core.results import ResultsStore, ResultsStoreError
from .core.settings import data_dir
from .core.station.station import Station
from .hardware.devices import Devices
from .hardware.sim.clock import RealClock


def recipe_for(devices: Devices, name: str | None = None, problems: list[str] | None = None) -> Recipe:
    """The recipe by name, or the simulated wafer's chip type; on the simulated station the
    nominal scale and table accuracy come from its lens and table data sheets. problems: gets
    what is wrong with the recipe's own file (damaged: it is left as it is, and not used)."""
    st = devices.station
    if name:
        store = RecipeStore()
        try:
            recipe = store.get(name)
        except KeyError as exc:
            raise ValueError("; ".join([str(exc).strip('"')] + store.problems_of(name))) from None
        if problems is not None:
            problems += [f"{p}; the shipped {name} recipe is used instead" for p in store.problems_of(name)]
    else:
        recipe = SHIPPED.get(st.wafer.spec.chip.name, SHIPPED["25mil"]) if st is not None else SHIPPED["25mil"]
    # each simulated device's data sheet stands for the recipe's figure: the lens's scale for a
    # simulated camera (or a recording shown on the simulated station), the table's accuracy for
    # a simulated table; a real live camera or table keeps the recipe's
    live_real_camera = devices.camera_plugin != "sim" and getattr(devices.camera, "sees_table", True)
    if st is not None and not live_real_camera:
        recipe = recipe.with_(nominal_scale_um_per_px=st.config.camera.scale_um_per_px)
    if st is not None and devices.stage_plugin == "sim":
        recipe = recipe.with_(table_accuracy_um=st.config.table.accuracy_um)
    return recipe


def _sim_profiles(st, recipe: str) -> tuple[ProfileStore, list[str]]:
    """A simulated station keeps its own profiles (its camera is not the real one), and each
    wafer swap of it is another state of the station, with profiles of its own; and what kept
    the swapped one from those before the swap, if anything."""
    base = ProfileStore(recipe, data_dir() / "profiles" / f"sim-{st.preset_name}-{st.seed}")
    if not st.swaps:
        return base, []
    swapped = ProfileStore(recipe, data_dir() / "profiles" / f"sim-{st.preset_name}-{st.seed}-swap{st.swaps}")
    try:
        return swapped, swapped.follow(base)
    except OSError as exc:
        return swapped, [f"The folder {swapped.dir} for the swapped station could not be made "
                         f"({exc.strerror or exc}); it positions with the nominal scale."]


def build_station(devices: Devices, recipe_name: str | None = None, results: ResultsStore | None = None) -> Station:
    st = devices.station
    problems: list[str] = []
    recipe = recipe_for(devices, recipe_name, problems)
    if st is not None:
        profiles, swap_problems = _sim_profiles(st, recipe.name)
        problems += swap_problems
        clock = st.clock
        wd = None if st.camera.telecentric else st.camera.working_distance_um
    else:
        profiles, clock, wd = ProfileStore(recipe.name, data_dir() / "profiles"), RealClock(), None
    unrecorded = None
    if results is None:
        try:
            results = ResultsStore(data_dir() / "results.sqlite")
        except ResultsStoreError as exc:
            # the station still works; only its record of runs is missing until this is mended
            unrecorded = f"{str(exc)[0].upper()}{str(exc)[1:]}. Until then the runs are not recorded."
    station = Station(devices.camera, devices.stage, clock, recipe, profiles, results, working_distance_um=wd,
                      unrecorded=unrecorded)
    station.messages[:0] = problems
    return station
