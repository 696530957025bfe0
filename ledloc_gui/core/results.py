"""The results store: every calibration and positioning run, in a local SQLite database.

One row per run (time, kind, recipe, model, parameters, summary) and one row per chip
(its pixel offset, the table position and the error). A run is written in one
transaction, so an interrupted run leaves either nothing or a run marked as it ended
(``status`` is "ok", "cancelled" or "failed"), never half of one.
"""

from __future__ import annotations

import csv
import io
import json
import sqlite3
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable

from .files import plain_json

SCHEMA_VERSION = 1

_SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS runs (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    started REAL NOT NULL,
    ended REAL NOT NULL,
    kind TEXT NOT NULL,
    recipe TEXT NOT NULL,
    model TEXT,
    status TEXT NOT NULL,
    params TEXT NOT NULL,
    summary TEXT NOT NULL,
    note TEXT NOT NULL DEFAULT ''
);
CREATE TABLE IF NOT EXISTS chips (
    run_id INTEGER NOT NULL REFERENCES runs(id) ON DELETE CASCADE,
    seq INTEGER NOT NULL,
    chip TEXT NOT NULL,
    u_px REAL, v_px REAL,
    x_um REAL, y_um REAL,
    err_x_um REAL, err_y_um REAL,
    extra TEXT NOT NULL DEFAULT '{}',
    PRIMARY KEY (run_id, seq)
);
CREATE INDEX IF NOT EXISTS runs_by_time ON runs(started);
"""

CHIP_COLUMNS = ("seq", "chip", "u_px", "v_px", "x_um", "y_um", "err_x_um", "err_y_um")
RUN_KINDS = ("calibration", "verification", "positioning", "repeatability", "budget", "drift")
RUN_STATUS = ("ok", "cancelled", "failed")


@dataclass
class ChipRecord:
    chip: str
    u_px: float | None = None
    v_px: float | None = None
    x_um: float | None = None
    y_um: float | None = None
    err_x_um: float | None = None
    err_y_um: float | None = None
    extra: dict[str, Any] = field(default_factory=dict)


@dataclass
class Run:
    kind: str
    recipe: str
    model: str | None = None
    params: dict[str, Any] = field(default_factory=dict)
    summary: dict[str, Any] = field(default_factory=dict)
    chips: list[ChipRecord] = field(default_factory=list)
    status: str = "ok"
    note: str = ""
    started: float = field(default_factory=time.time)
    ended: float | None = None
    id: int | None = None


def _make_folder(folder: Path) -> None:
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except (FileExistsError, NotADirectoryError):
        raise ResultsStoreError(f"the results database cannot be kept in {folder}: a file of that name (or of "
                                "a folder above it) is in the way; move it aside") from None


def _cannot_open(path: Path, exc: Exception) -> str:
    why = getattr(exc, "strerror", None) or str(exc)
    if isinstance(exc, sqlite3.DatabaseError) and not isinstance(exc, sqlite3.OperationalError):
        return (f"the results database {path} is damaged ({why}); move it aside (a copy may still be read "
                "with sqlite3) and a new one is started in its place")
    return (f"the results database {path} cannot be opened ({why}); check that it and its folder "
            f"{path.parent} can be read and written")


def _f(v):
    return None if v is None else float(v)


_CANNOT_OPEN = (getattr(sqlite3, "SQLITE_CANTOPEN", 14), getattr(sqlite3, "SQLITE_READONLY", 8))


def local_time(t, fmt: str = "%Y-%m-%d %H:%M:%S") -> str:
    """A stored moment as local date and time; a damaged one (out of range, not a number) as such."""
    try:
        return time.strftime(fmt, time.localtime(t))
    except (OverflowError, OSError, ValueError, TypeError):
        return f"damaged ({t!r:.12})"


def _dumps(d) -> str:
    """JSON of a run's fields; a non-finite number is stored as null (JSON has no NaN)."""
    return json.dumps(plain_json(d))


def _loads(text) -> tuple[dict, bool]:
    """A stored JSON field, and whether it could be read (a damaged one is an empty dict)."""
    try:
        v = json.loads(text)
    except (TypeError, ValueError):
        return {}, False
    return (v, True) if isinstance(v, dict) else ({}, False)


def _run_of(r) -> "Run":
    """A run from its row; a row whose figures are damaged is kept, said to be so: one bad row
    must not hide the rest of the history."""
    (params, ok_p), (summary, ok_s) = _loads(r[7]), _loads(r[8])
    note = r[9] if ok_p and ok_s else ((r[9] + "; ") if r[9] else "") + "its stored figures are damaged"
    return Run(kind=r[3], recipe=r[4], model=r[5], status=r[6], params=params, summary=summary, note=note,
               started=r[1], ended=r[2], id=r[0])


CSV_HEADER = ("run_id", "started", "kind", "recipe", "model", "status", *CHIP_COLUMNS)   # export_csv's first row


class ResultsStoreError(ValueError):
    """The results database cannot be opened: says which file, why, and what to do."""


