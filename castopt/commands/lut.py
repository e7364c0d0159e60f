"""``castopt lut build|info|check|seal``: build, summarise, verify and seal lookup tables.

* ``castopt lut build SPEC --out FILE [--workers N] [--dask-scheduler ADDRESS | --dask-local N]
  [--resume] [--force]`` — SPEC is a name under ``lut/`` or a path; ``--set`` changes the spec
  (``table.*``, ``grid.*``, ``options.*``) or the problem file (any other key). The folder of
  FILE must exist: a typo in it is refused (exit 2) rather than created as a new directory tree
  (:func:`castopt.lut.build.build_table` itself still creates missing folders for a caller that
  means it).
* ``castopt lut info FILE`` — what the table holds and how it was made.
* ``castopt lut check FILE [--strict]`` — integrity; exits 1 on any problem found in the file,
  2 when there is no readable file to check.
* ``castopt lut seal FILE`` — migrate a complete schema-version-1 table that passes every check
  to version 2 (checksums and file seal; nothing is recomputed), see :mod:`castopt.lut.seal`.

``lut info``, ``lut check`` and ``lut seal`` read no problem file and reject ``--set``. A
:class:`TableError` (missing, foreign or damaged file, a table that would be overwritten, a
table another process is writing, a table that cannot be sealed) exits 2, see
:mod:`castopt.cli`.
"""

from __future__ import annotations

import argparse
import functools
import sys
from typing import Any

from castopt.params import parse_overrides


def register(sub: argparse._SubParsersAction, common: argparse.ArgumentParser) -> None:
    """Add the ``lut`` command and its sub-commands."""
    from castopt.cli import group_parser

    parser = sub.add_parser("lut", help="build, inspect and check lookup tables",
                            parents=[group_parser()])
    actions = parser.add_subparsers(dest="lut_action", metavar="ACTION")
    actions.required = True

    b = actions.add_parser("build", help="build (or --resume) a table from a spec",
                           parents=[common])
    b.add_argument("spec", metavar="SPEC", help="build spec: a name under lut/ or a TOML path")
    b.add_argument("--out", required=True, metavar="FILE", help="output HDF5 file")
    b.add_argument("--workers", type=int, default=1, metavar="N",
                   help="local worker processes (0: solve in this process; default 1)")
    dask = b.add_mutually_exclusive_group()
    dask.add_argument("--dask-scheduler", metavar="ADDRESS",
                      help="run on this dask.distributed scheduler (e.g. tcp://host:8786)")
    dask.add_argument("--dask-local", type=int, metavar="N",
                      help="run on a local Dask cluster of N worker processes (loopback)")
    b.add_argument("--resume", action="store_true", help="finish an interrupted build")
    b.add_argument("--force", action="store_true", help="overwrite an existing table")
    b.set_defaults(func=run_build, text=text_build)

    i = actions.add_parser("info", help="summarise a table", parents=[common])
    i.add_argument("file", metavar="FILE")
    i.add_argument("--allow-incomplete", action="store_true",
                   help="also summarise an unfinished build")
    i.set_defaults(func=run_info, accepts_set=False, text=text_info)

    c = actions.add_parser("check", help="verify a table (exit 1 on any problem)",
                           parents=[common])
    c.add_argument("file", metavar="FILE")
    c.add_argument("--strict", action="store_true", help="count failed points as problems")
    c.set_defaults(func=run_check, accepts_set=False, text=text_check)

    s = actions.add_parser("seal", help="add checksums to a complete version-1 table",
                           parents=[common])
    s.add_argument("file", metavar="FILE")
    s.set_defaults(func=run_seal, accepts_set=False, text=text_seal)


def run_build(args: argparse.Namespace) -> dict:
    """Build the table and return the build report."""
    from castopt.commands._progress import enabled
    from castopt.lut.build import build_table
    from castopt.lut.spec import load_spec

    check_out_folder(args.out)
    spec = load_spec(args.spec, parse_overrides(args.set))
    args.text = functools.partial(text_build, units={a.name: a.unit for a in spec.axes})
    report = build_table(spec, args.out, workers=args.workers,
                         dask_scheduler=args.dask_scheduler, dask_local=args.dask_local,
                         resume=args.resume, force=args.force, progress=enabled(args))
    out = report.as_dict()
    if out["failed"]:
        print(f"castopt: {out['n_failed']} of {out['n_points']} points failed (stored with "
              "their status, never interpolated)", file=sys.stderr)
    return out


def check_out_folder(out: str) -> None:
    """Refuse an ``--out`` whose folder does not exist (or is not a folder), naming it."""
    from pathlib import Path

    from castopt.errors import ParameterError

    if not str(out).strip():
        return  # the build's own path check names an empty path
    folder = Path(out).parent
    if not folder.exists():
        raise ParameterError("--out", f"{folder} (the folder of {out}) does not exist; create "
                             "it first")
    if not folder.is_dir():
        raise ParameterError("--out", f"{out}: {folder} is not a directory")


def run_info(args: argparse.Namespace) -> dict:
    """Summarise a table."""
    from castopt.lut.table import LookupTable

    return LookupTable.load(args.file, allow_incomplete=args.allow_incomplete).summary()


def run_check(args: argparse.Namespace) -> tuple[dict, int, str | None]:
    """Check a table; exit code 1 when any problem is found."""
    from castopt.commands._util import input_file
    from castopt.lut.table import check_table

    input_file(args.file)  # no file to check is bad input (2); a damaged one is a finding (1)
    report = check_table(args.file, strict=args.strict)
    if report.get("failed"):
        args.text = functools.partial(text_check, units=_axis_units(args.file))
    if report["ok"]:
        return report, 0, None
    problems = report.get("problems") or ["not ok"]
    more = f" (+{len(problems) - 1} more)" if len(problems) > 1 else ""
    return report, 1, f"{args.file}: {problems[0]}{more}"


