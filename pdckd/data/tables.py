"""Read one table of a recording — CSV, MATLAB ``table`` in a ``.mat`` file, or OpenSim ``.sto``/``.mot``
— as named float64 (and text) columns.

Every loader of real data (the Camargo release, any layout described by a column map) reads its
tables through :func:`read_table`, so the same cells give the same arrays whatever the file format,
and every problem is a ``DataError`` naming the file and the column (and the line where there is
one). Empty cells and ``NaN`` read as NaN: a missing value stays missing (cycles touching it are
dropped and counted later); anything else non-numeric in a numeric column is an error.

Formats:

- ``.csv``: a header line, then comma-separated rows (MATLAB ``writetable`` output; a BOM is fine).
- ``.mat``: the release format of the Camargo et al. 2021 dataset, one MATLAB ``table`` per file,
  which scipy cannot read (it is an opaque MCOS object). Read with mat-io (PyPI ``mat-io``, the
  ``[import]`` extra), which returns the table as a pandas DataFrame. The table is the variable
  named ``variable`` (Camargo: ``data``), else the file's only table variable.
- ``.sto`` / ``.mot``: OpenSim storage files (inverse-dynamics moments, kinematics, external
  loads). A header of ``key=value`` lines (``version``, ``nRows``, ``nColumns``, ``inDegrees``, ...)
  closed by ``endheader``, then one line of tab-separated column names and whitespace-separated
  rows. ``nRows``/``nColumns`` are checked against the data when present; ``inDegrees`` must be
  ``yes`` or ``no`` and is returned in :attr:`Table.meta`.
"""

from __future__ import annotations

import csv
import os
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np

from pdckd.errors import DataError

#: file suffixes read_table understands (lower case)
SUFFIXES = (".csv", ".mat", ".sto", ".mot")


@dataclass(frozen=True)
class Table:
    """Columns read from one file: ``columns[name]`` is float64 (numeric) or str (text), all (n,)."""

    path: Path
    columns: dict[str, np.ndarray]
    meta: dict[str, str] = field(default_factory=dict)  # OpenSim header keys (lower case), else empty

    def __getitem__(self, name: str) -> np.ndarray:
        return self.columns[name]


def read_table(path: str | os.PathLike, numeric: Sequence[str], text: Sequence[str] = (), *,
               variable: str | None = None) -> Table:
    """Read the named columns of one table file (format from its suffix; module docstring).

    Args:
        path: a ``.csv``, ``.mat``, ``.sto`` or ``.mot`` file.
        numeric: columns returned as float64 (empty cells -> NaN).
        text: columns returned as str arrays (CSV and .mat only).
        variable: for ``.mat``, the name of the table variable (default: the only table in the file).
    Raises:
        DataError: missing file or column (named, with the columns present), a non-numeric cell
            (file, column, line), an empty table, an unreadable or malformed file.
    """
    path = Path(path)
    if not path.is_file():
        raise DataError(f"{path}: file not found")
    suffix = path.suffix.lower()
    if suffix == ".csv":
        return Table(path, read_csv(path, numeric, text))
    if suffix == ".mat":
        return Table(path, _read_mat(path, numeric, text, variable))
    if suffix in (".sto", ".mot"):
        if text:
            raise DataError(f"{path}: OpenSim storage files hold numbers only; cannot read text column(s) {list(text)}")
        return _read_sto(path, numeric)
    raise DataError(f"{path}: unknown table format {path.suffix!r}; expected one of {', '.join(SUFFIXES)}")


def match_column(path: Path, header: Sequence[str], name: str) -> int:
    """Index of column ``name``: exact first, then ignoring case and surrounding whitespace."""
    header = list(header)
    if name in header:
        if header.count(name) > 1:
            raise DataError(f"{path}: column {name!r} appears {header.count(name)} times")
        return header.index(name)
    hits = [i for i, h in enumerate(header) if h.strip().lower() == name.lower()]
    if len(hits) == 1:
        return hits[0]
    if len(hits) > 1:
        raise DataError(f"{path}: column {name!r} is ambiguous: {[header[i] for i in hits]}")
    shown = ", ".join(header[:40]) + (" ..." if len(header) > 40 else "")
    raise DataError(f"{path}: missing column {name!r} (columns present: {shown})")


