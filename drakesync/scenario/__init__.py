"""Scenario files: the schema (`schema`), reading and the typed constructor
(`loading`), validation per section (`checks`).

`from drakesync.scenario import X` is the way in for the rest of drakesync;
every name below is re-exported from the module that defines it.
"""

from drakesync.errors import ScenarioError
from drakesync.scenario.checks import graph_components, is_directed, validate, warn_if_disconnected
from drakesync.scenario.loading import (
    apply_overrides,
    load_scenario,
    read_raw,
    scenario_from_dict,
    scenario_to_dict,
    with_overrides,
)
from drakesync.scenario.schema import (
    INTEGRATORS,
    MAX_JITTER_PERIODS,
    UNUSABLE_SCHEMES,
    Communication,
    ControllerKind,
    ControllerModel,
    DelayModel,
    Engine,
    Gains,
    GilbertElliott,
    Integrator,
    LossModel,
    NetworkConfig,
    RobotConfig,
    Scenario,
    Simulation,
    Trajectory,
    gain_matrix,
    jitter_probabilities,
    known_paths,
    loss_matrix,
    model_path,
    schedule_path,
    simulator_config,
    trajectory_vector,
    varying_links,
)
from drakesync.timegrid import is_multiple

__all__ = [
    "Communication", "ControllerKind", "ControllerModel", "DelayModel", "Engine", "Gains",
    "GilbertElliott", "INTEGRATORS", "Integrator", "LossModel", "MAX_JITTER_PERIODS", "NetworkConfig",
    "RobotConfig", "Scenario", "ScenarioError", "Simulation", "Trajectory", "UNUSABLE_SCHEMES",
    "apply_overrides", "gain_matrix", "graph_components", "is_directed", "is_multiple",
    "jitter_probabilities", "known_paths", "load_scenario", "loss_matrix", "model_path", "read_raw",
    "scenario_from_dict", "scenario_to_dict", "schedule_path", "simulator_config", "trajectory_vector",
    "validate", "varying_links", "warn_if_disconnected", "with_overrides",
]
