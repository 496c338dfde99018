"""Signals as CSV files, the way rig loggers write them, validated strictly.

Layout
------
A header row of channel names, then one row per sample (time-major rows)::

    time,phi,theta,psi
    0.02,0.0011,0.0012,0.0
    0.04,0.0043,0.0045,0.0
    ...

- **Header.** Each channel the file must hold (the model's output names for
  a measured log or the reference, its input names for an input), once, in
  any order; no other names. An optional column named ``time`` (seconds)
  may stand anywhere.
- **Rows.** Exactly ``N`` rows, one per sample, one cell per header name.
  Cells are decimal numbers in ASCII digits (``-1.5``, ``2e-3``; surrounding
  spaces and tabs are ignored). NaN, inf, empty and non-numeric cells
  (other digits, such as ``١٢`` or ``１``, included), and blank lines between
  rows, are refused; blank lines at the start and the end are ignored. The
  file is UTF-8 (a byte-order mark is accepted) and comma-separated.
- **Size.** :func:`read_signals` reads regular files only (a FIFO or a
  device is refused unread) and, when the number of samples is given, no
  larger than :func:`max_csv_bytes` (:data:`CELL_BYTES` per cell).
- **Time convention** (docs/conventions.md, paper eqs 18–20). With ``r`` the
  relative degree of the model and ``dt`` its sample time, row ``i``
  (``i = 0 ... N-1``, the first row after the header being ``i = 0``) is:

  - in an **input** file, ``u(i)``, at ``t = i·dt`` (``first_index = 0``);
  - in an **output** file (measured log, reference), ``y(r+i)``, at
    ``t = (r+i)·dt`` (``first_index = r``). For a ZOH-discretised plant
    ``r = 1``: the first row is ``y(1)`` at ``t = dt``, the last ``y(N)`` at
    ``t = N·dt``.

  A ``time`` column must match these times to within ``time_tolerance·dt``.

  When the outputs have different relative degrees ``r_i``, the
  experiment's output files hold every output on one clock, rows
  ``y(min r_i) ... y(N-1+max r_i)`` (``first_index = min r_i``, ``N + max r_i
  − min r_i`` rows), as a logger samples them; output ``i`` is then tracked
  on its own rows ``y_i(r_i) ... y_i(N-1+r_i)`` (docs/conventions.md).

A malformed file raises :class:`~ilc_opt.CSVFormatError` whose message names
the file and, where there is one, the row (the line number in the file, the
header being row 1) and the column (its name and 1-based position).

:func:`write_signals` writes this layout with the ``time`` column first and
every number in its shortest exact form (``repr``), so that
``read_signals(write_signals(x))`` returns ``x`` bit for bit.
"""

from __future__ import annotations

import csv
import io
import os
import re
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ilc_opt._checks import as_signal, file_path, name_tuple, positive_float, positive_int
from ilc_opt.errors import CSVFormatError, FileFormatError, ParameterError
from ilc_opt.io.atomic import read_bounded, write_atomic

__all__ = [
    "CELL_BYTES",
    "TIME_COLUMN",
    "format_signals",
    "max_csv_bytes",
    "parse_signals",
    "read_signals",
    "write_signals",
]

#: Name of the optional time column, in seconds.
TIME_COLUMN = "time"
#: Bytes a cell may take, its separator included, in a file whose size is bounded
#: (``repr`` of a float takes at most 24; loggers that pad or print more digits fit too).
CELL_BYTES = 100

_NUMBER = re.compile(r"[+-]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]+)?")
_NON_FINITE = re.compile(r"[+-]?(?:nan|inf|infinity)", re.IGNORECASE)
_BLANKS = " \t"  # what surrounds a cell; not other Unicode spaces


def max_csv_bytes(samples: int, columns: int) -> int:
    """The largest size of a signal file of ``samples`` rows and ``columns`` cells per row.

    ``64 KiB + samples · columns · CELL_BYTES``: the slack holds the header
    and blank lines.

    Parameters
    ----------
    samples : int
        Rows after the header.
    columns : int
        Cells per row (the ``time`` column included).
    """
    return 65536 + int(samples) * int(columns) * CELL_BYTES


