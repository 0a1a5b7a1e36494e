"""workflows/tour.ipynb runs top to bottom in its smoke mode (HYBRIDGRAN_SMOKE=1) in a fresh kernel."""

from pathlib import Path

import pytest

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")
pytest.importorskip("ipykernel")

TOUR = Path(__file__).resolve().parents[1] / "workflows" / "tour.ipynb"


def stream_text(cell):
    return "".join(out.get("text", "") for out in cell.get("outputs", []) if out.get("output_type") == "stream")


def test_tour_runs_in_smoke_mode(tmp_path, monkeypatch):
    monkeypatch.setenv("HYBRIDGRAN_SMOKE", "1")  # the kernel inherits this environment
    monkeypatch.setenv("MPLBACKEND", "module://matplotlib_inline.backend_inline")
    nb = nbformat.read(TOUR, as_version=4)
    # a cold Numba cache compiles the kernels in the first collapse (about a minute on 2 cores)
    client = nbclient.NotebookClient(
        nb, timeout=900, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}}
    )
    client.execute()  # raises CellExecutionError naming the cell on any error
    code = [c for c in nb.cells if c.cell_type == "code"]
    assert stream_text(code[-1]).startswith("tour done: 192 particles, runout ")
    images = [c for c in code if any("image/png" in out.get("data", {}) for out in c.get("outputs", []))]
    assert len(images) == 3  # the profiles, the final particles, the law
    assert list(tmp_path.iterdir()) == []  # out=None: the run left nothing behind
