"""History.load refuses every corrupted or inconsistent file with a FileFormatError.

Measured on main (issue 21, point 10): inconsistent shapes, ``dt='x'``,
``dt=-1`` and ``law=5`` loaded; a cut file raised ``BadZipFile``, an empty
one ``EOFError``, a header claiming a huge array ``MemoryError``, an object
array ``ValueError``.
"""

from __future__ import annotations

import io as stdio
import json
import zipfile

import numpy as np
import pytest

import ilc_opt as ilc

K, M, P, N = 3, 2, 1, 8


@pytest.fixture
def saved(tmp_path, make_model):
    model = make_model(3, M, P)
    identity = ilc.LinearModel(np.zeros((1, 1)), np.zeros((1, M)), np.zeros((M, 1)), np.eye(M), 0.1)
    plant = ilc.LinearPlant(model, signal_models={"u_self": identity})
    history = ilc.run_trials(plant, ilc.GradientILC(model), np.ones((P, N)), K)
    return history, history.save(tmp_path / "run.npz")


def rewrite(path, tmp_path, meta=None, **arrays):
    """A copy of the file at ``path`` with metadata keys and arrays replaced (``None``: dropped)."""
    with np.load(path) as data:
        content = {k: data[k] for k in data.files}
    stored = json.loads(str(content["__metadata__"]))
    stored.update(meta or {})
    content["__metadata__"] = np.array(json.dumps(stored))
    content.update(arrays)
    out = tmp_path / "edited.npz"
    np.savez(out, **{k: v for k, v in content.items() if v is not None})
    return out


def test_a_saved_history_loads_back_equal(saved):
    history, path = saved
    back = ilc.History.load(path)
    np.testing.assert_array_equal(back.inputs, history.inputs)
    np.testing.assert_array_equal(back.signals["u_self"], history.signals["u_self"])
    assert (back.dt, back.law, back.output_names) == (history.dt, history.law, history.output_names)


@pytest.mark.parametrize(
    ("arrays", "match"),
    [
        ({"inputs": np.zeros((5, M, 3))}, "inputs"),
        ({"outputs": np.zeros((2, P, 50))}, "outputs"),
        ({"errors": np.zeros((K, P + 1, N))}, "errors"),
        ({"reference": np.zeros((P, N + 1))}, "reference"),
        ({"inputs": np.zeros((K, N))}, "inputs"),
        ({"betas": np.zeros(K + 1)}, "betas"),
        ({"update_times": np.zeros((K, 2))}, "update_times"),
        ({"inputs": np.full((K, M, N), "x")}, "inputs"),
        ({"outputs": np.zeros((K, P, N), dtype=complex)}, "outputs"),
        ({"probe_counts": np.full(K, -1)}, "probe_counts"),
        ({"probe_counts": np.full(K, 0.5)}, "probe_counts"),
        ({"probe_inputs": np.zeros((0, M + 1, N))}, "probe_inputs"),
        ({"signal__u_self": np.zeros((K, M, N + 2))}, "u_self"),
    ],
)
def test_inconsistent_arrays_are_refused(saved, tmp_path, arrays, match):
    with pytest.raises(ilc.FileFormatError, match=match):
        ilc.History.load(rewrite(saved[1], tmp_path, **arrays))


@pytest.mark.parametrize(
    ("meta", "match"),
    [
        ({"dt": "x"}, "dt"),
        ({"dt": -1}, "dt"),
        ({"dt": 0}, "dt"),
        ({"dt": True}, "dt"),
        ({"dt": 1e400}, "dt"),
        ({"law": 5}, "law"),
        ({"input_names": "u0"}, "input_names"),
        ({"input_names": ["u0"]}, "input_names"),
        ({"output_names": [5]}, "output_names"),
        ({"signals": "u_self"}, "signals"),
        ({"signals": [5]}, "signals"),
        ({"metadata": [1]}, "metadata"),
        ({"relative_degree": [1, 1]}, "relative_degree"),
    ],
)
def test_bad_metadata_fields_are_refused(saved, tmp_path, meta, match):
    with pytest.raises(ilc.FileFormatError, match=match):
        ilc.History.load(rewrite(saved[1], tmp_path, meta))


def test_dt_none_and_empty_names_are_valid(saved, tmp_path):
    back = ilc.History.load(rewrite(saved[1], tmp_path, {"dt": None, "input_names": []}))
    assert back.dt is None and back.input_names == ("u0", "u1")


def test_a_cut_file_and_an_empty_file_are_format_errors(saved, tmp_path):
    data = saved[1].read_bytes()
    for size in (0, 10, len(data) // 2, len(data) - 30):
        cut = tmp_path / f"cut{size}.npz"
        cut.write_bytes(data[:size])
        with pytest.raises(ilc.FileFormatError, match="cut"):
            ilc.History.load(cut)


def test_an_object_array_is_a_format_error(saved, tmp_path):
    with pytest.raises(ilc.FileFormatError, match="object"):
        ilc.History.load(rewrite(saved[1], tmp_path, inputs=np.array([None, 1], dtype=object)))


def _huge_member() -> bytes:
    """An .npy header claiming a (10**11, 8) float array, followed by 16 bytes."""
    buffer = stdio.BytesIO()
    header = {"descr": "<f8", "fortran_order": False, "shape": (10**11, 8)}
    np.lib.format.write_array_header_1_0(buffer, header)
    return buffer.getvalue() + bytes(16)


@pytest.mark.parametrize("compression", [zipfile.ZIP_STORED, zipfile.ZIP_DEFLATED])
def test_a_header_claiming_a_huge_array_is_refused_before_allocating(saved, tmp_path, compression):
    path = tmp_path / "huge.npz"
    with np.load(saved[1]) as data, zipfile.ZipFile(path, "w", compression) as out:
        for name in data.files:
            buffer = stdio.BytesIO()
            np.save(buffer, data[name])
            member = _huge_member() if name == "outputs" else buffer.getvalue()
            out.writestr(f"{name}.npy", member)
    with pytest.raises(ilc.FileFormatError, match="outputs"):
        ilc.History.load(path)
