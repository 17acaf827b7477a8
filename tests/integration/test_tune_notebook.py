"""The tuner displays inside Jupyter: ``notebooks/05_tune.py`` runs top to bottom in a kernel
(nbclient) and its display cell carries Panel's output (the page's model, for the browser's
Jupyter front end to render)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

pytest.importorskip("panel", reason="etid tune needs the [tune] extra (panel, bokeh)")

import jupytext
import nbclient

NOTEBOOK = Path(__file__).resolve().parents[2] / "notebooks" / "05_tune.py"
PANEL_MIME = "application/vnd.holoviews_exec.v0+json"


def test_the_tuner_notebook_displays_the_page(tmp_path: Path) -> None:
    notebook = jupytext.read(NOTEBOOK)
    client = nbclient.NotebookClient(
        notebook,
        timeout=300,
        kernel_name="python3",
        resources={"metadata": {"path": str(tmp_path)}},
    )
    client.execute()
    outputs = [out for cell in notebook.cells if cell.cell_type == "code" for out in cell.outputs]
    assert not [out for out in outputs if out.get("output_type") == "error"]
    displays = [out for out in outputs if PANEL_MIME in out.get("data", {})]
    page = [out["data"]["text/html"] for out in displays if "tune-sim" in out["data"]["text/html"]]
    assert len(page) == 1, "the page's display is missing"
    # the page's Bokeh models went out with it: the sliders and the simulation source
    for name in ("tune-slider-Psource", "tune-slider-flow_gain", "tune-panel-pressure"):
        assert name in page[0]
    # the code cell moved a slider: the read-out's pressure RMSE changed
    rmse = ast.literal_eval(outputs[-1]["data"]["text/plain"])
    before, after = rmse["pressure_kPa"]
    assert before != after
