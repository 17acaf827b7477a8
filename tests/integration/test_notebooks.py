"""The notebooks run top to bottom (converted from jupytext percent scripts, run by nbclient).

Add a notebook to NOTEBOOKS to have it executed. Each runs in a fresh temporary working
directory with the kernel ``python3``: the venv's own kernelspec
(``<venv>/share/jupyter/kernels/python3``, installed with ipykernel), whose ``python`` argv
jupyter_client replaces by the interpreter running the tests.
"""

from __future__ import annotations

from pathlib import Path

import jupytext
import nbclient
import pytest

from etid.constants import ENV_DATA_DIR, ENV_FAST

pytestmark = pytest.mark.data

NOTEBOOK_DIR = Path(__file__).resolve().parents[2] / "notebooks"
NOTEBOOKS = ["01_trials.py", "02_fit.py", "03_identify.py", "04_diagnose.py"]
KERNEL = "python3"
TIMEOUT_S = 300


@pytest.mark.parametrize("name", NOTEBOOKS)
def test_notebook_executes(
    name: str, data_dir: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    notebook = jupytext.read(NOTEBOOK_DIR / name)
    assert notebook.metadata["kernelspec"]["name"] == KERNEL
    # the kernel inherits the environment: the data folder the fixture found, fast settings
    monkeypatch.setenv(ENV_DATA_DIR, str(data_dir))
    monkeypatch.setenv("MPLBACKEND", "Agg")
    monkeypatch.setenv(ENV_FAST, "1")  # caps starts, stages and the fit window
    client = nbclient.NotebookClient(
        notebook,
        timeout=TIMEOUT_S,
        kernel_name=KERNEL,
        resources={"metadata": {"path": str(tmp_path)}},
    )
    client.execute()
    errors = [
        out
        for cell in notebook.cells
        if cell.cell_type == "code"
        for out in cell.get("outputs", [])
        if out.get("output_type") == "error"
    ]
    assert not errors
