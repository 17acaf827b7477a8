"""The seed's manual procedure (§5, "Parameter Estimation from Data") as a guided sequence.

Each :class:`Step` carries the seed's own words (its title, "Data Focus" and "Procedure"),
the panel to look at and the sliders to move. :class:`Guide` walks through them: ``done``
moves on, ``skip`` moves on and marks the step skipped, ``back`` returns, ``restart`` goes
back to step 1 ("go back and repeat the procedure", step 5).

>>> guide = Guide()
>>> guide.current.title
'Adjust load line pressure intercept.'
>>> guide.skip().current.sliders
('PBA_static', 'PHalt_dyn')
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

PANEL_PHASE = "phase"
PANEL_FLOW = "flow"
PANEL_PRESSURE = "pressure"
PANEL_LENGTH = "length"
PANEL_VOLUMES = "volumes"
PANEL_VELOCITY = "velocity"
PANELS = (PANEL_PHASE, PANEL_FLOW, PANEL_PRESSURE, PANEL_LENGTH, PANEL_VOLUMES, PANEL_VELOCITY)
"""The six panels of the seed's figures, in the 3 × 2 layout's reading order (as
``etid plot``): phase plot | flow, pressure | length, volumes and mode | velocity."""

TODO, DONE, SKIPPED = "todo", "done", "skipped"


@dataclass(frozen=True)
class Step:
    """One step of seed §5: its words, the panel to look at, the sliders to move."""

    number: int
    title: str
    focus: str
    """The seed's "Data Focus" (its panel names refer to the seed's figures)."""
    procedure: str
    """The seed's "Procedure", verbatim."""
    panel: str | None
    """The panel the focus names (None: all of them)."""
    sliders: tuple[str, ...]
    """The registry names of the parameters the procedure moves."""


SEED_INTRO = (
    "We can then use the following procedure to iteratively tune some of the model "
    "parameters to match a particular experimental run."
)

STEPS: tuple[Step, ...] = (
    Step(
        1,
        "Adjust load line pressure intercept.",
        "Pressure/Flow curves (upper left)",
        "Adjust Psource_SIu to move the load line and sim trajectory (they should overlap) up "
        "and down. Adjust Rsource_SIu to adjust its slope (higher values slope down more).",
        PANEL_PHASE,
        ("Psource", "Rsource"),
    ),
    Step(
        2,
        "Adjust stop-start thresholds.",
        "Pressure-Time curves (middle left)",
        "Adjust PBA_static up or down to match the pressure peaks in experiment (green "
        "dashed). Adjust PHalt_dyn up or down to match the pressure valleys.",
        PANEL_PRESSURE,
        ("PBA_static", "PHalt_dyn"),
    ),
    Step(
        3,
        "Adjust threshold taper.",
        "Pressure-Time curves (middle left)",
        "Adjust Threshold Taper up or down to speed or slow down convergence of the thresholds.",
        PANEL_PRESSURE,
        ("threshold_taper",),
    ),
    Step(
        4,
        "Adjust Friction or drag",
        "Length-Time curves (middle right)",
        "Adjust the viscus drag constant of tubing (K_drag) up or down to match the overall "
        "slope of the data trace. Adjust max tubing length (Lmax) to match stopping point of "
        "data.",
        PANEL_LENGTH,
        ("Kdrag", "Lmax"),
    ),
    Step(
        5,
        "Experiment with other parameters or go back and repeat the procedure.",
        "all panels",
        "Experiment with other parameters or go back and repeat the procedure.",
        None,
        ("K2drag", "ET_Res_ratio", "Tau_coulomb"),
    ),
)
"""Seed §5, steps 1–5, in its words (its spelling, "viscus", kept). The seed names the
author's keys (Psource_SIu, Rsource_SIu, Threshold Taper, K_drag); etid's names are
Psource, Rsource, threshold_taper and Kdrag. Step 5's "other parameters" are the free
parameters no earlier step moves."""


class Guide:
    """Where a user is in the procedure; each step is ``todo``, ``done`` or ``skipped``.

    ``index`` runs from 0 to ``len(steps)``; ``index == len(steps)`` is the end (no step
    highlighted). Methods return the guide, so calls chain.
    """

    def __init__(self, steps: Sequence[Step] = STEPS) -> None:
        if not steps:
            raise ValueError("a guide needs at least one step")
        self.steps = tuple(steps)
        self.index = 0
        self.status = [TODO] * len(self.steps)

    @property
    def finished(self) -> bool:
        return self.index >= len(self.steps)

    @property
    def current(self) -> Step | None:
        return None if self.finished else self.steps[self.index]

    @property
    def panel(self) -> str | None:
        """The panel to highlight (None at the end or on a step about all panels)."""
        step = self.current
        return None if step is None else step.panel

    @property
    def sliders(self) -> tuple[str, ...]:
        """The sliders to highlight."""
        step = self.current
        return () if step is None else step.sliders

    def done(self) -> Guide:
        """Mark the current step done and move to the next."""
        if not self.finished:
            self.status[self.index] = DONE
            self.index += 1
        return self

    def skip(self) -> Guide:
        """Mark the current step skipped and move to the next."""
        if not self.finished:
            self.status[self.index] = SKIPPED
            self.index += 1
        return self

    def back(self) -> Guide:
        """Return to the previous step (its status is kept until it is done or skipped)."""
        self.index = max(0, self.index - 1)
        return self

    def go(self, index: int) -> Guide:
        """Jump to a step (0-based)."""
        if not 0 <= index <= len(self.steps):
            raise ValueError(f"step index {index}: expected 0..{len(self.steps)}")
        self.index = index
        return self

    def restart(self) -> Guide:
        """Back to step 1, every step to do again ("go back and repeat the procedure")."""
        self.index = 0
        self.status = [TODO] * len(self.steps)
        return self
