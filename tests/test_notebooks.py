"""The notebooks in notebooks/: committed clean, thin, and they run.

Every notebook must be committed with its outputs cleared and no execution
counts, must read the short-run flag in its first code cell, and must define
no Drake systems (they import what they run from the package). The tests
marked ``notebook`` execute each notebook with nbclient in a fresh kernel,
with ``DRAKE_FORMATION_NOTEBOOK_SHORT=1`` (short durations, few samples) and
a temporary working directory; each takes about 5-15 s on 2 cores.
"""

import json
import sys
from pathlib import Path

import pytest

NOTEBOOK_DIR = Path(__file__).resolve().parents[1] / "notebooks"
NOTEBOOKS = sorted(NOTEBOOK_DIR.glob("*.ipynb"))
SHORT_FLAG = 'SHORT = os.environ.get("DRAKE_FORMATION_NOTEBOOK_SHORT") == "1"'
CELL_TIMEOUT = 300  # s, per cell

CLEAR_HINT = """clear it before committing, from the repository root:

jupyter nbconvert --clear-output --inplace notebooks/*.ipynb

or, without Jupyter:

python - notebooks/*.ipynb <<'EOF'
import sys, nbformat
for path in sys.argv[1:]:
    nb = nbformat.read(path, as_version=4)
    for cell in nb.cells:
        if cell.cell_type == "code":
            cell.outputs, cell.execution_count = [], None
            cell.metadata.pop("execution", None)
    nbformat.write(nb, path)
EOF
"""


def _cells(path: Path) -> list[dict]:
    with open(path, encoding="utf-8") as f:
        return json.load(f)["cells"]


def _source(cell: dict) -> str:
    source = cell.get("source", "")
    return "".join(source) if isinstance(source, list) else source


def _code_cells(path: Path) -> list[dict]:
    return [cell for cell in _cells(path) if cell["cell_type"] == "code"]


def test_there_are_notebooks():
    assert NOTEBOOKS, f"no notebooks found in {NOTEBOOK_DIR}"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_notebook_is_committed_with_outputs_cleared(path):
    dirty = [
        f"cell {k} ({len(cell.get('outputs', []))} outputs, "
        f"execution_count {cell.get('execution_count')!r})"
        for k, cell in enumerate(_cells(path))
        if cell["cell_type"] == "code"
        and (cell.get("outputs") or cell.get("execution_count") is not None)
    ]
    assert not dirty, (
        f"{path.name} holds outputs or execution counts in {', '.join(dirty)}; "
        + CLEAR_HINT
    )


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_notebook_reads_the_short_flag_in_its_first_code_cell(path):
    cells = _code_cells(path)
    assert cells, f"{path.name} has no code cells"
    assert SHORT_FLAG in _source(cells[0]), (
        f"{path.name}: the first code cell must contain {SHORT_FLAG!r}, so that "
        "the test suite can run it short"
    )


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_notebook_defines_no_systems(path):
    offending = [
        k
        for k, cell in enumerate(_code_cells(path))
        if "LeafSystem" in _source(cell) or "DiagramBuilder" in _source(cell)
    ]
    assert not offending, (
        f"{path.name}: code cells {offending} build Drake systems; notebooks "
        "must import what they simulate from drake_formation"
    )


@pytest.mark.notebook
@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_notebook_executes_in_short_mode(path, tmp_path, monkeypatch):
    nbformat = pytest.importorskip("nbformat")
    nbclient = pytest.importorskip("nbclient")
    pytest.importorskip("ipykernel")
    # The kernel inherits this process's environment.
    monkeypatch.setenv("DRAKE_FORMATION_NOTEBOOK_SHORT", "1")
    # Prefer the kernelspec of this environment (whose "python" jupyter_client
    # replaces with sys.executable) over one in the user's Jupyter folder.
    monkeypatch.setenv("JUPYTER_PREFER_ENV_PATH", "1")
    notebook = nbformat.read(path, as_version=4)
    client = nbclient.NotebookClient(
        notebook,
        timeout=CELL_TIMEOUT,
        kernel_name="python3",
        resources={"metadata": {"path": str(tmp_path)}},
    )
    try:
        client.execute()
    except nbclient.exceptions.CellExecutionError as error:
        pytest.fail(f"{path.name} failed (kernel of {sys.executable}):\n{error}")
    drawn, blank = _figure_outputs(notebook)
    assert not blank, (
        f"{path.name}: code cells {blank} show a figure as text only "
        "(no image): select an inline backend (%matplotlib inline)"
    )
    assert drawn, f"{path.name} shows no figure"


def _figure_outputs(notebook) -> tuple:
    """(the code cells that show an image, those that show a Figure's text
    repr without one)."""
    drawn, blank = [], []
    for k, cell in enumerate(notebook.cells):
        for output in cell.get("outputs", []):
            data = output.get("data", {})
            if "image/png" in data or "image/svg+xml" in data:
                drawn.append(k)
            elif data.get("text/plain", "").startswith("<Figure size"):
                blank.append(k)
    return drawn, blank
