"""The signal CSV reader: exact round trips, and every malformed file refused (hypothesis)."""

from __future__ import annotations

import string

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ilc_opt.errors import CSVFormatError, ILCError, NonFiniteError, ParameterError
from ilc_opt.io.csv import TIME_COLUMN, format_signals, parse_signals, read_signals, write_signals

SETTINGS = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])

names = st.lists(
    st.text(string.ascii_letters + "_", min_size=1, max_size=6).filter(lambda s: s != TIME_COLUMN),
    min_size=1,
    max_size=4,
    unique=True,
)
finite = st.floats(allow_nan=False, allow_infinity=False, width=64)


@st.composite
def signal_files(draw, min_samples: int = 1):
    """A valid file: channels, data, whether it has a time column, dt and first index."""
    channels = draw(names)
    N = draw(st.integers(min_samples, 12))
    data = np.array(draw(st.lists(finite, min_size=len(channels) * N, max_size=len(channels) * N)))
    data = data.reshape(len(channels), N)
    dt = draw(st.sampled_from([0.001, 0.01, 0.02, 0.1, 0.25, 1.0, 1 / 3]))
    first = draw(st.integers(0, 3))
    timed = draw(st.booleans())
    order = draw(st.permutations(range(len(channels))))
    return channels, data, dt if timed else None, first, order


def lines_of(channels, data, dt, first, order):
    """The file as lines, with its columns in ``order`` (a logger's own column order)."""
    text = format_signals(data[list(order)], [channels[i] for i in order], dt=dt, first_index=first)
    return text.decode().splitlines()


def parse(lines, channels, N, dt, first):
    return parse_signals(
        ("\n".join(lines) + "\n").encode(),
        channels,
        N,
        dt=dt or 0.02,
        first_index=first,
        source="log.csv",
    )


def assert_refused(lines, channels, N, dt, first, *needles):
    with pytest.raises(CSVFormatError) as info:
        parse(lines, channels, N, dt, first)
    message = str(info.value)
    assert message.startswith("log.csv: ") and "\n" not in message
    for needle in needles:
        assert needle in message, message
    assert isinstance(info.value, ILCError) and isinstance(info.value, ValueError)
    return info.value


# -- valid files ---------------------------------------------------------------------
@SETTINGS
@given(signal_files())
def test_valid_files_round_trip_bit_for_bit(case):
    channels, data, dt, first, order = case
    got = parse(lines_of(channels, data, dt, first, order), channels, data.shape[1], dt, first)
    assert got.shape == data.shape
    assert got.tobytes() == data.tobytes()  # exact, -0.0 and subnormals included


def test_write_and_read_a_file(tmp_path):
    y = np.array([[0.1, 0.2, 0.3], [1e-9, -2.0, 3.5e7]])
    path = write_signals(tmp_path / "y.csv", y, ["phi", "theta"], dt=0.02, first_index=1)
    assert path.read_text().splitlines()[:2] == ["time,phi,theta", "0.02,0.1,1e-09"]
    assert (
        read_signals(path, ["theta", "phi"], 3, dt=0.02, first_index=1).tolist() == y[::-1].tolist()
    )
    assert [p.name for p in tmp_path.iterdir()] == ["y.csv"]  # no temporary left


def test_logger_style_files_are_accepted():
    text = "\ufeff\n theta , time,phi\n2.0, 0.0200001 ,1\n4e0,0.04,-3.\n\n\n"
    got = parse_signals(text.encode(), ["phi", "theta"], 2, dt=0.02, first_index=1)
    assert got.tolist() == [[1.0, -3.0], [2.0, 4.0]]


# -- malformed files ----------------------------------------------------------------
@SETTINGS
@given(signal_files(min_samples=2), st.data())
def test_dropped_or_duplicated_rows_are_refused(case, draw):
    channels, data, dt, first, order = case
    lines, N = lines_of(channels, data, dt, first, order), data.shape[1]
    row = draw.draw(st.integers(1, N))
    dropped = lines[:row] + lines[row + 1 :]
    duplicated = lines[: row + 1] + lines[row:]
    for bad in (dropped, duplicated):
        assert_refused(bad, channels, N, dt, first, f"expected {N} samples")
    if dt is not None:  # the time grid alone catches it, whatever the number of rows
        for bad in (dropped, duplicated) if row < N else (duplicated,):
            with pytest.raises(CSVFormatError, match="time"):
                parse_signals(
                    ("\n".join(bad) + "\n").encode(), channels, None, dt=dt, first_index=first
                )


