"""The arms: the shipped model file and adding one arm to a builder.

Each robot is its own continuous `MultibodyPlant` (time_step 0) named
`robotK.plant`, its root link welded to the world at its base position.  The
controller's own model of the arm is a second, free-standing plant with its
masses scaled (`controller_model.mass_scale`), used by `InverseDynamics`.

Limits (docs/specification.md, "Limits"): no engine applies a model's joint
position limits or effort limits (the computed torque (7) acts as it is), so
the Diagram's plants drop Drake's clamp of the actuation at the effort
limits; `passed_limits` says, once per model, where a run went past them.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
from pydrake.geometry import IllustrationProperties, Rgba, Role
from pydrake.math import RigidTransform
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import BodyIndex, JointActuatorIndex, JointIndex
from pydrake.systems.framework import Context, DiagramBuilder

from drakesync.network import robot_name, system_name
from drakesync.scenario import Scenario, ScenarioError, model_path
from drakesync.style import robot_color

DEFAULT_MODEL = Path(__file__).parent / "models" / "planar_2link.urdf"

# Bases are spaced along +y so that the arms (moving in x-z planes) stand
# side by side in a picture; this does not change the dynamics.
BASE_SPACING_M = 1.0

def arm_model_file(scenario: Scenario, robot_index: int) -> Path:
    """The model file of a robot (the shipped arm unless the scenario names
    one)."""
    return model_path(scenario, robot_index) or DEFAULT_MODEL


def robots_by_model(scenario: Scenario) -> dict[str, list[int]]:
    """Robot indices (0-based) grouped by the arm model file they load, keyed
    by the file's resolved path."""
    groups: dict[str, list[int]] = {}
    for i in range(scenario.n_robots):
        groups.setdefault(str(arm_model_file(scenario, i).resolve()), []).append(i)
    return groups


def _model_key(scenario: Scenario, robot_index: int) -> str:
    """`<scenario file>: robots[i].model`, what a model file's errors start with."""
    return f"{scenario.source or scenario.name}: robots[{robot_index}].model"


def _parse_arm(plant: MultibodyPlant, model_file: Path, *, base_position, where: str,
               prefix: str | None = None):
    try:
        (instance,) = Parser(plant, model_name_prefix=prefix or "").AddModels(str(model_file))
    except Exception as e:  # Drake parse errors are RuntimeError / ValueError
        message = " ".join(str(e).split())[:300]
        raise ScenarioError(f"{where}: cannot load model '{model_file}': {message}") from None
    root = plant.get_body(plant.GetBodyIndices(instance)[0])
    plant.WeldFrames(plant.world_frame(), root.body_frame(), RigidTransform(np.asarray(base_position, float)))
    plant.Finalize()
    return instance


def _check_joints(plant: MultibodyPlant, n_joints: int, *, where: str, model_file: Path):
    counts = (plant.num_positions(), plant.num_velocities(), plant.num_actuators())
    if counts != (n_joints, n_joints, n_joints):
        raise ScenarioError(
            f"{where}: model '{model_file.name}' has {counts[0]} positions,"
            f" {counts[1]} velocities and {counts[2]} actuators; every robot needs"
            f" {n_joints} actuated joints, as many as its q0 has (synchronisation is joint by joint)")


def base_position(robot_index: int) -> np.ndarray:
    """Where robot i's base stands (m)."""
    return np.array([0.0, BASE_SPACING_M * robot_index, 0.0])


def add_arm(
    builder: DiagramBuilder, *, scenario: Scenario, robot_index: int, scene_graph=None
) -> MultibodyPlant:
    """Adds robot i's plant `robotK.plant` to `builder` (registered with
    `scene_graph` when one is given, for visualisation).

    Ports used by the network: `state` output (2n: q, v), `actuation` input
    (n, N·m), `applied_generalized_force` input (n, external torque).
    """
    model_file = arm_model_file(scenario, robot_index)
    where = _model_key(scenario, robot_index)
    plant = builder.AddSystem(MultibodyPlant(time_step=0.0))
    plant.set_name(system_name(robot_index, "plant"))
    if scene_graph is not None:
        plant.RegisterAsSourceForSceneGraph(scene_graph)
    # The prefix `robotK::` keeps geometry names (Meshcat paths) apart.
    instance = _parse_arm(plant, model_file, base_position=base_position(robot_index),
                          where=where, prefix=robot_name(robot_index))
    _check_joints(plant, scenario.n_joints, where=where, model_file=model_file)
    # Drake's plant clamps the actuation at the effort limits; the other
    # engines and the controller (7) do not, so neither does the Diagram.
    plant.RemoveAllJointActuatorEffortLimits()
    if scene_graph is not None:
        _colour_visuals(plant, instance, scene_graph, robot_color(robot_index))
        builder.Connect(plant.get_geometry_pose_output_port(),
                        scene_graph.get_source_pose_port(plant.get_source_id()))
    return plant


