"""Plants: the model (A, B_v, C, B, Ts, names, faults), the actuator condition, plant files, Python systems.

Modules: ``actuators``, ``faultparams``, ``files``, ``from_python``, ``keys``, ``model``, ``reader``,
``realization``, ``step``.  The names below are loaded on first use (importing the package imports none of
its modules), so a worker pays only for what it asks.
"""

from doa.core.lazy import lazy_exports

_EXPORTS = {
    "ActuatorCondition": "actuators",
    "check_detection_delay": "actuators",
    "nominal_condition": "actuators",
    "FAULT_PARAMS": "faultparams",
    "apply_fault_params": "faultparams",
    "check_fault_params": "faultparams",
    "derive_fault": "faultparams",
    "available_plants": "files",
    "plant_entries": "files",
    "set_plants_dirs": "files",
    "MAX_DELAY": "keys",
    "MAX_HORIZON": "keys",
    "Plant": "model",
    "load_plant": "model",
    "plant_label": "model",
    "resolve_plant": "model",
    "EFFECTIVENESS_KINDS": "reader",
    "MODEL_KINDS": "reader",
    "key_tables": "reader",
    "read_plant": "reader",
    "transfer_matrix_ss": "realization",
    "zoh": "realization",
    "PlantStep": "step",
    "attainable_range": "step",
}

__getattr__, __dir__, __all__ = lazy_exports(__name__, _EXPORTS)