@SETTINGS
@given(
    signal_files(),
    st.data(),
    st.sampled_from(["nan", "NaN", "inf", "-inf", "Infinity", "1e999"]),
)
def test_non_finite_cells_are_refused_naming_row_and_column(case, draw, bad):
    channels, data, dt, first, order = case
    lines, N = lines_of(channels, data, dt, first, order), data.shape[1]
    i = draw.draw(st.integers(1, N))
    header = lines[0].split(",")
    j = draw.draw(st.integers(0, len(header) - 1))
    cells = lines[i].split(",")
    cells[j] = bad
    lines[i] = ",".join(cells)
    exc = assert_refused(lines, channels, N, dt, first, f"row {i + 1}", f"column {j + 1}", "finite")
    assert exc.row == i + 1 and exc.column == header[j]


@SETTINGS
@given(
    signal_files(),
    st.data(),
    st.sampled_from(["abc", "", "1,5", "0x10", "1_000", "--1", "1e", "one", "nan?"]),
)
def test_non_numeric_cells_are_refused(case, draw, bad):
    channels, data, dt, first, order = case
    lines, N = lines_of(channels, data, dt, first, order), data.shape[1]
    i = draw.draw(st.integers(1, N))
    cells = lines[i].split(",")
    j = draw.draw(st.integers(0, len(cells) - 1))
    cells[j] = bad
    lines[i] = ",".join(cells)
    if lines[i] == "" and i == N:  # the last row of one column emptied: a trailing blank line
        assert_refused(lines, channels, N, dt, first, f"expected {N} samples")
    else:
        assert_refused(lines, channels, N, dt, first, f"row {i + 1}")


@SETTINGS
@given(signal_files(), st.data())
def test_wrong_headers_are_refused(case, draw):
    channels, data, dt, first, order = case
    lines, N = lines_of(channels, data, dt, first, order), data.shape[1]
    header = lines[0].split(",")
    j = draw.draw(st.integers(0, len(header) - 1))
    kind = draw.draw(st.sampled_from(["rename", "drop", "duplicate", "empty", "extra"]))
    if kind == "rename":
        header[j] = header[j] + "X"
        needle = "unknown channel"
    elif kind == "drop":
        needle = "cells" if header[j] == TIME_COLUMN else "missing"
        del header[j]
    elif kind == "duplicate":
        header.insert(j, header[j])
        needle = "expected each name once"
    elif kind == "empty":
        header[j] = " "
        needle = "empty header cell"
    else:
        header.append("extra")
        needle = "unknown channel 'extra'"
    lines[0] = ",".join(header)
    if not header:  # a blank first line is skipped: the first row is read as the header
        needle = "unknown channel"
    assert_refused(lines, channels, N, dt, first, needle)


@SETTINGS
@given(signal_files(min_samples=2), st.data())
def test_shuffled_or_shifted_time_is_refused(case, draw):
    channels, data, _, first, order = case
    dt = 0.02
    lines, N = lines_of(channels, data, dt, first, order), data.shape[1]
    rows = lines[1:]
    perm = draw.draw(st.permutations(range(N)).filter(lambda p: list(p) != list(range(N))))
    assert_refused([lines[0]] + [rows[i] for i in perm], channels, N, dt, first, "time", "got")
    # the same file read as if the first row were one sample later (y(r+1) for y(r))
    assert_refused(lines, channels, N, dt, first + 1, "row 2", "column 1 ('time')")


def test_empty_and_header_only_files_are_refused():
    for text, needle in ((b"", "empty file"), (b"\n\n", "empty file"), (b"a,b\n", "0")):
        with pytest.raises(CSVFormatError, match=needle):
            parse_signals(text, ["a", "b"], 3, source="x.csv")
    with pytest.raises(CSVFormatError, match="at least one sample"):
        parse_signals(b"a,b\n", ["a", "b"])


def test_other_refusals():
    with pytest.raises(CSVFormatError, match="UTF-8"):
        parse_signals(b"a\n\xff\n", ["a"])
    with pytest.raises(CSVFormatError, match="time column needs a sample time"):
        parse_signals(b"time,a\n0,1\n", ["a"])
    with pytest.raises(CSVFormatError, match="row 2: expected CSV"):
        parse_signals(b'a\n"1\n', ["a"])
    with pytest.raises(CSVFormatError, match=r"expected 2 cells"):
        parse_signals(b"a,b\n1,2,3\n", ["a", "b"])
    with pytest.raises(CSVFormatError, match=r"row 3: expected 1 cells, got an empty line"):
        parse_signals(b"a\n1\n\n2\n", ["a"])


def test_writer_refuses_what_it_could_not_read_back(tmp_path):
    with pytest.raises(NonFiniteError):
        format_signals([[1.0, np.nan]], ["a"])
    for bad in (["a,b"], [" a"], ["time"], [""], ["a", "a"]):
        with pytest.raises(ParameterError):
            format_signals(np.zeros((len(bad), 2)), bad)
    with pytest.raises(ParameterError, match="first_index"):
        format_signals([[1.0]], ["a"], first_index=-1)
    with pytest.raises(NonFiniteError):
        write_signals(tmp_path / "a.csv", [[np.inf]], ["a"])
    assert not list(tmp_path.iterdir())
