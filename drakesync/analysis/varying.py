"""Certificates for time-varying message ages: jitter and packet loss (issue 16).

On the sampled network a receiver holds, throughout (t_k, t_{k+1}], the
newest message it has (`drakesync.schedule`): sent at t_m, so its age
t − t_m lies in ((k − m)h, (k − m + 1)h].  A fixed link of S periods has
k − m = S; jitter of up to J periods adds up to J; a lost run of up to B
messages ages the held sample by up to B more periods.  So every message is
used at an age in [S h, (S + J + B + 1) h] (the last h: the sample held over
a period), and the e2 a message carries was built from messages of the same
ages: the closed loop is an interval time-varying delay system
(`linear_model.varying_loop`), which the interval LMI (`lmi.interval_lmi_values`)
certifies for every realisation at once.  Two orders of it (`order`): 1, the
tighter (Wirtinger's inequality and Legendre moments in the functional: E = 9
where order 0 certifies 6 on two robots at 0.1 s), where its unknowns stay
within TIGHT_MAX_UNKNOWNS (seconds a solve there, about a minute on the
paper scenario's 675); 0 (Jensen's inequality, the fast one: about a second
a solve on the paper scenario) beyond, or where asked for
(`certificate_order`).

- `varying_delay_certificate(scenario, tau_min=, tau_max=)`: every link's
  message at any age in [τ_min, τ_max] (s).
- `extra_age_certificate(scenario, extra_periods=)`: each link's own delay
  S h plus up to `extra_periods` periods plus the hold.
- `loss_certificate(scenario, seeds=)`: the longest lost run B the LMI
  certifies beside the scenario's jitter J, and the share of the seeds whose
  drawn schedules stay within it.

What the certificate says: the nominal loop (the linear model, no model
error) is uniformly exponentially stable for every schedule whose message
ages stay within [S h, (S + E + 1) h], however they switch.  It is not about
a loss rate (a Bernoulli or Gilbert–Elliott schedule exceeds any E at some
point of a long enough run; a statement for a rate would be a mean-square
or almost-sure result for the jump-linear system the schedule defines), and
not about convergence: under the `local` model the forcing q_d(t) −
q_d(t − τ) never vanishes where ages vary, so a covered run can be stable
and still keep a tracking error (loss 0.1, seed 1: every seed covered, none
converges).  So the covered share is not a bound on the Monte Carlo fraction
converged.
"""

from __future__ import annotations

import dataclasses
import logging

import numpy as np

from drakesync.analysis import lmi
from drakesync.analysis.linear_model import distinct_joints, joint_systems, varying_loop
from drakesync.network import Network
from drakesync.scenario import Scenario, jitter_probabilities, with_overrides
from drakesync.schedule import Schedule, make_schedule

logger = logging.getLogger(__name__)

MAX_UNKNOWNS = 2000       # scalar unknowns of the interval LMI beyond which it is not solved
TIGHT_MAX_UNKNOWNS = 400  # unknowns of the order-1 LMI up to which it is the default (else order 0)
MAX_BURST_PERIODS = 64    # the longest lost run `loss_certificate` tries


class LmiNotSolved(Exception):
    """The interval LMI was not solved: past MAX_UNKNOWNS (the message says
    its size).  Not "none certified": nothing was tried."""


def max_jitter_periods(scenario: Scenario) -> int:
    """J: the largest extra delay (periods) with a non-zero probability."""
    return int(np.flatnonzero(jitter_probabilities(scenario.communication) > 0)[-1])


def _link_ages(net: Network, extra_periods: int) -> dict[tuple[int, int], tuple[float, float]]:
    """Each link's message age range (s): [S h, (S + extra_periods + 1) h]."""
    h = net.period
    return {(link.sender, link.receiver): (link.steps * h, (link.steps + extra_periods + 1) * h)
            for link in net.links}


def _loops(net: Network, ages: dict, *, model: str) -> tuple[list[list[int]], list]:
    """The distinct joint groups and each one's `varying_loop` at these ages."""
    groups = distinct_joints(joint_systems(net, model=model))
    return groups, [varying_loop(net, joint=g[0], ages=ages, model=model) for g in groups]


def certificate_order(net: Network, *, model: str | None = None) -> int:
    """The interval LMI's default order for this network: 1 where its
    unknowns (at E = 0) stay within TIGHT_MAX_UNKNOWNS, else 0."""
    _, systems = _loops(net, _link_ages(net, 0), model=model or net.model)
    return int(max(lmi.interval_unknowns(s, order=1) for s in systems) <= TIGHT_MAX_UNKNOWNS)


def _certify(net: Network, ages: dict[tuple[int, int], tuple[float, float]], *, model: str,
             order: int | None) -> dict:
    """The interval LMI of order `order` (None: `certificate_order`) for
    each distinct joint loop at these link ages (s)."""
    order = certificate_order(net, model=model) if order is None else int(order)
    groups, systems = _loops(net, ages, model=model)
    unknowns = max(lmi.interval_unknowns(s, order=order) for s in systems)
    if unknowns > MAX_UNKNOWNS:
        return {"holds": None, "unknowns": unknowns, "order": order,
                "skipped": f"not solved: {unknowns} unknowns (limit {MAX_UNKNOWNS})"}
    holds = [lmi.interval_lmi_holds(s, order=order) for s in systems]
    return {"holds": all(holds), "unknowns": unknowns, "order": order,
            "per_joint_group": [{"joints": [k + 1 for k in g], "holds": h} for g, h in zip(groups, holds)]}