def _to_float(path: Path, name: str, cells: np.ndarray, first_line: int) -> np.ndarray:
    """str/object cells -> float64; empty -> NaN; anything else non-numeric names file, column, line."""
    col = np.array([("" if v is None else str(v)).strip() for v in cells], dtype=object)
    col[(col == "") | (col == "<NA>")] = "nan"
    try:
        return col.astype(np.float64)
    except ValueError:
        for i, v in enumerate(col):
            try:
                float(v)
            except ValueError:
                raise DataError(f"{path}: column {name!r}, line {i + first_line}: not a number: {v!r}") from None
        raise  # unreachable: astype failed, so some cell must fail float()


def read_csv(path: Path, numeric: Sequence[str], text: Sequence[str] = ()) -> dict[str, np.ndarray]:
    """Read the named columns of a CSV export: float64 arrays for ``numeric``, str arrays for ``text``.

    All-numeric tables go through numpy's C parser; anything it refuses is re-read with the csv
    module, which finds and names the offending line.
    """
    if not path.is_file():
        raise DataError(f"{path}: file not found")
    try:
        with open(path, newline="", encoding="utf-8-sig") as f:  # -sig: exporters often write a BOM
            header = next(csv.reader(f), None)
    except (OSError, UnicodeDecodeError, csv.Error) as e:
        raise DataError(f"{path}: cannot read CSV: {e}") from e
    if header is None:
        raise DataError(f"{path}: empty file (no header line)")
    header = [h.strip() for h in header]
    cols = {name: match_column(path, header, name) for name in (*numeric, *text)}
    if not text:
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # "input contained no data": reported below instead
                arr = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2, comments=None, quotechar='"',
                                 encoding="utf-8-sig", dtype=np.float64)
            if arr.shape[0] > 0 and arr.shape[1] == len(header):
                return {name: arr[:, j].copy() for name, j in cols.items()}
        except ValueError:
            pass  # the slow path below says precisely what is wrong
    try:
        with open(path, newline="", encoding="utf-8-sig") as f:
            reader = csv.reader(f)
            next(reader)
            rows = [r for r in reader if r and (len(r) > 1 or r[0].strip())]  # skip blank lines
    except (OSError, UnicodeDecodeError, csv.Error) as e:
        raise DataError(f"{path}: cannot read CSV: {e}") from e
    if not rows:
        raise DataError(f"{path}: no data rows (empty trial)")
    width = len(header)
    for i, r in enumerate(rows):
        if len(r) != width:
            raise DataError(f"{path}: line {i + 2} has {len(r)} fields, header has {width}")
    out: dict[str, np.ndarray] = {}
    for name in numeric:
        out[name] = _to_float(path, name, np.array([r[cols[name]] for r in rows], dtype=object), 2)
    for name in text:
        out[name] = np.array([r[cols[name]].strip() for r in rows])
    return out


def _mat_table(path: Path, variable: str | None):
    """The pandas DataFrame of the file's MATLAB table (mat-io)."""
    try:
        from matio import load_from_mat, whosmat
    except ImportError as e:  # the [import] extra; say how to get it rather than a bare ImportError
        raise DataError(f"{path}: reading MATLAB tables needs mat-io: pip install 'pdckd[import]' ({e})") from e
    try:
        names = whosmat(str(path))
    except Exception as e:  # mat-io raises plain exceptions of several kinds on a foreign/corrupt file
        raise DataError(f"{path}: not a readable MAT-file: {type(e).__name__}: {e}") from e
    tables = [n for n, (_, cls) in names.items() if cls in ("table", "timetable")]
    if variable is not None and variable in names:
        pick = variable
    elif len(tables) == 1:
        pick = tables[0]
    else:
        want = f"variable {variable!r} or exactly one table" if variable else "exactly one table variable"
        raise DataError(f"{path}: expected {want}; the file holds {dict((n, c) for n, (_, c) in names.items())}")
    try:
        df = load_from_mat(str(path), variable_names=[pick])[pick]
    except Exception as e:
        raise DataError(f"{path}: cannot read MATLAB variable {pick!r}: {type(e).__name__}: {e}") from e
    if not hasattr(df, "columns"):
        raise DataError(f"{path}: variable {pick!r} is a {type(df).__name__}, not a MATLAB table")
    return df


