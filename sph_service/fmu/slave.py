"""The FMI 2.0 co-simulation slave: pythonfmu's face of the co-simulation adapter.

``sph-service fmu build`` copies this file into the FMU as its model script, so it
imports only by absolute names. The FMU runs inside the host's Python interpreter
(pythonfmu's binary embeds none) and imports ``sph_service`` there. The build records
the directory that held sph_service in ``resources/sph_service_path.txt``; that
directory comes first while it still holds sph_service, so an FMU runs the engine it
was built from, and otherwise (an FMU copied to another machine) the host's installed
sph_service does. A host process that has imported sph_service already keeps its own.

How pythonfmu 0.7 maps Python onto FMI status codes, and what this slave makes of it:

- an exception escaping any method is ``fmi2Fatal``, and the instance is gone. So
  nothing here raises except :meth:`exit_initialization_mode` for a scene that cannot
  be built (fatal is the truth there) and a corrupt FMU state;
- ``do_step`` returning False is ``fmi2Discard`` with ``fmi2LastSuccessfulTime`` at the
  step's start: a diverged step is rolled back to exactly there, and its reason goes to
  the FMI logger with status ``fmi2Error``;
- a refused value is not taken, the reason is logged with status ``fmi2Error`` at
  once, and the next ``fmi2DoStep`` returns ``fmi2Discard`` until a valid value is set.
"""

import sys
import traceback
from pathlib import Path

#: file in the FMU's resources naming the directory that holds sph_service
ENGINE_PATH_FILE = "sph_service_path.txt"


def _find_engine():
    """Put the recorded sph_service first on sys.path, unless one is loaded already."""
    recorded = Path(__file__).resolve().with_name(ENGINE_PATH_FILE)
    if "sph_service" not in sys.modules and recorded.is_file():
        root = recorded.read_text().strip()
        if (Path(root) / "sph_service" / "cosim" / "adapter.py").is_file() and root not in sys.path:
            sys.path.insert(0, root)
    try:
        import sph_service.cosim  # noqa: F401
    except ImportError as exc:
        raise ImportError(
            f"the SphGranular FMU needs sph_service (with sph_service.cosim) in the host's Python: "
            f"install sph-service there or put its directory on PYTHONPATH ({exc})"
        ) from exc


_find_engine()

from xml.etree.ElementTree import Element, SubElement  # noqa: E402

from pythonfmu import (  # noqa: E402
    Boolean, Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability, Integer, Real, String,
)
from pythonfmu.default_experiment import DefaultExperiment  # noqa: E402
from pythonfmu.enums import Fmi2Status  # noqa: E402

import sph_service  # noqa: E402
from sph_service.cosim.adapter import CoSimError, CoSimulation, StepDiverged  # noqa: E402
from sph_service.cosim.variables import VARIABLES  # noqa: E402

#: SI base-unit exponents (and factor) of every unit in the variables table
UNITS = {
    "s": {"s": "1"},
    "m": {"m": "1"},
    "m/s": {"m": "1", "s": "-1"},
    "m/s2": {"m": "1", "s": "-2"},
    "deg": {"rad": "1", "factor": repr(3.141592653589793 / 180.0)},
    "Pa": {"kg": "1", "m": "-1", "s": "-2"},
    "J/m": {"kg": "1", "m": "1", "s": "-2"},
}

_TYPES = {"Real": Real, "Integer": Integer, "Boolean": Boolean, "String": String}