def varying_delay_certificate(scenario: Scenario, *, tau_min: float, tau_max: float,
                              model: str | None = None, order: int | None = None) -> dict:
    """Whether the interval LMI of order `order` (None: `certificate_order`)
    certifies the scenario's closed loop (delay model `model`, default the
    scenario's) when every link's message is used at any age in
    [tau_min, tau_max] (s), changing at will from one moment to the next.
    Returns {"holds", "tau_min", "tau_max", "unknowns", "order",
    "per_joint_group"} ("holds" None and "skipped" past MAX_UNKNOWNS)."""
    net = Network.from_scenario(scenario)
    ages = {(link.sender, link.receiver): (float(tau_min), float(tau_max)) for link in net.links}
    return {"tau_min": float(tau_min), "tau_max": float(tau_max)} | _certify(
        net, ages, model=model or net.model, order=order)


def extra_age_certificate(scenario: Scenario, *, extra_periods: int, model: str | None = None,
                          order: int | None = None) -> dict:
    """The interval LMI of order `order` (None: `certificate_order`) with
    each link's message at an age in [S h, (S + extra_periods + 1) h] (S
    its own delay in periods; the + 1: the sample held over a period)."""
    net = Network.from_scenario(scenario)
    return {"extra_periods": int(extra_periods), "period": net.period} | _certify(
        net, _link_ages(net, extra_periods), model=model or net.model, order=order)


def largest_extra_periods(scenario: Scenario, *, model: str | None = None, start: int = 0,
                          limit: int = MAX_BURST_PERIODS, order: int | None = None) -> int | None:
    """The largest E ≤ limit with `extra_age_certificate` of order `order`
    (None: `certificate_order`) holding (the LMI holds on a range of E):
    bisection between the largest E known to hold and the smallest known
    to fail, trying `start` first where it is in (0, limit]; about
    log2(limit + 2) solves.  None where not even E = 0 (the held sample
    alone) is certified; LmiNotSolved where the LMI is too large to solve."""
    if order is None:
        order = certificate_order(Network.from_scenario(scenario), model=model)

    def holds(e: int) -> bool:
        result = extra_age_certificate(scenario, extra_periods=e, model=model, order=order)
        if result["holds"] is None:
            raise LmiNotSolved(result["skipped"])
        return result["holds"]

    lo, hi = -1, limit + 1                                            # lo holds (−1: none), hi fails
    mid = int(start) if 0 < start <= limit else (lo + hi) // 2
    while hi - lo > 1:
        lo, hi = (mid, hi) if holds(mid) else (lo, mid)
        mid = (lo + hi) // 2
    return lo if lo >= 0 else None


def held_extra_periods(schedule: Schedule | None) -> int:
    """The largest number of periods, beyond its own delay, by which any
    link's held message is late in `schedule` (jitter and lost runs
    together; 0 without a schedule).  The initial message
    (`schedule.INITIAL`) counts as sent at t_{−1}, as the engines read it:
    held while the first messages are lost, it ages as any other."""
    if schedule is None:
        return 0
    late = np.arange(schedule.n_periods)[:, None] - schedule.held - schedule.steps[None, :]
    return int(np.max(late, initial=0))


def schedule_extra_periods(scenario: Scenario) -> int:
    """`held_extra_periods` of the scenario's drawn schedule (a `Plan`
    holds it already: `held_extra_periods(plan.schedule)`)."""
    return held_extra_periods(make_schedule(scenario, Network.from_scenario(scenario)))


@dataclasses.dataclass
class LossCertificate:
    """The longest lost run `burst` (periods; None: none certified) that
    the interval LMI certifies beside jitter J = `jitter`, as the largest
    extra age `extra_periods` = J + burst; `within`: the share of `seeds`
    whose drawn schedules never exceed it (the nominal loop exponentially
    stable for each of those schedules; module doc); `order`: the LMI's
    (`certificate_order`); `skipped`: why the LMI was not solved (too
    large: then nothing is certified because nothing was tried)."""

    jitter: int
    extra_periods: int | None
    burst: int | None
    seeds: list[int]
    within: float | None
    order: int
    skipped: str | None = None

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


def loss_certificate(scenario: Scenario, *, seeds=(), model: str | None = None,
                     order: int | None = None, late: dict[int, int] | None = None) -> LossCertificate:
    """The equivalent time-varying delay of a lossy, jittery network (module
    doc), certified by the LMI of order `order` (None: `certificate_order`),
    and the share of `seeds` (values of `communication.seed`) whose
    schedules the certificate covers.  late: `held_extra_periods` of the
    seeds whose schedules are drawn already (seed -> periods; the others
    are drawn here)."""
    J = max_jitter_periods(scenario)
    if order is None:
        order = certificate_order(Network.from_scenario(scenario), model=model)
    seeds = [int(s) for s in seeds]
    try:
        extra = largest_extra_periods(scenario, model=model, start=J, order=order)
    except LmiNotSolved as why:
        logger.info(f"loss certificate: the interval LMI is {why}")
        return LossCertificate(jitter=J, extra_periods=None, burst=None, seeds=seeds, within=None,
                               order=order, skipped=str(why))
    within = None
    if seeds:
        drawn = late or {}
        lates = [drawn[s] if s in drawn
                 else schedule_extra_periods(with_overrides(scenario, {"communication.seed": s}))
                 for s in seeds]
        within = float(np.mean([extra is not None and x <= extra for x in lates]))
    burst = None if extra is None or extra < J else extra - J
    logger.info(f"loss certificate: extra age {extra} periods (jitter {J}, LMI order {order}),"
                f" {within} of {len(seeds)} seeds")
    return LossCertificate(jitter=J, extra_periods=extra, burst=burst, seeds=seeds, within=within,
                           order=order)