def run_seal(args: argparse.Namespace) -> dict:
    """Seal (migrate) a table and return the seal report."""
    from castopt.commands._util import input_file
    from castopt.lut.build import default_command
    from castopt.lut.seal import seal_table

    input_file(args.file)
    return seal_table(args.file, command=default_command())


def _axis_units(path: str) -> dict[str, str]:
    """``{axis: unit}`` of the table at ``path`` (empty when it cannot be read)."""
    from castopt.errors import TableError
    from castopt.lut.table import LookupTable

    try:
        return {a.name: a.unit for a in LookupTable.load(path, allow_incomplete=True).axes}
    except (TableError, OSError, KeyError, ValueError):
        return {}


def _point(point: dict[str, Any], units: dict[str, str]) -> str:
    """``x0 = 0 m, v0 = 0 m/s``: a grid point with the units of its axes."""
    from castopt.commands._text import fmt

    return ", ".join(f"{k} = {fmt(v)}{' ' + units[k] if units.get(k) else ''}"
                     for k, v in point.items())


def _failed(out: dict[str, Any], failed: list[dict[str, Any]], n_failed: int,
            units: dict[str, str]) -> None:
    """The failed points of a report as a table (the first few)."""
    from castopt.commands._text import Table, first

    if failed:
        shown, note = first(failed, 5 if n_failed > 5 else n_failed)
        more = f" (first {len(shown)} of {n_failed})" if n_failed > len(shown) else note
        out[f"failed points, by grid point{more}"] = Table(
            ("index", "grid point", "status"),
            [(f["index"], _point(f["point"], units), f["status"]) for f in shown])


def text_build(r: dict[str, Any], verbose: bool = False,
               units: dict[str, str] | None = None) -> dict[str, Any]:
    """The human-readable build report: the table, its points and the time taken."""
    out: dict[str, Any] = {"table": r["out"], "complete": r["complete"],
                           "points": r["n_points"], "solved now": r["solved_points"],
                           "reused (resumed or unchanged)": r["reused_points"],
                           "failed points (stored with their status)": r["n_failed"],
                           "time [s]": r["seconds"],
                           "rate [points/s]": r["points_per_second"]}
    _failed(out, r.get("failed") or [], r["n_failed"], units or {})
    if verbose:
        out["points done"] = r["n_done"]
        out["executor"] = r["executor"]
        out["digest"] = r["digest"]
        if r.get("discarded"):
            out["discarded journal files"] = r["discarded"]
    return out


def text_info(r: dict[str, Any], verbose: bool = False) -> dict[str, Any]:
    """The human-readable summary of a table: problem, grid, points, when and how made."""
    from castopt.commands._text import Table

    counts = r.get("status_counts") or {}
    out: dict[str, Any] = {
        "path": r["path"], "problem": r["problem"], "complete": r["complete"],
        "grid": Table(("axis", "points", "from", "to", "unit"),
                      [(g["axis"], g["n"], g["min"], g["max"], g["unit"] or "-")
                       for g in r["grid"]]),
        "points": r["n_points"],
        "failed points": (f"{r['n_failed']} ("
                          + ", ".join(f"{k} {v}" for k, v in counts.items() if k != "success")
                          + ")") if r["n_failed"] else 0,
        "created": r["created"], "file size [kB]": r["file_bytes"] / 1e3}
    if verbose:
        out["spec"] = r["spec"]
        out["adapter"] = r["adapter"]
        out["digest"] = r["digest"]
        out["problem digest"] = r["problem_digest"]
        out["command"] = r["command"]
        if r.get("resumed_by"):
            out["resumed by"] = r["resumed_by"]
        out["versions"] = {k.removesuffix("_version"): v for k, v in r["versions"].items()}
        out["fields (shape per point)"] = Table(
            ("field", "shape", "interpolated"),
            [(k, "x".join(str(n) for n in v) or "scalar", k in r["interpolated_fields"])
             for k, v in r["fields"].items()])
    return out


def text_check(r: dict[str, Any], verbose: bool = False,
               units: dict[str, str] | None = None) -> dict[str, Any]:
    """The human-readable integrity report: ok or the problems found, and the failed points."""
    out: dict[str, Any] = {"ok": r["ok"], "path": r["path"]}
    for key, name in (("problem", "problem"), ("n_points", "points"),
                      ("n_failed", "failed points")):
        if key in r:
            out[name] = r[key]
    problems = r.get("problems") or []
    out["problems found"] = "\n".join(problems) if len(problems) > 1 else (
        problems[0] if problems else "none")
    _failed(out, r.get("failed") or [], int(r.get("n_failed") or 0), units or {})
    if verbose and "digest" in r:
        out["digest"] = r["digest"]
    return out


def text_seal(r: dict[str, Any], verbose: bool = False) -> dict[str, Any]:
    """The human-readable seal report: what was done to the table."""
    out: dict[str, Any] = {"path": r["path"], "action": r["action"],
                           "schema version": r["schema_version"]}
    if "from_version" in r:
        out["from schema version"] = r["from_version"]
        out["points"] = r["n_points"]
        out["failed points"] = r["n_failed"]
        out["checksummed items"] = r["items"]
        out["file size before, after [kB]"] = [r["bytes_before"] / 1e3, r["bytes_after"] / 1e3]
    if verbose:
        out["digest"] = r["digest"]
    return out