def _colour_visuals(plant: MultibodyPlant, instance, scene_graph, rgb) -> None:
    """Gives every visual geometry of `instance` the diffuse colour rgb."""
    inspector = scene_graph.model_inspector()
    for body_index in plant.GetBodyIndices(instance):
        for geometry in plant.GetVisualGeometriesForBody(plant.get_body(body_index)):
            props = IllustrationProperties(inspector.GetIllustrationProperties(geometry))
            props.UpdateProperty("phong", "diffuse", Rgba(*rgb, 1.0))
            scene_graph.RemoveRole(plant.get_source_id(), geometry, Role.kIllustration)
            scene_graph.AssignRole(plant.get_source_id(), geometry, props)


def make_controller_model(
    *, scenario: Scenario, robot_index: int
) -> tuple[MultibodyPlant, Context]:
    """The controller's model of robot i's arm: a finalized plant (not part of
    any Diagram) and a context whose masses are scaled by
    `controller_model.mass_scale`."""
    model_file = arm_model_file(scenario, robot_index)
    where = _model_key(scenario, robot_index)
    plant = MultibodyPlant(time_step=0.0)
    _parse_arm(plant, model_file, base_position=np.zeros(3), where=where)
    _check_joints(plant, scenario.n_joints, where=where, model_file=model_file)
    context = plant.CreateDefaultContext()
    scale = scenario.controller_model.mass_scale
    if scale != 1.0:
        for index in range(1, plant.num_bodies()):
            body = plant.get_body(BodyIndex(index))
            body.SetMass(context, scale * body.default_mass())
    return plant, context


# --- the models' limits (docs/specification.md, "Limits") ---------------------


@dataclasses.dataclass(frozen=True)
class JointLimits:
    """The limits a model declares, per joint in velocity order: `names`,
    position limits `lower`, `upper` (n,) rad and effort limits `effort`
    (n,) N·m; ±inf where it declares none."""

    names: tuple[str, ...]
    lower: np.ndarray
    upper: np.ndarray
    effort: np.ndarray


def joint_limits(plant: MultibodyPlant) -> JointLimits:
    """The limits of a finalized plant's model (its parsed values, before
    `add_arm` drops the effort limits)."""
    n = plant.num_velocities()
    names = [""] * n
    for k in range(plant.num_joints()):
        joint = plant.get_joint(JointIndex(k))
        for j in range(joint.velocity_start(), joint.velocity_start() + joint.num_velocities()):
            names[j] = joint.name()
    effort = np.full(n, np.inf)
    for k in range(plant.num_actuators()):
        actuator = plant.get_joint_actuator(JointActuatorIndex(k))
        effort[actuator.joint().velocity_start()] = actuator.effort_limit()
    return JointLimits(names=tuple(names), lower=plant.GetPositionLowerLimits(),
                       upper=plant.GetPositionUpperLimits(), effort=effort)


def _first_past(values: np.ndarray, low: np.ndarray, high: np.ndarray):
    """(sample, robot, joint) of the earliest entry of `values` (T, R, n)
    outside [low, high] (n,), or None."""
    past = np.flatnonzero((values < low) | (values > high))
    return np.unravel_index(past[0], values.shape) if past.size else None


def _bound(low: float, high: float, unit: str) -> str:
    return f"±{high:.4g} {unit}" if -low == high else f"[{low:.4g}, {high:.4g}] {unit}"


def passed_limits(*, arms, where: str, t: np.ndarray, q: np.ndarray,
                  tau: np.ndarray | None) -> list[str]:
    """One line per arm model (`Plan.arms`) whose robots' logged q (T, N, n)
    rad or τ (T, N, n) N·m (None: not logged) went past a limit the model
    declares: the robot's `robots[i].model` key, the first joint past its
    position limit and the first past its effort limit, with the time.  No
    engine applies the limits (module doc); this is what says so."""
    lines = []
    for model in arms:
        robots = np.asarray(model.robots)
        limits = joint_limits(model.plant)
        found = [("position", q, limits.lower, limits.upper, "rad")]
        if tau is not None:
            found.append(("effort", tau, -limits.effort, limits.effort, "N·m"))
        parts, first_robot = [], None
        for kind, values, low, high, unit in found:
            hit = _first_past(values[:, robots], low, high)
            if hit is None:
                continue
            k, r, j = (int(x) for x in hit)
            first_robot = robots[r] if first_robot is None else first_robot
            parts.append(f"joint '{limits.names[j]}' passes its {kind} limit {_bound(low[j], high[j], unit)}"
                         f" ({robot_name(int(robots[r]))}, t = {float(t[k]):.4g} s)")
        if parts:
            lines.append(f"{where}: robots[{first_robot}].model: {'; '.join(parts)}: no engine applies"
                         " a model's joint position or effort limits (docs/specification.md, Limits)")
    return lines
