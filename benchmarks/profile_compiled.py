"""Profiling the compiled controller: cost per simulated second and per
derivative evaluation against the number of robots N.

    .venv/bin/python benchmarks/profile_compiled.py sim --robots 3 10 30 100
    .venv/bin/python benchmarks/profile_compiled.py derivs --robots 3 10 30 100

`sim` runs `simulate`-like Simulator runs (no Python monitor) and reports
CPU seconds (process time, robust to other jobs on the machine) per simulated
second, integrator steps and derivative evaluations.  `derivs` times the
Diagram's time derivatives alone (state perturbed before each call so that
no cache entry survives), per robot.  Networks are rings (each robot linked
to its two neighbours, K = 0.4) unless `drakesync.scenarios.random_network`
exists and `--random` is given.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator

from drakesync.diagram import build_network
from drakesync.scenario import load_scenario, scenario_from_dict, with_overrides
from drakesync.simulate import _simulator_config


def ring_scenario(n_robots: int, *, delay: float = 0.5, model: str = "paper",
                  controller: str = "compiled") -> "Scenario":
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


def network_scenario(n_robots: int, args) -> "Scenario":
    if n_robots == 3 and args.paper3:
        s = load_scenario(_paper_path())
    elif args.random:
        from drakesync.scenarios import random_network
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
    ApplySimulatorConfig(_simulator_config(scenario), simulator)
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


def time_derivatives(scenario, repeats: int) -> float:
    """CPU µs per evaluation of the Diagram's time derivatives."""
    net = build_network(scenario, logging=False)
    diagram = net.diagram
    context = diagram.CreateDefaultContext()
    net.set_initial_conditions(context)
    net.fix_unconnected_inputs(context)
    derivatives = diagram.AllocateTimeDerivatives()
    x = context.get_continuous_state_vector().CopyToVector()
    start = time.process_time()
    for k in range(repeats):
        x[0] += 1e-9
        context.SetContinuousState(x)
        diagram.CalcTimeDerivatives(context, derivatives)
    return 1e6 * (time.process_time() - start) / repeats


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("what", choices=["sim", "derivs"])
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
    for n_robots in args.robots:
        scenario = network_scenario(n_robots, args)
        if args.what == "derivs":
            us = time_derivatives(scenario, args.repeats)
            print(f"N={n_robots:4d}  {us:9.1f} us per derivative evaluation,"
                  f" {us / n_robots:6.2f} us per robot", flush=True)
        else:
            r = run_sim(scenario, args.duration, logging=not args.no_logging)
            print(f"N={n_robots:4d}  cpu/sim s {r['cpu_per_sim_s']:.4f}  wall/sim s"
                  f" {r['wall_per_sim_s']:.4f}  steps {r['steps']}  derivs {r['derivs']}"
                  f"  {r['us_per_deriv'] / n_robots:.2f} us per robot per deriv (all costs)",
                  flush=True)


if __name__ == "__main__":
    main()