class ResultsStore:
    """Thread-safe: one connection guarded by a lock (workers record, the GUI reads).

    readonly: open an existing database for reading only (listing and export), which works
    where the file or its folder cannot be written."""

    def __init__(self, path: str | Path, readonly: bool = False):
        self.path = Path(path)
        self._empty = False                  # read-only on a database never written: no runs
        memory = str(path) == ":memory:"
        self._lock = threading.Lock()
        try:
            if readonly:
                row = self._open_readonly()
            else:
                if not memory:
                    _make_folder(self.path.parent)
                self._db = sqlite3.connect(str(path), check_same_thread=False, isolation_level=None)
                self._db.execute("PRAGMA foreign_keys = ON")
                self._db.execute("PRAGMA journal_mode = MEMORY" if memory else "PRAGMA journal_mode = WAL")
                with self._lock:
                    self._db.executescript(_SCHEMA)
                    row = self._db.execute("SELECT value FROM meta WHERE key = 'schema'").fetchone()
                    if row is None:
                        self._db.execute("INSERT INTO meta VALUES ('schema', ?)", (str(SCHEMA_VERSION),))
        except (sqlite3.Error, OSError) as exc:
            raise ResultsStoreError(_cannot_open(self.path, exc)) from None
        if row is not None and int(row[0]) > SCHEMA_VERSION:
            raise ResultsStoreError(f"the results database {self.path} was written by a newer ledloc "
                                    f"(schema {row[0]}); open it with that version")

    def _open_readonly(self):
        uri = self.path.resolve().as_uri()
        self._db = sqlite3.connect(f"{uri}?mode=ro", uri=True, check_same_thread=False, isolation_level=None)
        try:
            return self._schema_row()
        except sqlite3.OperationalError as exc:
            if (getattr(exc, "sqlite_errorcode", 0) & 0xFF) not in _CANNOT_OPEN:      # primary code
                raise
            # a write-ahead-log database in a folder that cannot be written: its shared-memory
            # file cannot be made, and nobody can be writing it either, so read it as it lies
            self._db.close()
            self._db = sqlite3.connect(f"{uri}?immutable=1", uri=True, check_same_thread=False,
                                       isolation_level=None)
            return self._schema_row()

    def _schema_row(self):
        """The schema's row; none, and no runs, for a database never written (an empty file)."""
        tables = {r[0] for r in self._db.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
        if not {"meta", "runs", "chips"} <= tables:
            self._empty = True
            return None
        return self._db.execute("SELECT value FROM meta WHERE key = 'schema'").fetchone()

    def close(self) -> None:
        with self._lock:
            self._db.close()

    def record(self, run: Run) -> int:
        """Write a whole run in one transaction; returns its id."""
        if run.kind not in RUN_KINDS:
            raise ValueError(f"unknown run kind {run.kind!r}; expected one of: {', '.join(RUN_KINDS)}")
        if run.status not in RUN_STATUS:
            raise ValueError(f"unknown run status {run.status!r}; expected one of: {', '.join(RUN_STATUS)}")
        ended = run.ended if run.ended is not None else time.time()
        with self._lock:
            cur = self._db.cursor()
            cur.execute("BEGIN")
            try:
                cur.execute("INSERT INTO runs (started, ended, kind, recipe, model, status, params, summary, note)"
                            " VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
                            (run.started, ended, run.kind, run.recipe, run.model, run.status,
                             _dumps(run.params), _dumps(run.summary), run.note))
                rid = int(cur.lastrowid)
                cur.executemany(
                    "INSERT INTO chips VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                    [(rid, i, c.chip, _f(c.u_px), _f(c.v_px), _f(c.x_um), _f(c.y_um), _f(c.err_x_um),
                      _f(c.err_y_um), _dumps(c.extra)) for i, c in enumerate(run.chips)])
                cur.execute("COMMIT")
            except BaseException:
                cur.execute("ROLLBACK")
                raise
        run.id, run.ended = rid, ended
        return rid

    def runs(self, kind: str | None = None, recipe: str | None = None, limit: int = 100) -> list[Run]:
        if self._empty:
            return []
        q = "SELECT id, started, ended, kind, recipe, model, status, params, summary, note FROM runs"
        where, args = [], []
        if kind:
            where.append("kind = ?")
            args.append(kind)
        if recipe:
            where.append("recipe = ?")
            args.append(recipe)
        if where:
            q += " WHERE " + " AND ".join(where)
        q += " ORDER BY started DESC, id DESC LIMIT ?"
        args.append(int(limit))
        with self._lock:
            rows = self._db.execute(q, args).fetchall()
        return [_run_of(r) for r in rows]

    def run(self, run_id: int) -> Run:
        with self._lock:
            r = self._db.execute("SELECT id, started, ended, kind, recipe, model, status, params, summary, note"
                                 " FROM runs WHERE id = ?", (run_id,)).fetchone()
            if r is None:
                raise KeyError(f"no run with id {run_id}")
            chips = self._db.execute("SELECT chip, u_px, v_px, x_um, y_um, err_x_um, err_y_um, extra FROM chips"
                                     " WHERE run_id = ? ORDER BY seq", (run_id,)).fetchall()
        run = _run_of(r)
        run.chips = [ChipRecord(c[0], *c[1:7], extra=_loads(c[7])[0]) for c in chips]
        return run

    def export_csv(self, run_ids: Iterable[int] | None = None) -> str:
        """Per-chip rows of the given runs (all runs when None) as CSV text."""
        ids = list(run_ids) if run_ids is not None else [r.id for r in self.runs(limit=1_000_000)]
        out = io.StringIO()
        w = csv.writer(out, lineterminator="\n")
        w.writerow(CSV_HEADER)
        for rid in sorted(ids):
            run = self.run(rid)
            stamp = local_time(run.started, "%Y-%m-%dT%H:%M:%S")
            for i, c in enumerate(run.chips):
                w.writerow([rid, stamp, run.kind, run.recipe, run.model or "", run.status, i, c.chip,
                            *("" if v is None else f"{v:.6g}" for v in
                              (c.u_px, c.v_px, c.x_um, c.y_um, c.err_x_um, c.err_y_um))])
        return out.getvalue()
