"""``ledloc results``: the runs in the results store, and their per-chip CSV."""

from __future__ import annotations

import json
import sqlite3
import sys

from . import NotKept, UserError, why_not_written
from ._io import name_text, not_used, output_path, positive_int, warn_ignored


def register(sub) -> None:
    from ..core.results import RUN_KINDS

    # the kinds the station writes ("verification" and "drift" are kept for reading older stores)
    RECORDED_KINDS = tuple(k for k in RUN_KINDS if k not in ("verification", "drift"))

    p = sub.add_parser("results", help="list recorded runs; export their chips as CSV",
                       description="The station records every calibration (with its verification), "
                                   "positioning run (S order, far chips), repeatability and budget run in a "
                                   "local SQLite database. This lists them, newest first, and writes the "
                                   "per-chip rows as CSV.")
    p.add_argument("--kind", choices=RECORDED_KINDS, help="only runs of this kind")
    p.add_argument("--recipe", type=name_text, metavar="NAME", help="only runs of this recipe")
    p.add_argument("--limit", type=positive_int, default=20, help="how many runs (default 20)")
    p.add_argument("--csv", type=output_path, metavar="FILE", help="write the per-chip rows of the listed runs to FILE ('-': stdout)")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=run)


def run(args) -> int:
    from ..core.files import plain_json, write_atomic
    from ..core.results import CSV_HEADER, local_time
    from ..core.settings import data_dir

    if args.csv and args.json:
        warn_ignored("results", not_used("json", "the listing", "--csv, whose rows go out as CSV,"))
    path = data_dir() / "results.sqlite"
    if not path.exists():
        # no run recorded yet is a valid answer: no runs (a script's first day must not fail)
        print(f"ledloc results: no runs recorded yet ({path} does not exist; `ledloc station ...` records them)",
              file=sys.stderr)
        runs, text = [], ",".join(CSV_HEADER) + "\n"
    else:
        runs, text = _read(path, args)
    if args.csv:
        if args.csv == "-":
            sys.stdout.write(text)
        else:
            try:
                write_atomic(args.csv, text.encode("utf-8"))
            except OSError as exc:
                raise NotKept(f"cannot write {args.csv!r}: {why_not_written(exc)}") from None
            print(f"{args.csv}: {text.count(chr(10)) - 1} chip rows from {len(runs)} runs", file=sys.stderr)
        return 0
    if args.json:
        json.dump(plain_json([{"id": r.id, "started": r.started, "ended": r.ended, "kind": r.kind, "recipe": r.recipe,
                               "model": r.model, "params": r.params, "status": r.status, "summary": r.summary,
                               "note": r.note} for r in runs]),
                  sys.stdout, indent=1)
        print()
        return 0
    if runs:
        print(f"{'run':>5}  {'started':<19}  {'kind':<13} {'recipe':<10} {'status':<9} {'model':<11}  figures")
    for r in runs:
        print(f"{r.id:5d}  {local_time(r.started):<19}  {r.kind:<13} {r.recipe:<10} {r.status:<9} {r.model or '':<11}  {_figures(r)}")
    if not runs:
        print("no runs match")
    return 0


def _read(path, args) -> tuple[list, str]:
    """The runs the options ask for, and their per-chip rows as CSV text when --csv is given."""
    from ..core.results import ResultsStore, ResultsStoreError

    try:
        store = ResultsStore(path, readonly=True)        # listing must work where recording cannot
        runs = store.runs(args.kind, args.recipe, args.limit)
        return runs, (store.export_csv([r.id for r in runs]) if args.csv else "")
    except ResultsStoreError as exc:
        raise UserError(str(exc)) from None
    except (sqlite3.Error, ValueError) as exc:      # ValueError: a run's JSON fields are damaged
        raise UserError(f"the results database {path} cannot be read ({exc}); move it aside and a new one "
                        "is started at the next run") from None


def _num(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _figures(r) -> str:
    """The run's headline figures, with their units, by kind (what its summary holds)."""
    s, out = r.summary, []
    if _num(s.get("centred")) and _num(s.get("chips")):
        out.append(f"centred {s['centred']} of {s['chips']}")
    if _num(s.get("max_axis_error_um")):
        out.append(f"max ±{s['max_axis_error_um']:.2f} µm on an axis")
    elif _num(s.get("max_error_um")):
        out.append(f"max {s['max_error_um']:.2f} µm")
    if "passed" in s:
        verdict = "passed" if s["passed"] else "FAILED the budget"
        if _num(s.get("budget_um")):          # what the verdict was judged by
            verdict += f" (±{s['budget_um']:.2f} µm)" if s["passed"] else f" of ±{s['budget_um']:.2f} µm"
        out.append(verdict)
    if r.kind == "calibration" and "saved_profile" in s:
        out.append("profile saved" if s["saved_profile"] else "not saved")
    if _num(s.get("systematic_error_um")):
        out.append(f"budget ±{s['systematic_error_um']:.2f} µm")
    if _num(s.get("sigma_um")):
        out.append(f"image σ {s['sigma_um']:.3f} µm")
    if isinstance(s.get("table"), dict) and _num(s["table"].get("sigma_um")):
        out.append(f"table σ {s['table']['sigma_um']:.3f} µm")
    if r.note:
        out.append(r.note if len(r.note) <= 70 else r.note[:69] + "…")
    return ", ".join(out)