class SphGranular(Fmi2Slave):
    author = "sph-service"
    description = "Granular-flow SPH (Potapov & Reshetnikova 2021 composite kernel): 2D column collapse"
    version = "0.1.0"
    license = "MIT"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.default_experiment = DefaultExperiment(start_time=0.0, stop_time=1.6, step_size=0.01)
        self.cosim = CoSimulation()
        self.start_time = 0.0
        self.refused = {}  # variable -> reason, until a valid value is set
        for var in VARIABLES:
            self.register_variable(self._scalar(var))

    def _scalar(self, var):
        kw = dict(
            causality=getattr(Fmi2Causality, var.causality),
            variability=getattr(Fmi2Variability, var.variability),
            description=f"{var.description} [{var.unit}]",
            getter=lambda name=var.name: self.cosim.get(name),
            setter=lambda value, name=var.name: self._set(name, value),
        )
        if var.causality == "output":
            kw["initial"] = Fmi2Initial.calculated
        return _TYPES[var.type](var.name, **kw)

    # ------------------------------------------------------------------ logging
    def _log(self, message, status=Fmi2Status.ok):
        # the FMI logger takes the message as a printf format
        self.log(str(message).replace("%", "%%"), status)

    def _set(self, name, value):
        try:
            self.cosim.set(name, value)
        except CoSimError as exc:
            self.refused[name] = str(exc)
            self._log(f"refused: {exc}", Fmi2Status.error)
        else:
            self.refused.pop(name, None)

    # ------------------------------------------------------------------ life cycle
    def setup_experiment(self, start_time=0.0, stop_time=None, tolerance=None):
        self.start_time = float(start_time)

    def exit_initialization_mode(self):
        try:
            self.cosim.exit_initialisation(self.start_time)
        except CoSimError as exc:
            self._log(str(exc), Fmi2Status.error)
            raise
        sim = self.cosim.sim
        engine = Path(sph_service.__file__).parent
        self._log(f"scene {self.cosim.scene.name}: {sim.n} grains, pipeline {', '.join(sim.meta.pipeline)}; "
                  f"settling time {self.cosim.settling_time:g} s; engine {engine}")  # fmt: skip

    def do_step(self, current_time, step_size):
        if self.refused:
            self._log("step refused: " + "; ".join(self.refused.values()), Fmi2Status.error)
            return False
        try:
            self.cosim.do_step(current_time, step_size)
        except StepDiverged as exc:
            self._log(f"diverged: {exc}", Fmi2Status.error)
            return False
        except CoSimError as exc:
            self._log(f"step refused: {exc}", Fmi2Status.error)
            return False
        except Exception:  # a bug: report it, keep the master alive
            self._log(f"internal error in do_step:\n{traceback.format_exc()}", Fmi2Status.error)
            return False
        return True

    def terminate(self):
        self.cosim.terminate()

    # ------------------------------------------------------------------ FMU state
    def _get_fmu_state(self):
        return self.cosim.get_state()

    def _set_fmu_state(self, state):
        try:
            self.cosim.set_state(state)
        except CoSimError as exc:
            self._log(str(exc), Fmi2Status.error)
            raise
        self.refused.clear()

    @staticmethod
    def _fmu_state_to_bytes(state):
        return bytes(state)

    @staticmethod
    def _fmu_state_from_bytes(data):
        return bytes(data)

    # ------------------------------------------------------------------ model description
    def to_xml(self, model_options=dict()):  # noqa: B006 (pythonfmu's signature)
        """pythonfmu's description plus units, ranges and ModelStructure/InitialUnknowns
        (the outputs are calculated from the scene at initialisation)."""
        root = super().to_xml(model_options)
        units = Element("UnitDefinitions")
        for name, base in UNITS.items():
            SubElement(SubElement(units, "Unit", name=name), "BaseUnit", base)
        root.insert(list(root).index(root.find("CoSimulation")) + 1, units)  # the schema's order
        table = {v.name: v for v in VARIABLES}
        for node in root.find("ModelVariables"):
            var = table[node.get("name")]
            typed = node.find(var.type)
            if var.unit in UNITS:
                typed.set("unit", var.unit)
            for key in ("min", "max"):
                if getattr(var, key) is not None:
                    typed.set(key, repr(float(getattr(var, key))))
        structure = root.find("ModelStructure")
        outputs = structure.find("Outputs")
        if outputs is not None:
            initial = SubElement(structure, "InitialUnknowns")
            for unknown in outputs:
                SubElement(initial, "Unknown", index=unknown.get("index"))
        return root