def _fail(
    source: str, message: str, row: int | None = None, column: tuple[str, int] | None = None
) -> CSVFormatError:
    """The error for ``source``, naming the row (line in the file) and column when known."""
    where = "" if row is None else f"row {row}: "
    if column is not None:
        where = f"row {row}, column {column[1]} ({column[0]!r}): "
    exc = CSVFormatError(f"{source}: {where}{message}")
    exc.path, exc.row, exc.column = source, row, None if column is None else column[0]
    return exc


def _index(value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 0:
        raise ParameterError(f"first_index: expected a non-negative integer, got {value!r}")
    return int(value)


def _cell(text: str, limit: int = 40) -> str:
    return repr(text if len(text) <= limit else text[:limit] + "…")


def parse_signals(
    data: bytes,
    channels: Sequence[str],
    samples: int | None = None,
    *,
    dt: float | None = None,
    first_index: int = 0,
    time_tolerance: float = 0.01,
    source: str = "<csv>",
    limits: Sequence[float] | None = None,
) -> np.ndarray:
    """Parse CSV bytes in the layout of this module into a ``(channels, N)`` array.

    Parameters
    ----------
    data : bytes
        The file's content.
    channels : sequence of str
        The channel names the file must hold; the rows of the result follow
        this order, whatever the order of the file's columns.
    samples : int, optional
        The number of rows ``N`` required; any positive number if ``None``.
    dt : float, optional
        Sample time, s. Required to check a ``time`` column; without it a
        ``time`` column is refused.
    first_index : int
        The time index of the first row: 0 for inputs ``u(0) ...``, the
        relative degree ``r`` for outputs ``y(r) ...``; row ``i`` is at
        ``(first_index + i)·dt``.
    time_tolerance : float
        Largest accepted ``|t − (first_index + i)·dt|``, as a fraction of ``dt``.
    source : str
        The file's name, for messages.
    limits : sequence of float, optional
        Per channel (in the order of ``channels``), the largest accepted
        ``|value|``; a cell beyond it is refused naming its row and column.

    Returns
    -------
    ndarray, shape (len(channels), N)

    Raises
    ------
    CSVFormatError
        When the content breaks the layout (see the module docstring) or a
        value exceeds its limit.
    """
    channels = name_tuple(channels, "channels")
    first_index = _index(first_index)
    if dt is not None:
        dt = positive_float(dt, "dt")
    tol = positive_float(time_tolerance, "time_tolerance")
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise _fail(source, f"expected UTF-8 text, got undecodable byte at {exc.start}") from None
    reader = csv.reader(io.StringIO(text, newline=""), strict=True)
    try:
        rows = [(reader.line_num, row) for row in reader]
    except csv.Error as exc:
        raise _fail(source, f"expected CSV, got {exc}", reader.line_num) from None
    while rows and not rows[-1][1]:  # blank lines at the end (and start) are not rows
        rows.pop()
    while rows and not rows[0][1]:
        rows.pop(0)
    if not rows:
        raise _fail(source, "expected a header row of channel names, got an empty file")
    header_line, header = rows[0]
    names = [name.strip(_BLANKS) for name in header]
    columns = _columns(names, channels, dt, source, header_line)
    body = rows[1:]
    if samples is not None and len(body) != samples:
        raise _fail(source, f"expected {samples} samples (rows after the header), got {len(body)}")
    if not body:
        raise _fail(source, "expected at least one sample after the header, got none")
    values = np.empty((len(names), len(body)))
    for i, (line, row) in enumerate(body):
        if not row:
            raise _fail(source, f"expected {len(names)} cells, got an empty line", line)
        if len(row) != len(names):
            raise _fail(
                source, f"expected {len(names)} cells (one per header name), got {len(row)}", line
            )
        for j, cell in enumerate(row):
            values[j, i] = _number(cell.strip(_BLANKS), source, line, (names[j], j + 1))
    if TIME_COLUMN in names:
        j = names.index(TIME_COLUMN)
        expected = (first_index + np.arange(len(body))) * dt
        _first_bad(
            np.abs(values[j] - expected) > tol * dt,
            lambda i: (
                f"expected t = {expected[i]:.10g} s (sample {first_index + i} on the grid "
                f"of dt = {dt:g} s, within {tol:g}·dt), got {values[j, i]:.10g}"
            ),
            source,
            body,
            (TIME_COLUMN, j + 1),
        )
    for c, limit in enumerate(() if limits is None else limits):
        j = columns[c]
        _first_bad(
            np.abs(values[j]) > limit,
            lambda i, j=j, limit=limit: (
                f"expected |{names[j]}| ≤ {limit:g} (its limit), got {values[j, i]:.6g}"
            ),
            source,
            body,
            (names[j], j + 1),
        )
    return values[columns]


def _first_bad(
    bad: np.ndarray,
    message: Callable[[int], str],
    source: str,
    body: list[tuple[int, list[str]]],
    column: tuple[str, int],
) -> None:
    """Refuse the first sample ``i`` where ``bad`` holds, with ``message(i)``, at its row."""
    off = np.flatnonzero(bad)
    if off.size:
        i = int(off[0])
        raise _fail(source, message(i), body[i][0], column)


def _columns(
    names: list[str], channels: tuple[str, ...], dt: float | None, source: str, line: int
) -> list[int]:
    """Positions of ``channels`` in the header, refusing every other header problem."""
    seen: dict[str, int] = {}
    for j, name in enumerate(names):
        if not name:
            raise _fail(
                source, "expected a channel name, got an empty header cell", line, ("", j + 1)
            )
        if name in seen:
            raise _fail(
                source,
                f"expected each name once, got {name!r} again (first in column {seen[name] + 1})",
                line,
                (name, j + 1),
            )
        seen[name] = j
        if name == TIME_COLUMN:
            if dt is None:
                raise _fail(
                    source, "a time column needs a sample time, none given", line, (name, j + 1)
                )
        elif name not in channels:
            raise _fail(
                source,
                f"unknown channel {name!r}; expected the channels "
                f"{list(channels)} and optionally {TIME_COLUMN!r}",
                line,
                (name, j + 1),
            )
    missing = [c for c in channels if c not in seen]
    if missing:
        raise _fail(source, f"expected the channels {list(channels)}, missing {missing}", line)
    return [seen[c] for c in channels]


def _number(cell: str, source: str, line: int, column: tuple[str, int]) -> float:
    if _NUMBER.fullmatch(cell):
        value = float(cell)
        if np.isfinite(value):
            return value
        raise _fail(source, f"expected a finite number, got {_cell(cell)} (overflow)", line, column)
    if _NON_FINITE.fullmatch(cell):
        raise _fail(source, f"expected a finite number, got {_cell(cell)}", line, column)
    what = "an empty cell" if not cell else _cell(cell)
    raise _fail(source, f"expected a number, got {what}", line, column)


def read_signals(
    path: str | os.PathLike,
    channels: Sequence[str],
    samples: int | None = None,
    *,
    max_bytes: int | None = None,
    dt: float | None = None,
    first_index: int = 0,
    time_tolerance: float = 0.01,
    limits: Sequence[float] | None = None,
) -> np.ndarray:
    """Read a signal CSV file (layout in the module docstring) as ``(channels, N)``.

    Parameters
    ----------
    path : str or os.PathLike
        The file.
    channels : sequence of str
        The channel names it must hold, in the order of the result's rows.
    samples : int, optional
        The number of rows ``N`` required; any if ``None``.
    max_bytes : int, optional
        The largest file read; by default :func:`max_csv_bytes` of ``samples``
        rows of the channels and a time column, unbounded when ``samples``
        is ``None``.
    dt : float, optional
        Sample time, s, to check a ``time`` column.
    first_index : int
        Time index of the first row (0 for inputs, ``r`` for outputs).
    time_tolerance : float
        Accepted deviation of the ``time`` column from the grid, a fraction of ``dt``.
    limits : sequence of float, optional
        Per channel, the largest accepted ``|value|`` (see :func:`parse_signals`).

    Returns
    -------
    ndarray, shape (len(channels), N)

    Raises
    ------
    OSError
        When ``path`` cannot be opened (``FileNotFoundError`` when it does not exist).
    CSVFormatError
        When the file is malformed, not a regular file (a FIFO, a device) or
        larger than ``max_bytes`` (refused before it is read).
    """
    path, channels = file_path(path, "path"), name_tuple(channels, "channels")
    max_bytes = None if max_bytes is None else positive_int(max_bytes, "max_bytes")
    if max_bytes is None and samples is not None:
        max_bytes = max_csv_bytes(samples, len(channels) + 1)
    try:
        data = read_bounded(path, sys.maxsize if max_bytes is None else max_bytes, "a CSV file")
    except FileFormatError as exc:
        raise CSVFormatError(*exc.args) from None
    return parse_signals(
        data,
        channels,
        samples,
        dt=dt,
        first_index=first_index,
        time_tolerance=time_tolerance,
        source=str(path),
        limits=limits,
    )


def format_signals(
    signals: Any, channels: Sequence[str], *, dt: float | None = None, first_index: int = 0
) -> bytes:
    """The CSV bytes of ``signals`` in the layout of this module.

    Parameters
    ----------
    signals : array_like, shape (len(channels), N)
        Finite values, one row per channel.
    channels : sequence of str
        Header names: non-empty, unique, not ``"time"``, without commas,
        quotes, line breaks or surrounding spaces.
    dt : float, optional
        Sample time; when given, a ``time`` column ``(first_index + i)·dt``
        (to 12 significant digits) comes first.
    first_index : int
        Time index of the first row (0 for inputs, ``r`` for outputs).

    Returns
    -------
    bytes
        UTF-8 text with ``\\n`` line ends.
    """
    channels = name_tuple(channels, "channels")
    first_index = _index(first_index)
    for name in channels:
        if (
            not isinstance(name, str)
            or not name
            or name != name.strip()
            or name == TIME_COLUMN
            or any(c in name for c in ',"\r\n')
        ):
            raise ParameterError(
                f"channels: expected non-empty names without commas, quotes, line breaks or "
                f"surrounding spaces, other than {TIME_COLUMN!r}, got {name!r}"
            )
    if len(set(channels)) != len(channels):
        raise ParameterError(f"channels: expected unique names, got {list(channels)}")
    values = as_signal(signals, len(channels), None, "signals")
    N = positive_int(values.shape[1], "signals: the number of samples")
    rows = [[repr(float(v)) for v in values[:, i]] for i in range(N)]
    header = list(channels)
    if dt is not None:
        dt = positive_float(dt, "dt")
        header.insert(0, TIME_COLUMN)
        for i, row in enumerate(rows):  # 12 digits: on the grid, without 0.30000000000000004
            row.insert(0, f"{(first_index + i) * dt:.12g}")
    lines = [",".join(header)] + [",".join(row) for row in rows]
    return ("\n".join(lines) + "\n").encode("utf-8")


def write_signals(
    path: str | os.PathLike,
    signals: Any,
    channels: Sequence[str],
    *,
    dt: float | None = None,
    first_index: int = 0,
) -> Path:
    """Write ``signals`` as a CSV file, atomically (temporary file, fsync, rename).

    Parameters
    ----------
    path : str or os.PathLike
        The file, replaced if it exists; its folder must exist.
    signals : array_like, shape (len(channels), N)
        Finite values, one row per channel.
    channels : sequence of str
        Header names (see :func:`format_signals`).
    dt : float, optional
        Sample time; when given, a ``time`` column is written first.
    first_index : int
        Time index of the first row (0 for inputs, ``r`` for outputs).

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    path = file_path(path, "path")
    return write_atomic(path, format_signals(signals, channels, dt=dt, first_index=first_index))
