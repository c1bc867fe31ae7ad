"""Is the per-robot cost growth algorithmic (work that grows with N) or the
memory the work walks through?  Times one derivative evaluation per robot
(after a change of time and state, as an integrator stage does) for:

  A  one N = 10 network
  B  ten distinct N = 10 networks, evaluated in turn (work per evaluation
     exactly as in A, memory as N = 100)
  C  one N = 100 network

If B ≈ C >> A, the growth is the memory footprint, not an O(N) term.

    .venv/bin/python benchmarks/cache_experiment.py
"""

import time

import numpy as np

from drakesync.diagram import build_network
from drakesync.random_networks import random_network
from drakesync.scenario import with_overrides


def _network(n_robots, seed):
    scenario = with_overrides(random_network(n_robots, seed),
                              {"simulation.controller": "compiled"})
    net = build_network(scenario, logging=False)
    context = net.diagram.CreateDefaultContext()
    net.set_initial_conditions(context)
    net.fix_unconnected_inputs(context)
    return net, context


def _time(items, n_robots, rounds=60):
    """min and median over rounds of CPU µs per robot per evaluation."""
    derivatives = [net.diagram.AllocateTimeDerivatives() for net, _ in items]
    states = [context.get_continuous_state_vector().CopyToVector() for _, context in items]
    per_round = []
    for k in range(rounds):
        start = time.process_time()
        for (net, context), x, d in zip(items, states, derivatives):
            x[0] += 1e-9
            context.SetTimeAndContinuousState(1e-6 * k, x)
            net.diagram.CalcTimeDerivatives(context, d)
        per_round.append((time.process_time() - start) / n_robots)
    return 1e6 * min(per_round), 1e6 * float(np.median(per_round))


def main():
    a = [_network(10, 0)]
    b = [_network(10, seed) for seed in range(10)]
    c = [_network(100, 0)]
    for label, items, n in (("A one N=10", a, 10), ("B ten N=10 in turn", b, 100),
                            ("C one N=100", c, 100), ("A again", a, 10)):
        best, median = _time(items, n)
        print(f"{label:20s} {best:6.1f} us per robot per evaluation (min; median {median:.1f})",
              flush=True)


if __name__ == "__main__":
    main()
