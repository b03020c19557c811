"""The notebooks run from top to bottom (their own assertions included), and the outputs stored
with them are those a fresh run gives: the key numbers they print match (notebooks/execute.py)."""

import base64
import importlib.util
from pathlib import Path

import nbformat
import pytest

NOTEBOOKS = Path(__file__).resolve().parents[2] / "notebooks"
_spec = importlib.util.spec_from_file_location("notebook_execute", NOTEBOOKS / "execute.py")
nbexec = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(nbexec)

NAMES = ["01_paper_reproduction.ipynb", "02_train_and_compare.ipynb"]
MAX_PNG_BYTES = 150_000  # a figure a browser or a code host shows without trouble


def _outputs(nb):
    return [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])]


def _pngs(nb):
    return [
        base64.b64decode(o["data"]["image/png"])
        for o in _outputs(nb)
        if o.get("output_type") == "display_data" and "image/png" in o.get("data", {})
    ]


@pytest.mark.parametrize("name", NAMES)
def test_stored_outputs_are_complete_and_light(name):
    nb = nbformat.read(NOTEBOOKS / name, as_version=4)
    code = [c for c in nb.cells if c.cell_type == "code"]
    assert all(c.get("execution_count") for c in code), f"{name}: stored without outputs (run `make notebooks`)"
    assert not [o for o in _outputs(nb) if o.get("output_type") == "error"]
    assert not [o for o in _outputs(nb) if o.get("output_type") == "stream" and o.get("name") == "stderr"], (
        f"{name}: warnings or progress bars stored in the outputs"
    )
    pngs = _pngs(nb)
    assert pngs and all(p.startswith(b"\x89PNG") and len(p) < MAX_PNG_BYTES for p in pngs), [len(p) for p in pngs]
    assert not [c for c in nb.cells if "execution" in c.metadata], f"{name}: execution timings stored"
    assert len(nbexec.key_numbers(nb)) >= 10


@pytest.mark.parametrize("name", NAMES)
def test_notebook_executes_and_matches_its_stored_outputs(name, tmp_path):
    stored = nbexec.key_numbers(nbformat.read(NOTEBOOKS / name, as_version=4))
    nb = nbexec.execute(NOTEBOOKS / name, workdir=tmp_path)
    outputs = _outputs(nb)
    assert not [o for o in outputs if o.get("output_type") == "error"]
    assert _pngs(nb)
    fresh = nbexec.key_numbers(nb)
    problems = nbexec.compare_keys(stored, fresh)
    assert not problems, f"{name}: stored outputs are stale (run `make notebooks`):\n" + "\n".join(problems)


def test_key_numbers_parse_and_compare():
    nb = nbformat.v4.new_notebook()
    nb.cells = [nbformat.v4.new_code_cell("")]
    nb.cells[0].outputs = [
        nbformat.v4.new_output(
            "stream",
            name="stdout",
            text="table\n[key] Fig. 8 | success: 1.00 [0.84, 1.00] | RMSE (m): 0.333\n[key] seeds: 20/20\nnot a key: 3\n",
        )
    ]
    keys = nbexec.key_numbers(nb)
    assert keys == {"Fig. 8 / success": "1.00", "Fig. 8 / RMSE (m)": "0.333", "seeds": "20/20"}
    assert nbexec.compare_keys(keys, dict(keys)) == []
    # One unit of the last printed digit is a rounding edge; more is a change.
    assert nbexec.compare_keys(keys, {**keys, "Fig. 8 / RMSE (m)": "0.334"}) == []
    assert nbexec.compare_keys(keys, {**keys, "Fig. 8 / RMSE (m)": "0.336"}) == [
        "Fig. 8 / RMSE (m): stored '0.333', fresh '0.336'"
    ]
    assert nbexec.compare_keys(keys, {**keys, "seeds": "19/20"}) == ["seeds: stored '20/20', fresh '19/20'"]
    missing = dict(keys)
    del missing["seeds"]
    assert nbexec.compare_keys(keys, missing) == ["seeds: in the stored outputs only (stored '20/20')"]
    nb.cells[0].outputs[0]["text"] += "[key] seeds: 19/20\n"
    with pytest.raises(ValueError, match="printed twice"):
        nbexec.key_numbers(nb)
