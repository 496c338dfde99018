"""Reading a History file: every member bounded before it is read, every field checked.

:func:`read_history` is what :meth:`History.load <ilc_opt.History.load>`
reads. A History file is a zip archive of ``.npy`` members (``np.savez``).
Before a member is read its header is checked against the bytes the archive
says it holds, so a corrupted header never makes NumPy allocate what the
file does not hold; object arrays (pickles) are refused. The arrays and
fields are then checked by :class:`~ilc_opt.History` itself (one run of
``K`` trials of ``N`` samples, :func:`check_history`), its refusal turned
into a :class:`~ilc_opt.FileFormatError` by ``History.load``.
"""

from __future__ import annotations

import json
import math
import os
import zipfile
from typing import Any

import numpy as np

from ilc_opt._checks import name_tuple, positive_float, real_array
from ilc_opt.errors import ArgumentError, DimensionError, FileFormatError

FORMAT = "ilc-opt-history"
VERSION = 1
META_KEYS = ("dt", "input_names", "output_names", "law", "signals", "metadata")
ARRAYS = ("inputs", "outputs", "errors", "reference", "betas", "predicted_error_norms")
ARRAYS += ("update_times",)
#: Arrays of files written since probe experiments were recorded (absent: no probes).
PROBE_ARRAYS = ("probe_inputs", "probe_outputs", "probe_counts")
#: Deflate expands a member at most about 1032 times; a larger ratio is a corrupted size.
_MAX_RATIO = 1100
_HEADER_LIMIT = 10_000  # bytes of an .npy header (NumPy's own default limit)


def read_history(path: str | os.PathLike) -> dict[str, Any]:
    """The keyword arguments of :class:`~ilc_opt.History` stored in the file at ``path``.

    Raises
    ------
    FileNotFoundError
        When ``path`` does not exist.
    FileFormatError
        When the file is no History file, is cut or corrupted, holds an
        object array or a header claiming more than it holds, or its
        metadata lacks a key or holds one of the wrong JSON type.
    """
    arrays = _members(path)
    if "__metadata__" not in arrays:
        raise FileFormatError(f"{path}: expected an ilc-opt History file, found no metadata")
    meta = _metadata(path, arrays.pop("__metadata__"))
    names = meta.pop("signals")
    if "betas" not in arrays and "steps" in arrays:  # written before β was named betas
        arrays["betas"] = arrays.pop("steps")
    missing = [k for k in ARRAYS if k not in arrays]
    missing += [f"signal__{n}" for n in names if f"signal__{n}" not in arrays]
    if missing:
        raise FileFormatError(f"{path}: the file lacks the arrays {missing}")
    signals = {name: arrays[f"signal__{name}"] for name in names}
    kept = {k: arrays[k] for k in (*ARRAYS, *PROBE_ARRAYS) if k in arrays}
    return {**kept, "signals": signals, **meta}


