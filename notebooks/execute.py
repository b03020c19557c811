"""Execute the notebooks and store their outputs in place (``make notebooks``).

    python notebooks/execute.py [NAME.ipynb ...]      # default: every notebooks/*.ipynb

Each notebook runs top to bottom in a fresh kernel (nbclient) under :data:`RUN_ENV`, the same
settings ``tests/project/test_notebooks.py`` runs it with: a fixed hash seed, the training budget of the
test, the inline backend. The notebooks seed everything else themselves and draw their figures
at a modest resolution (PNG of a few tens of kB, light enough for a browser or a code host).
Volatile metadata (execution timings, the Python version) and the stderr streams (progress
bars, warnings, log lines naming temporary folders) are stripped and the stdout chunks of a
cell joined, so re-running an unchanged notebook changes nothing in it.

Key numbers: a notebook prints the numbers it stands for as lines ``[key] NAME: VALUE`` or
``[key] WHAT | NAME: VALUE | NAME: VALUE ...`` (the value is the first word after the colon; an
interval after it is for the reader). :func:`key_numbers` reads them back from a notebook's
outputs, and the test compares the stored ones with a fresh run's (:func:`compare_keys`), so the
stored outputs cannot go stale.
"""

from __future__ import annotations

import math
import os
import re
import sys
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path

import nbformat
from nbclient import NotebookClient

HERE = Path(__file__).resolve().parent
RUN_ENV = {
    "PYTHONHASHSEED": "0",
    "MPLBACKEND": "module://matplotlib_inline.backend_inline",
    "FORMATION_NB_TIMESTEPS": "5000",  # notebook 02's training budget (its default is for a real run)
    "FORMATION_NB_PROGRESS": "0",  # progress bars are noise in stored outputs
}
KEY_LINE = re.compile(r"^\[key\] (?P<body>.+)$", re.MULTILINE)
FIELD = re.compile(r"^(?P<name>[^:]+): (?P<value>\S+)")
NUMBER = re.compile(r"^-?\d+(?:\.(?P<decimals>\d+))?$")
CELL_TIMEOUT_S = 600


@contextmanager
def _environment(env: dict[str, str]) -> Iterator[None]:
    saved = {k: os.environ.get(k) for k in env}
    os.environ.update(env)
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def execute(path: Path, workdir: Path | None = None) -> nbformat.NotebookNode:
    """Run the notebook at ``path`` in a fresh kernel (cwd ``workdir``, default its folder) and
    return it with its outputs, cleaned (:func:`clean`). Raises nbclient's CellExecutionError
    naming the cell if any cell fails."""
    nb = nbformat.read(path, as_version=4)
    with _environment(RUN_ENV):
        NotebookClient(
            nb,
            timeout=CELL_TIMEOUT_S,
            kernel_name="python3",
            record_timing=False,
            resources={"metadata": {"path": str(workdir or path.parent)}},
        ).execute()
    return clean(nb)


def clean(nb: nbformat.NotebookNode) -> nbformat.NotebookNode:
    """Strip what changes from run to run without the results changing."""
    nb.metadata.pop("widgets", None)
    nb.metadata.get("language_info", {}).pop("version", None)
    for cell in nb.cells:
        cell.metadata.pop("execution", None)
        cell.metadata.pop("ExecuteTime", None)
        if cell.cell_type == "code":
            # stderr holds progress bars, warnings and log lines naming temporary folders; stdout
            # arrives in chunks that depend on timing: one stream output per run of prints.
            outputs: list = []
            for o in cell.outputs:
                if o.output_type == "stream" and o.name == "stderr":
                    continue
                if o.output_type == "stream" and outputs and outputs[-1].output_type == "stream":
                    outputs[-1].text = "".join(outputs[-1].text) + "".join(o.text)
                else:
                    outputs.append(o)
            cell.outputs = outputs
    return nb


def outputs_text(nb: nbformat.NotebookNode) -> str:
    """Everything the code cells printed (stdout and plain-text results), in order."""
    parts = []
    for cell in nb.cells:
        if cell.cell_type != "code":
            continue
        for o in cell.get("outputs", []):
            if o.get("output_type") == "stream" and o.get("name") == "stdout":
                parts.append(o.get("text", ""))
            elif o.get("output_type") in ("execute_result", "display_data"):
                parts.append(o.get("data", {}).get("text/plain", ""))
    return "\n".join(parts)


def key_numbers(nb: nbformat.NotebookNode) -> dict[str, str]:
    """``{NAME: VALUE}`` (``{"WHAT / NAME": VALUE}`` for a line with ``|``) of every ``[key]`` line
    the notebook printed; a malformed line, or a name printed twice, raises ValueError."""
    found: dict[str, str] = {}
    for m in KEY_LINE.finditer(outputs_text(nb)):
        parts = [p.strip() for p in m["body"].split(" | ")]
        prefix, fields = (parts[0] + " / ", parts[1:]) if len(parts) > 1 else ("", parts)
        for f in fields:
            fm = FIELD.match(f)
            if not fm:
                raise ValueError(f"key line {m[0]!r}: {f!r} is not 'NAME: VALUE'")
            name = prefix + fm["name"].strip()
            if name in found:
                raise ValueError(f"key {name!r} printed twice ({found[name]!r} and {fm['value']!r})")
            found[name] = fm["value"]
    return found


def values_agree(stored: str, fresh: str) -> bool:
    """Equal as printed, or numbers within one unit of the last printed digit (a value on a
    rounding edge may print either way on another machine's floating point)."""
    if stored == fresh:
        return True
    a, b = NUMBER.match(stored), NUMBER.match(fresh)
    if not (a and b):
        return False
    decimals = max(len(a["decimals"] or ""), len(b["decimals"] or ""))
    return math.isclose(float(stored), float(fresh), rel_tol=0.0, abs_tol=1.01 * 10.0**-decimals)


def compare_keys(stored: dict[str, str], fresh: dict[str, str]) -> list[str]:
    """What differs between two runs' key numbers, one line each (empty when they agree)."""
    problems = [f"{k}: in the stored outputs only (stored {stored[k]!r})" for k in sorted(set(stored) - set(fresh))]
    problems += [f"{k}: in the fresh run only (fresh {fresh[k]!r})" for k in sorted(set(fresh) - set(stored))]
    problems += [
        f"{k}: stored {stored[k]!r}, fresh {fresh[k]!r}"
        for k in sorted(set(stored) & set(fresh))
        if not values_agree(stored[k], fresh[k])
    ]
    return problems


def main(argv: Sequence[str] | None = None) -> int:
    names = list(sys.argv[1:] if argv is None else argv) or sorted(p.name for p in HERE.glob("*.ipynb"))
    for name in names:
        path = HERE / Path(name).name
        if not path.exists():
            raise SystemExit(f"no notebook {path}; valid: {sorted(p.name for p in HERE.glob('*.ipynb'))}")
        nb = execute(path)
        nbformat.write(nb, path)
        print(f"{path.name}: {len(key_numbers(nb))} key numbers, {path.stat().st_size / 1024:.0f} kB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
