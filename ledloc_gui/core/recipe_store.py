"""Recipes on disk: the shipped chip types and the ones people add, one versioned JSON file
each in the user's data folder, written atomically; import and export to a file.

A damaged recipe file never hides the others and is never overwritten: it is reported,
and left where it is for someone to look at; a recipe saved under its name sets it aside
first (renamed beside it, as the settings file is).
"""

from __future__ import annotations

import json
import os
from pathlib import Path

from .files import aside_path, write_json_atomic
from .recipes import SHIPPED, Recipe
from .settings import data_dir

FORMAT = "ledloc-recipe"
VERSION = 1


def recipe_document(r: Recipe) -> dict:
    return {"format": FORMAT, "version": VERSION, "recipe": r.to_dict()}


def recipe_from_document(doc, where: str) -> Recipe:
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        raise ValueError(f"{where} is not a ledloc recipe file")
    if doc.get("version") != VERSION:
        raise ValueError(f"{where} is a recipe of version {doc.get('version')!r}; this ledloc reads version {VERSION}")
    try:
        return Recipe.from_dict(doc.get("recipe"))
    except ValueError as exc:
        raise ValueError(f"{where}: {exc}") from None


class RecipeExists(ValueError):
    """A recipe of that name is there already (import with replace to overwrite it)."""

    def __init__(self, name: str):
        super().__init__(f"a recipe named {name!r} exists already")
        self.name = name


class RecipeStore:
    def __init__(self, root: Path | None = None):
        self.dir = root or data_dir() / "recipes"
        self.problems: list[str] = []
        self.set_aside: list[tuple[Path, Path]] = []     # (damaged file, its new name) of the last save

    def _path(self, name: str) -> Path:
        return self.dir / f"{name}.json"

    def _read(self, path: Path) -> Recipe:
        try:
            doc = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError) as exc:
            raise ValueError(f"{path} cannot be read: {exc}") from None
        except json.JSONDecodeError as exc:
            raise ValueError(f"{path} is damaged (not valid JSON: {exc})") from None
        return recipe_from_document(doc, str(path))

    def all(self) -> dict[str, Recipe]:
        """Shipped recipes, overlaid by saved ones of the same name; damaged files go to problems."""
        out = dict(SHIPPED)
        self.problems = []
        if self.dir.exists():
            for p in sorted(self.dir.glob("*.json")):
                try:
                    r = self._read(p)
                except ValueError as exc:
                    self.problems.append(f"{exc}; it is left as it is and not used")
                    continue
                if r.name != p.stem:
                    self.problems.append(f"{p} holds the recipe {r.name!r}, not {p.stem!r}; it is not used")
                    continue
                out[r.name] = r
        return out

    def problems_of(self, name: str) -> list[str]:
        """The problems all() found with the file of this recipe (after a call of all())."""
        where = str(self._path(name))
        return [p for p in self.problems if p.startswith(where)]

    def names(self) -> list[str]:
        return list(self.all())

    def get(self, name: str) -> Recipe:
        recipes = self.all()
        if name not in recipes:
            raise KeyError(f"unknown recipe {name!r}; known: {', '.join(recipes)}")
        return recipes[name]

    def save(self, recipe: Recipe) -> Path:
        """Write the recipe's file; a damaged file of that name is set aside first (set_aside)."""
        self.dir.mkdir(parents=True, exist_ok=True)
        path = self._path(recipe.name)
        self.set_aside = []
        if path.exists():
            try:
                ok = self._read(path).name == recipe.name
            except ValueError:
                ok = False
            if not ok:
                aside = aside_path(path)
                os.replace(path, aside)
                self.set_aside.append((path, aside))
        write_json_atomic(path, recipe_document(recipe))
        return path

    def delete(self, name: str) -> None:
        if name in SHIPPED and not self._path(name).exists():
            raise ValueError(f"{name!r} is a shipped recipe; it cannot be deleted")
        try:
            self._path(name).unlink()
        except FileNotFoundError:
            raise KeyError(f"no saved recipe named {name!r}") from None

    def export(self, name: str, path: str | Path) -> None:
        write_json_atomic(path, recipe_document(self.get(name)))

    def import_file(self, path: str | Path, replace: bool = False) -> Recipe:
        """Read a recipe file and save it; an existing recipe of that name is kept unless replace."""
        r = self._read(Path(path))
        # by case too: on Windows and macOS, ABC.json is abc.json
        same = [n for n in self.all() if n.casefold() == r.name.casefold()]
        if same and not replace:
            raise RecipeExists(same[0])
        self.save(r)
        return r
