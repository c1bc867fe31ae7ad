"""Profiling the compiled controller: cost per simulated second and per
derivative evaluation against the number of robots N.

    .venv/bin/python benchmarks/profile_compiled.py sim --robots 3 10 30 100
    .venv/bin/python benchmarks/profile_compiled.py derivs --robots 3 10 30 100
    .venv/bin/python benchmarks/profile_compiled.py floor --robots 3 10 30 100

`sim` runs `simulate`-like Simulator runs (no Python monitor) and reports
CPU seconds (process time, robust to other jobs on the machine) per simulated
second, integrator steps and derivative evaluations.  `derivs` times the
Diagram's time derivatives alone (state perturbed before each call so that
no cache entry survives), per robot.  `floor` measures what issue 7's
targets sit on: N plants alone, and N plants each driven by its
InverseDynamics (desired acceleration a constant), with no controller, no
delay line and no logging; the derivative cost per robot, and the cost per
simulated second of RK3 with a fixed 10 ms step (3 evaluations per period,
the least any RK3 run of the Diagram can take).  Networks are rings (each robot linked
to its two neighbours, K = 0.4) unless `drakesync.random_networks.random_network`
exists and `--random` is given.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator

from drakesync.diagram import build_network
from drakesync.scenario import Scenario, load_scenario, scenario_from_dict, simulator_config, with_overrides


def ring_scenario(n_robots: int, *, delay: float = 0.5, model: str = "paper",
                  controller: str = "compiled") -> Scenario:
    """A ring of n_robots planar 2-link arms, K = 0.4 on each edge."""
    K = np.zeros((n_robots, n_robots))
    for i in range(n_robots):
        j = (i + 1) % n_robots
        if i != j:
            K[i, j] = K[j, i] = 0.4
    rng = np.random.default_rng(n_robots)
    return scenario_from_dict({
        "name": f"ring{n_robots}",
        "robots": [{"name": f"robot{i + 1}", "q0": rng.uniform(-2.5, 2.5, 2).tolist()}
                   for i in range(n_robots)],
        "gains": {"kp": 15.0, "kd": 20.0, "lambda": 2.0},
        "network": {"weights": K.tolist()},
        "communication": {"delay": delay, "period": 0.01, "model": model},
        "simulation": {"duration": 30.0, "controller": controller},
    })


def network_scenario(n_robots: int, args) -> Scenario:
    if n_robots == 3 and args.paper3:
        s = load_scenario(_paper_path())
    elif args.random:
        from drakesync.random_networks import random_network
        s = random_network(n_robots, seed=args.seed)
    else:
        s = ring_scenario(n_robots)
    overrides = {"simulation.controller": args.controller,
                 "communication.delay": args.delay, "communication.model": args.model}
    if args.scheme:
        overrides["simulation.integrator.scheme"] = args.scheme
    if args.accuracy:
        overrides["simulation.integrator.accuracy"] = args.accuracy
    if args.max_step:
        overrides["simulation.integrator.max_step"] = args.max_step
    if args.fixed:
        overrides["simulation.integrator.error_control"] = False
    return with_overrides(s, overrides)


def _paper_path():
    from pathlib import Path
    return Path(__file__).resolve().parents[1] / "diagrams" / "paper.yaml"


def run_sim(scenario, duration: float, *, logging: bool = True) -> dict:
    net = build_network(scenario, logging=logging)
    simulator = Simulator(net.diagram)
    ApplySimulatorConfig(simulator_config(scenario.simulation.integrator), simulator)
    context = simulator.get_mutable_context()
    net.set_initial_conditions(context)
    net.fix_unconnected_inputs(context)
    simulator.Initialize()
    cpu, wall = time.process_time(), time.perf_counter()
    simulator.AdvanceTo(duration)
    cpu, wall = time.process_time() - cpu, time.perf_counter() - wall
    integrator = simulator.get_integrator()
    q = np.concatenate([p.GetPositions(p.GetMyContextFromRoot(context)) for p in net.plants])
    return {"cpu_per_sim_s": cpu / duration, "wall_per_sim_s": wall / duration,
            "steps": integrator.get_num_steps_taken(),
            "derivs": integrator.get_num_derivative_evaluations(),
            "us_per_deriv": 1e6 * cpu / max(1, integrator.get_num_derivative_evaluations()),
            "q_final": q}


def _derivative_cost(diagram, context, repeats: int, chunk: int) -> list[float]:
    """CPU seconds per `CalcTimeDerivatives` after a change of time and
    state, one figure per chunk of `chunk` evaluations."""
    derivatives = diagram.AllocateTimeDerivatives()
    x = context.get_continuous_state_vector().CopyToVector()
    times = []
    for k in range(max(1, repeats // chunk)):
        start = time.process_time()
        for j in range(chunk):
            x[0] += 1e-9
            context.SetTimeAndContinuousState(1e-6 * (k * chunk + j), x)
            diagram.CalcTimeDerivatives(context, derivatives)
        times.append((time.process_time() - start) / chunk)
    return times


def time_derivatives(scenario, repeats: int, *, chunk: int = 10) -> tuple[float, float]:
    """CPU µs per evaluation of the Diagram's time derivatives, after a
    change of time and state (as in an integrator stage): (minimum, median)
    over chunks of `chunk` evaluations.  The minimum is the cost without
    interference from other processes on the machine."""
    net = build_network(scenario, logging=False)
    diagram = net.diagram
    context = diagram.CreateDefaultContext()
    net.set_initial_conditions(context)
    net.fix_unconnected_inputs(context)
    times = _derivative_cost(diagram, context, repeats, chunk)
    return 1e6 * min(times), 1e6 * float(np.median(times))


def plant_floor(scenario, *, inverse_dynamics: bool, repeats: int) -> tuple[float, float]:
    """(CPU µs per derivative evaluation, CPU s per simulated second with
    RK3 fixed at 10 ms) of the scenario's arms alone: one plant per arm,
    each driven by its own InverseDynamics (as in `build_network`) or by a
    constant torque."""
    from pydrake.systems.analysis import SimulatorConfig
    from pydrake.systems.controllers import InverseDynamics
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import ConstantVectorSource

    from drakesync import arm
    builder = DiagramBuilder()
    source = builder.AddSystem(ConstantVectorSource(np.zeros(scenario.n_joints)))
    plants, models = [], []
    for i in range(scenario.n_robots):
        plant = arm.add_arm(builder, scenario=scenario, robot_index=i)
        plants.append(plant)
        if inverse_dynamics:
            model_plant, model_context = arm.make_controller_model(scenario=scenario, robot_index=i)
            models.append((model_plant, model_context))
            inv = builder.AddSystem(InverseDynamics(model_plant, plant_context=model_context))
            builder.Connect(plant.get_state_output_port(), inv.get_input_port_estimated_state())
            builder.Connect(source.get_output_port(), inv.get_input_port_desired_acceleration())
            builder.Connect(inv.get_output_port_generalized_force(), plant.get_actuation_input_port())
        else:
            builder.Connect(source.get_output_port(), plant.get_actuation_input_port())
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    for plant in plants:
        plant.get_applied_generalized_force_input_port().FixValue(
            plant.GetMyMutableContextFromRoot(context), np.zeros(scenario.n_joints))
    per_eval = min(_derivative_cost(diagram, context, repeats, 10))
    simulator = Simulator(diagram, context)
    ApplySimulatorConfig(SimulatorConfig(integration_scheme="runge_kutta3", max_step_size=0.01,
                                         use_error_control=False), simulator)
    simulator.Initialize()
    duration = 2.0
    start = time.process_time()
    simulator.AdvanceTo(duration)
    return 1e6 * per_eval, (time.process_time() - start) / duration


INTEGRATOR_CHOICES = [
    # (scheme, error_control, accuracy, max_step)
    ("runge_kutta3", True, 1e-8, 0.01),
    ("runge_kutta3", True, 1e-6, 0.01),
    ("runge_kutta3", True, 1e-4, 0.01),
    ("runge_kutta3", True, 3e-4, 0.01),
    ("runge_kutta3", True, 1e-3, 0.01),
    ("runge_kutta3", True, 3e-3, 0.01),
    ("runge_kutta3", False, None, 0.01),
    ("runge_kutta2", False, None, 0.01),
    ("runge_kutta2", False, None, 0.005),
    ("runge_kutta5", False, None, 0.01),
    ("runge_kutta5", True, 1e-6, 0.01),
    ("bogacki_shampine3", True, 1e-6, 0.01),
    ("bogacki_shampine3", False, None, 0.01),
]
REFERENCE = ("runge_kutta5", True, 1e-12, 0.001)


def _with_integrator(scenario, choice):
    scheme, error_control, accuracy, max_step = choice
    overrides = {"simulation.integrator.scheme": scheme,
                 "simulation.integrator.error_control": error_control,
                 "simulation.integrator.max_step": max_step}
    if accuracy is not None:
        overrides["simulation.integrator.accuracy"] = accuracy
    return with_overrides(scenario, overrides)


def compare_integrators(scenario, duration: float) -> None:
    """Cost and error (max |q − q_ref| over the logged samples) of each
    integrator choice against a tight RK5 run."""
    from drakesync.simulate import simulate
    scenario = with_overrides(scenario, {"simulation.duration": duration})
    ref = simulate(_with_integrator(scenario, REFERENCE))
    print(f"reference {REFERENCE}: {ref.metrics.wall_time_s:.1f} s wall", flush=True)
    for choice in INTEGRATOR_CHOICES:
        s = _with_integrator(scenario, choice)
        r = run_sim(s, duration)
        res = simulate(s)
        n = min(len(res.t), len(ref.t))
        error = float(np.max(np.abs(res.q[:n] - ref.q[:n])))
        print(f"{choice[0]:18s} {'error-controlled' if choice[1] else 'fixed step':16s}"
              f" accuracy {choice[2] or '-':>6}  max_step {choice[3]:<6}  cpu/sim s"
              f" {r['cpu_per_sim_s']:.4f}  steps {r['steps']:6d}  derivs {r['derivs']:6d}"
              f"  max |q - q_ref| {error:.2e} rad", flush=True)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("what", choices=["sim", "derivs", "floor", "integrators"])
    parser.add_argument("--robots", type=int, nargs="+", default=[3, 10, 30, 100])
    parser.add_argument("--duration", type=float, default=10.0)
    parser.add_argument("--delay", type=float, default=0.5)
    parser.add_argument("--model", default="paper")
    parser.add_argument("--controller", default="compiled")
    parser.add_argument("--scheme", default=None)
    parser.add_argument("--accuracy", type=float, default=None)
    parser.add_argument("--max-step", type=float, default=None)
    parser.add_argument("--fixed", action="store_true", help="no error control")
    parser.add_argument("--no-logging", action="store_true")
    parser.add_argument("--random", action="store_true")
    parser.add_argument("--paper3", action="store_true", help="N = 3 is the paper scenario")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--repeats", type=int, default=2000)
    args = parser.parse_args(argv)
    if args.what == "integrators":
        scenario = with_overrides(load_scenario(_paper_path()), {
            "simulation.controller": args.controller, "communication.delay": args.delay,
            "communication.model": args.model})
        compare_integrators(scenario, args.duration)
        return
    for n_robots in args.robots:
        scenario = network_scenario(n_robots, args)
        if args.what == "floor":
            for with_id in (False, True):
                us, cost = plant_floor(scenario, inverse_dynamics=with_id,
                                       repeats=max(200, args.repeats * 10 // n_robots))
                print(f"N={n_robots:4d}  {'plant + InverseDynamics' if with_id else 'plant alone':23s}"
                      f"  {us:8.1f} us per derivative evaluation, {us / n_robots:5.1f} us per"
                      f" robot;  RK3 fixed 10 ms: {cost:.4f} s per simulated s", flush=True)
        elif args.what == "derivs":
            best, median = time_derivatives(scenario, args.repeats)
            print(f"N={n_robots:4d}  {best:9.1f} us per derivative evaluation (min; median"
                  f" {median:.1f}),  {best / n_robots:6.2f} us per robot (median"
                  f" {median / n_robots:.2f})", flush=True)
        else:
            r = run_sim(scenario, args.duration, logging=not args.no_logging)
            print(f"N={n_robots:4d}  cpu/sim s {r['cpu_per_sim_s']:.4f}  wall/sim s"
                  f" {r['wall_per_sim_s']:.4f}  steps {r['steps']}  derivs {r['derivs']}"
                  f"  {r['us_per_deriv'] / n_robots:.2f} us per robot per deriv (all costs)",
                  flush=True)


if __name__ == "__main__":
    main()
