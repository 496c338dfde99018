"""Reading a History file: every member bounded before it is read, every field checked.

:func:`read_history` is what :meth:`History.load <ilc_opt.History.load>`
reads. A History file is a zip archive of ``.npy`` members (``np.savez``).
Before a member is read its header is checked against the bytes the archive
says it holds, so a corrupted header never makes NumPy allocate what the
file does not hold; object arrays (pickles) are refused. Then the arrays
must fit one run of ``K`` trials of ``N`` samples with ``m`` inputs and
``p`` outputs, and the metadata fields must have their types.
"""

from __future__ import annotations

import json
import math
import os
import zipfile
from typing import Any

import numpy as np

from ilc_opt.errors import FileFormatError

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
        object array or a header claiming more than it holds, or its arrays
        and fields do not describe one run (the message names the field).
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
    _check_arrays(path, kept, signals, meta)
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
    dt = meta["dt"]
    if dt is not None and (
        type(dt) not in (int, float) or not math.isfinite(dt) or dt <= 0  # JSON: no bool here
    ):
        raise FileFormatError(f"{path}: dt: expected a finite positive number or null, got {dt!r}")
    if not isinstance(meta["law"], str):
        raise FileFormatError(f"{path}: law: expected a string, got {meta['law']!r}")
    for key in ("input_names", "output_names", "signals"):
        value = meta[key]
        if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
            raise FileFormatError(f"{path}: {key}: expected a list of strings, got {value!r}")
    if not isinstance(meta["metadata"], dict):
        raise FileFormatError(f"{path}: metadata: expected a JSON object, got {meta['metadata']!r}")
    return {
        "dt": None if dt is None else float(dt),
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


def _check_arrays(
    path: Any, arrays: dict[str, np.ndarray], signals: dict[str, np.ndarray], meta: dict
) -> None:
    """Refuse arrays that are no real numbers or do not fit one run of K trials."""
    for key, arr in (*arrays.items(), *((f"signal__{k}", v) for k, v in signals.items())):
        if arr.dtype.kind not in "biuf":
            raise FileFormatError(f"{path}: {key}: expected real numbers, got dtype {arr.dtype}")
    inputs, outputs = arrays["inputs"], arrays["outputs"]
    if inputs.ndim != 3 or outputs.ndim != 3:
        raise FileFormatError(
            f"{path}: inputs, outputs: expected 3-D arrays (trials, channels, samples), got "
            f"shapes {inputs.shape} and {outputs.shape}"
        )
    K, m, N = inputs.shape
    p = outputs.shape[1]
    expected = {
        "outputs": ((K, p, N), "trials, outputs, samples of the inputs"),
        "errors": ((K, p, N), "those of the outputs"),
        "reference": ((p, N), "outputs, samples"),
        **{k: ((K,), "one per trial") for k in ARRAYS[4:]},
        "probe_counts": ((K,), "one per trial"),
    }
    if "probe_inputs" in arrays:
        P = arrays["probe_inputs"].shape[0] if arrays["probe_inputs"].ndim else -1
        expected["probe_inputs"] = ((P, m, N), "probes, inputs, samples")
        expected["probe_outputs"] = ((P, p, N), "probes, outputs, samples")
    for key, (shape, what) in expected.items():
        if key in arrays and arrays[key].shape != shape:
            raise FileFormatError(
                f"{path}: {key}: expected shape {shape} ({what}), got {arrays[key].shape}"
            )
    counts = arrays.get("probe_counts")
    if counts is not None and (counts.dtype.kind not in "iu" or (counts < 0).any()):
        raise FileFormatError(
            f"{path}: probe_counts: expected non-negative integers, got {counts.dtype} "
            f"{counts.tolist()}"
        )
    for name, arr in signals.items():
        if arr.ndim != 3 or arr.shape[0] != K or arr.shape[2] != N:
            raise FileFormatError(
                f"{path}: signal {name}: expected shape ({K}, channels, {N}), got {arr.shape}"
            )
    for key, size in (("input_names", m), ("output_names", p)):
        if len(meta[key]) not in (0, size):
            raise FileFormatError(
                f"{path}: {key}: expected {size} names (or none), got {list(meta[key])}"
            )
