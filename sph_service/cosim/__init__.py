"""Co-simulation: the engine stepped by a master (FMI 2.0 semantics, no FMI library)."""

from .adapter import CoSimError, CoSimulation, StepDiverged
from .variables import VARIABLES, describe, markdown_table

__all__ = ["CoSimError", "CoSimulation", "StepDiverged", "VARIABLES", "describe", "markdown_table"]