def _read_mat(path: Path, numeric: Sequence[str], text: Sequence[str], variable: str | None) -> dict[str, np.ndarray]:
    df = _mat_table(path, variable)
    header = [str(c).strip() for c in df.columns]
    if len(df) == 0:
        raise DataError(f"{path}: no data rows (empty trial)")
    out: dict[str, np.ndarray] = {}
    for name in numeric:
        j = match_column(path, header, name)
        col = df.iloc[:, j]
        values = col.to_numpy()
        if values.ndim != 1:
            raise DataError(f"{path}: column {name!r} holds {values.shape[1:]} values per row; expected one")
        if np.issubdtype(values.dtype, np.number) or values.dtype == bool:
            out[name] = values.astype(np.float64)
        else:  # cells stored as text/objects: same rule as CSV (line numbers count the header as line 1)
            out[name] = _to_float(path, name, values.astype(object), 2)
    for name in text:
        j = match_column(path, header, name)
        out[name] = np.array([("" if v is None or v != v else str(v)).strip() for v in df.iloc[:, j].to_numpy()])
    return out


def _read_sto(path: Path, numeric: Sequence[str]) -> Table:
    try:
        lines = path.read_text(encoding="utf-8-sig").splitlines()
    except (OSError, UnicodeDecodeError) as e:
        raise DataError(f"{path}: cannot read OpenSim storage file: {e}") from e
    try:
        end = next(i for i, ln in enumerate(lines) if ln.strip().lower() == "endheader")
    except StopIteration:
        raise DataError(f"{path}: no 'endheader' line: not an OpenSim .sto/.mot file") from None
    meta: dict[str, str] = {}
    for ln in lines[:end]:
        if "=" in ln:
            k, v = ln.split("=", 1)
            meta[k.strip().lower()] = v.strip()
        elif ln.strip():
            meta.setdefault("name", ln.strip())  # the first line is the storage's name
    if meta.get("indegrees", "no").lower() not in ("yes", "no"):
        raise DataError(f"{path}: header 'inDegrees={meta['indegrees']}': expected yes or no")
    body = [ln for ln in lines[end + 1:] if ln.strip()]
    if not body:
        raise DataError(f"{path}: no column-name line after 'endheader'")
    header = [h.strip() for h in (body[0].split("\t") if "\t" in body[0] else body[0].split())]
    rows = [ln.split() for ln in body[1:]]
    if not rows:
        raise DataError(f"{path}: no data rows (empty trial)")
    for i, r in enumerate(rows):
        if len(r) != len(header):
            raise DataError(f"{path}: line {end + 3 + i} has {len(r)} fields, the column-name line has {len(header)}")
    for key, n in (("nrows", len(rows)), ("ncolumns", len(header))):
        if key in meta:
            try:
                declared = int(meta[key])
            except ValueError:
                raise DataError(f"{path}: header '{key}={meta[key]}' is not an integer") from None
            if declared != n:
                raise DataError(f"{path}: header says {key}={declared} but the file has {n}")
    cols = {name: match_column(path, header, name) for name in numeric}
    grid = np.array(rows, dtype=object)  # (n, C) str
    first = end + 3  # line number (1-based) of the first data row
    return Table(path, {name: _to_float(path, name, grid[:, j], first) for name, j in cols.items()}, meta)


def table_columns(path: str | os.PathLike, *, variable: str | None = None) -> list[str]:
    """The column names of a table file (stripped), without reading its data rows (CSV, .sto)."""
    path = Path(path)
    if not path.is_file():
        raise DataError(f"{path}: file not found")
    suffix = path.suffix.lower()
    if suffix == ".csv":
        try:
            with open(path, newline="", encoding="utf-8-sig") as f:
                return [h.strip() for h in next(csv.reader(f), [])]
        except (OSError, UnicodeDecodeError, csv.Error) as e:
            raise DataError(f"{path}: cannot read CSV: {e}") from e
    if suffix == ".mat":
        return [str(c).strip() for c in _mat_table(path, variable).columns]
    if suffix in (".sto", ".mot"):
        return _sto_header(path)
    raise DataError(f"{path}: unknown table format {path.suffix!r}; expected one of {', '.join(SUFFIXES)}")


def _sto_header(path: Path) -> list[str]:
    lines = path.read_text(encoding="utf-8-sig").splitlines()
    for i, ln in enumerate(lines):
        if ln.strip().lower() == "endheader":
            body = [b for b in lines[i + 1:] if b.strip()]
            if body:
                return [h.strip() for h in (body[0].split("\t") if "\t" in body[0] else body[0].split())]
            break
    raise DataError(f"{path}: no column-name line after 'endheader'")