def _members(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """Every ``.npy`` member of the archive, each header checked before its data is read."""
    try:
        archive = zipfile.ZipFile(path)
    except FileNotFoundError:
        raise
    except (zipfile.BadZipFile, OSError, EOFError, ValueError) as exc:
        raise FileFormatError(
            f"{path}: expected an ilc-opt History .npz file, got a file that is no zip archive "
            f"or is cut or corrupted ({exc})"
        ) from None
    out: dict[str, np.ndarray] = {}
    with archive:
        for info in archive.infolist():
            name = info.filename.removesuffix(".npy")
            try:
                _check_member(path, archive, info, name)
                with archive.open(info) as fh:
                    out[name] = np.lib.format.read_array(fh, allow_pickle=False)
            except FileFormatError:
                raise
            except (zipfile.BadZipFile, OSError, EOFError, ValueError, NotImplementedError) as exc:
                raise FileFormatError(
                    f"{path}: {name}: expected an array as np.save writes it, got a cut or "
                    f"corrupted member ({exc})"
                ) from None
    return out


def _check_member(path: Any, archive: zipfile.ZipFile, info: zipfile.ZipInfo, name: str) -> None:
    """Refuse a member whose header claims other bytes than it holds, or an object array."""
    bound = _MAX_RATIO * info.compress_size + (1 << 20)
    stored = info.compress_type == zipfile.ZIP_STORED
    if (stored and info.file_size != info.compress_size) or info.file_size > bound:
        raise FileFormatError(
            f"{path}: {name}: expected a member of at most {bound} bytes for its "
            f"{info.compress_size} stored, got a declared size of {info.file_size} (corrupted)"
        )
    with archive.open(info) as fh:
        version = np.lib.format.read_magic(fh)
        if version not in ((1, 0), (2, 0)):
            raise FileFormatError(
                f"{path}: {name}: expected .npy version 1.0 or 2.0, got {version}"
            )
        read = np.lib.format.read_array_header_1_0 if version == (1, 0) else None
        read = read or np.lib.format.read_array_header_2_0
        shape, _, dtype = read(fh, max_header_size=_HEADER_LIMIT)
        header = fh.tell()
    if dtype.hasobject:
        raise FileFormatError(
            f"{path}: {name}: expected an array of numbers, got an object array (a pickle; "
            f"not loaded)"
        )
    claimed = math.prod(shape) * dtype.itemsize
    if claimed != info.file_size - header:
        raise FileFormatError(
            f"{path}: {name}: expected the {claimed} bytes its header claims (shape {shape}, "
            f"{dtype}), got {info.file_size - header}: the member is cut or corrupted"
        )


def _metadata(path: Any, stored: np.ndarray) -> dict[str, Any]:
    """The metadata fields as :class:`~ilc_opt.History` takes them, each type checked."""
    if stored.dtype.kind != "U" or stored.ndim != 0:
        raise FileFormatError(f"{path}: expected the metadata as one text, got {stored.dtype}")
    try:
        meta = json.loads(str(stored))
    except ValueError:
        raise FileFormatError(f"{path}: expected JSON metadata, got unreadable text") from None
    if not isinstance(meta, dict):
        raise FileFormatError(f"{path}: expected a JSON object as metadata, got {meta!r}")
    if meta.get("format") != FORMAT or meta.get("version") != VERSION:
        raise FileFormatError(
            f"{path}: expected format {FORMAT!r} version {VERSION}, "
            f"got {meta.get('format')!r} version {meta.get('version')!r}"
        )
    keys = [k for k in META_KEYS if k not in meta]
    if keys:
        raise FileFormatError(f"{path}: the metadata lacks the keys {keys}")
    for key in ("input_names", "output_names", "signals"):
        value = meta[key]
        if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
            raise FileFormatError(f"{path}: {key}: expected a list of strings, got {value!r}")
    if not isinstance(meta["metadata"], dict):
        raise FileFormatError(f"{path}: metadata: expected a JSON object, got {meta['metadata']!r}")
    return {
        "dt": meta["dt"],
        "relative_degree": _stored_degree(path, meta.get("relative_degree", 1)),
        "input_names": tuple(meta["input_names"]),
        "output_names": tuple(meta["output_names"]),
        "law": meta["law"],
        "metadata": meta["metadata"],
        "signals": meta["signals"],
    }


def _stored_degree(path: Any, value: Any) -> int | tuple[int, ...]:
    """The relative degree of a History file: an integer, or a list of one per output."""
    if isinstance(value, list) and value and all(type(r) is int and r >= 0 for r in value):
        return tuple(value)
    if type(value) is int and value >= 0:
        return value
    raise FileFormatError(
        f"{path}: expected relative_degree to be a non-negative integer or a list of them, "
        f"got {value!r}"
    )


def check_history(h: Any) -> None:
    """Refuse a :class:`~ilc_opt.History` whose arrays and fields do not describe one run.

    The arrays become float arrays (``probe_counts`` integers): inputs ``(K, m, N)``,
    outputs and errors ``(K, p, N)``, reference ``(p, N)``, one gain,
    prediction, time and probe count per trial, probes ``(P, m, N)`` and
    ``(P, p, N)``, signals ``(K, q, N)``.

    Raises
    ------
    ParameterError
        When an array is not real numbers, or ``dt`` is no positive finite number.
    ArgumentError
        When ``law`` is no string, the names no strings, ``signals`` or
        ``metadata`` no dict, or ``probe_counts`` no non-negative integers.
    DimensionError
        When the shapes disagree (the message names the array).
    """
    for key in ("inputs", "outputs", "errors", "reference"):
        setattr(h, key, real_array(getattr(h, key), key))
    if h.inputs.ndim != 3 or h.outputs.ndim != 3:
        raise DimensionError(
            f"inputs, outputs: expected 3-D arrays (trials, channels, samples), got shapes "
            f"{h.inputs.shape} and {h.outputs.shape}"
        )
    K, m, N = h.inputs.shape
    p = h.outputs.shape[1]
    expected = {
        "outputs": ((K, p, N), "trials, outputs, samples of the inputs"),
        "errors": ((K, p, N), "those of the outputs"),
        "reference": ((p, N), "outputs, samples"),
    }
    for key in ("betas", "predicted_error_norms", "update_times", "probe_counts"):
        expected[key] = ((K,), "one per trial")
        if getattr(h, key) is not None and key != "probe_counts":
            setattr(h, key, real_array(getattr(h, key), key))
    for key, rows in (("probe_inputs", m), ("probe_outputs", p)):
        if getattr(h, key) is not None:
            value = real_array(getattr(h, key), key)
            setattr(h, key, value)
            probes = value.shape[0] if value.ndim else -1
            expected[key] = ((probes, rows, N), "probes, channels, samples")
    for key, (shape, what) in expected.items():
        value = getattr(h, key)
        if value is not None and np.shape(value) != shape:
            raise DimensionError(f"{key}: expected shape {shape} ({what}), got {np.shape(value)}")
    if h.probe_counts is not None:
        counts = np.asarray(h.probe_counts)
        if counts.dtype.kind not in "iu" or (counts < 0).any():
            raise ArgumentError(
                f"probe_counts: expected non-negative integers, got {counts.dtype} "
                f"{counts.tolist()}"
            )
    if not isinstance(h.signals, dict):
        raise ArgumentError(f"signals: expected a dict of name to array, got {h.signals!r}")
    for name, value in h.signals.items():
        arr = real_array(value, f"signal {name}")
        if not isinstance(name, str) or arr.ndim != 3 or arr.shape[0] != K or arr.shape[2] != N:
            raise DimensionError(
                f"signal {name!r}: expected a name and shape ({K}, channels, {N}), got {arr.shape}"
            )
        h.signals[name] = arr
    if h.dt is not None:
        h.dt = positive_float(h.dt, "dt")
    if not isinstance(h.law, str):
        raise ArgumentError(f"law: expected a string (the law's name), got {h.law!r}")
    for key, size in (("input_names", m), ("output_names", p)):
        names = name_tuple(getattr(h, key), key)
        if len(names) not in (0, size):
            raise DimensionError(f"{key}: expected {size} names (or none), got {list(names)}")
        setattr(h, key, names)
    if not isinstance(h.metadata, dict):
        raise ArgumentError(f"metadata: expected a dict, got {h.metadata!r}")
