"""`analyze(scenario)`: every stability result of the issue, per delay model.

For each delay model (`paper`, `local`) the report holds, in seconds where
it is a delay:

1. `delay_free`: Kp > 0 and Kd − Kc ≻ 0 per joint (Kc the Laplacian (15)),
   and the per-robot shortcut Kd_i > 2 Σ_j K_ij (16), each with its
   smallest margin (min Kp; min eigenvalue of Kd − Kc; min Kd_i − 2Σ_j K_ij).
2. `eq45`: τ_c = arccos(−Λ/κ)/sqrt(κ² − Λ²) (45) for every non-zero
   eigenvalue κ > Λ of Kc (the paper's (42)-(43) write Kc; β = K by
   default), per joint and per distinct Λ of that joint; `tau` the smallest.
3. `printed_lmi`: (41) exactly as printed on (36)'s β0, β1 (the same for
   both models: the paper's derivation knows no delay model), largest
   certified τ; `soundness`: (41) on the test system x' = −0.5x − x(t − τ)
   (margin 2.418 s), named as such in the report.
4. `jensen_lmi`: the sound Jensen LMI (lmi.py) on the model's closed loop
   (`skipped` with the reason where it has over JENSEN_MAX_UNKNOWNS unknowns).
5. `exact`: the exact margin of the continuous-delay model of the linear
   closed loop (linear_model.py; margins.py): the certified crossing search,
   the Laplacian modes where the loop splits, and collocation, the smallest
   of them reported; the crossing frequency ω (rad/s); None where stable
   for every delay.
   `sampled`: the exact margin of the sampled loop the engines run
   (sampled.py): the largest whole number of periods at which it is stable
   for that delay and every shorter one, in periods and seconds, and the
   first unstable one.  `stable_at_scenario_delay` is the sampled loop's
   verdict at the scenario's own delays (`continuous_spectral_abscissa` is
   the continuous model's rightmost root there, for comparison).
6. `simulated`: a bracket [stable, unstable] of delays (multiples of h) from
   `simulate` runs of the homogeneous loop (q_d held still, so the `local`
   model's forcing q_d(t) − q_d(t − τ) is absent) from positions that
   excite every mode, judged by the growth rate of the error over the
   second half of each run (600 s on the exact engine, 30 s on the
   Diagram); `agrees`: the bracket holds the sampled margin, else
   `disagreement` (s), printed in the table.

On a directed graph (K or β not symmetric, `Network.directed`) items 1–3 are
`not_applicable` (they rest on a symmetric K: (16) and Kd − Kc ≻ 0 on
the paper's Lyapunov function, (41) on (36)'s symmetric Kc, (45) on real
Laplacian eigenvalues); Kp > 0 is still checked.  `exact.modal` is the
exact margin again from the loop split into one mode per (complex)
Laplacian eigenvalue κ (`linear_model.modal_systems`), where it splits
(equal gains on every robot, one delay, β = K), beside the whole loop's.

7. `varying` (scenarios whose links follow a schedule: loss, jitter): the
   interval LMI (varying.py) for message ages in [S h, (S + E + 1) h] per
   link (`order`: 1, Wirtinger's, where small enough, else 0, Jensen's;
   `varying.certificate_order`): the largest extra age E (periods) it
   certifies, the longest lost run that leaves beside the jitter J, and
   the scenario's own schedule's worst extra age (`held_extra_periods`),
   covered or not.  It
   certifies the nominal loop exponentially stable for every schedule
   within those ages (`certifies`), not a loss rate and not convergence.
   `mean_square` (jump.py): for Bernoulli or Gilbert–Elliott loss without
   jitter, whether the loop is mean-square stable at the scenario's loss
   rate.

`assumptions`: the linear model assumes an exact controller model and
every margin is for that nominal loop; a scenario's `controller_model.mass_scale`
≠ 1 or a disconnected graph is recorded there and warned about.
Joints with identical closed loops are analysed once; a margin is the
smallest over joints.  `format_table` prints one row per method.
"""

from __future__ import annotations

import json
import logging
import math
import warnings
from pathlib import Path

import numpy as np

from drakesync.analysis import jump, lmi, plots, spectral, varying
from drakesync.analysis.linear_model import DelaySystem, distinct_joints, joint_systems, paper_matrices
from drakesync.analysis.margins import exact_margin
from drakesync.analysis.sampled import sampled_margin
from drakesync.errors import ScenarioError, UsageError
from drakesync.network import Network, robot_name
from drakesync.plan import Plan, as_plan, prepare
from drakesync.results import RunStatus, atomic_write_text
from drakesync.scenario import DelayModel, Engine, Scenario, graph_components, with_overrides
from drakesync.simulate import engine_of, simulate

logger = logging.getLogger(__name__)

SCALAR_EXACT = spectral.scalar_margin(-lmi.SCALAR_SYSTEM[0], -lmi.SCALAR_SYSTEM[1])
SIM_DURATION_S = {Engine.DIAGRAM: 30.0, Engine.EXACT: 600.0}   # length of a margin run, by engine
SIM_ACCURACY = 1e-4          # integrator accuracy of a margin run
SIM_WIDTH_S = 0.02           # the simulated bracket's target width
LMI_CAP_S = 20.0             # the largest delay an LMI bisection tries
CERTIFIES = ("uniform exponential stability of the nominal loop for every schedule whose message ages"
             " stay within certified_ages_s, however they switch; not a loss rate, not convergence")
# Scalar unknowns of the Jensen LMI beyond which it is not solved: one Clarabel solve took
# 58 s at 1035 unknowns (arms6, 108 rows) and 204 s at 1794 (arms7, 144 rows) on 2 cores,
# and a bisection is 10-25 solves; the paper scenario's has 225 (27 rows, a fraction of a second).
JENSEN_MAX_UNKNOWNS = 600


def not_applicable(what: str) -> dict:
    """The entry of a paper condition that assumes a symmetric K."""
    return {"applicable": False, "tau": None, "capped": False,
            "reason": f"{what} assumes a symmetric K (an undirected graph); this graph is directed"}


def delay_free_conditions(net: Network) -> dict:
    """Item 1: the delay-free sufficient conditions and their margins
    (Kd − Kc ≻ 0 and (16) `not_applicable` on a directed graph)."""
    kp = {"kp_positive": bool(np.min(net.kp) > 0), "kp_margin": float(np.min(net.kp))}
    if net.directed:
        return kp | not_applicable("Kd − Kc ≻ 0 and (16)")
    Kc = net.Kc                                                            # (15)
    eig = [float(np.min(np.linalg.eigvalsh(np.diag(net.kd[:, k]) - Kc)))
           for k in range(net.n_joints)]
    shortcut = net.kd - 2.0 * net.K.sum(axis=1)[:, None]                   # (16)
    return kp | {
        "kd_minus_kc_positive_definite": bool(min(eig) > 0),
        "kd_minus_kc_margin": min(eig),
        "shortcut_16": bool(np.min(shortcut) > 0), "shortcut_16_margin": float(np.min(shortcut)),
    }


def eq45_bounds(net: Network) -> dict:
    """Item 2: τ_c of (45) for every non-zero Laplacian eigenvalue κ > Λ
    (`not_applicable` on a directed graph)."""
    if net.directed:
        return not_applicable("(45)")
    kappas = np.linalg.eigvalsh(net.Kc)
    kappas = kappas[kappas > 1e-12 * max(1.0, float(np.max(np.abs(kappas))))]
    bounds = []
    for k in range(net.n_joints):
        for lam in sorted(set(float(v) for v in net.lam[:, k])):
            for kappa in kappas:
                tau_c = (math.acos(-lam / kappa) / math.sqrt(kappa**2 - lam**2)
                         if kappa > lam else None)                         # (45)
                bounds.append({"joint": k + 1, "lambda": lam, "kappa": float(kappa), "tau_c": tau_c})
    values = [b["tau_c"] for b in bounds if b["tau_c"] is not None]
    return {"laplacian_eigenvalues": [float(x) for x in kappas], "bounds": bounds,
            "tau": min(values) if values else None}


def margin_engine(scenario: Scenario) -> str:
    """The engine of the margin runs: `exact` (the sampled-data engine, the
    same runs as the Diagram to rounding, far faster) where its assumptions
    hold, else `diagram`."""
    try:
        reasons = engine_of(Engine.EXACT).check(prepare(scenario))
    except (ScenarioError, ImportError):
        return Engine.DIAGRAM
    return Engine.DIAGRAM if reasons else Engine.EXACT


def exciting_positions(scenario: Scenario) -> list[dict]:
    """The robots with initial positions that excite every mode of the loop
    (a fixed draw in ±[0.5, 1.5] rad per robot and joint: no eigenvector
    of the Laplacian is left out, as a leader chain with one robot
    displaced leaves its critical mode)."""
    rng = np.random.default_rng(0)
    robots = []
    for robot in scenario.robots:
        q0 = rng.uniform(0.5, 1.5, len(robot.q0)) * rng.choice([-1.0, 1.0], len(robot.q0))
        robots.append({"name": robot.name, "q0": q0.tolist(),
                       **({"model": robot.model} if robot.model is not None else {})})
    return robots


def _margin_run(scenario: Scenario, tau: float, *, duration: float, engine: str,
                window: float) -> dict:
    """One homogeneous run at uniform delay τ (s) from `exciting_positions`
    at rest: the growth rate (1/s) of max |q − q_d| over the second half,
    fitted to its maxima over windows of `window` s (at least one
    oscillation period)."""
    s = with_overrides(scenario, {"simulation.engine": engine,
        "communication.delay": tau, "communication.link_delays": None,
        "trajectory.amplitude": 0.0, "simulation.duration": duration,
        "simulation.log_period": scenario.communication.period,
        "simulation.integrator.accuracy": SIM_ACCURACY, "robots": exciting_positions(scenario)})
    result = simulate(s)
    if result.status == RunStatus.DIVERGED:
        return {"tau": tau, "growth_rate": math.inf, "unstable": True, "status": "diverged"}
    err = np.max(np.abs(result.q - result.q_d[:, None, :]), axis=(1, 2))
    t = result.t
    count = max(2, int(0.5 * t[-1] // window))
    edges = np.linspace(0.5 * t[-1], t[-1], count + 1)
    mids, peaks = [], []
    for a, b in zip(edges[:-1], edges[1:]):
        inside = (t >= a) & (t <= b)
        mids.append(0.5 * (a + b))
        peaks.append(math.log(max(float(np.max(err[inside])), 1e-300)))
    rate = float(np.polyfit(mids, peaks, 1)[0])
    return {"tau": tau, "growth_rate": rate, "unstable": rate > 0, "status": result.status}


def simulated_margin(scenario: Scenario, *, guess: float, omega: float | None = None,
                     duration: float | None = None, width: float = SIM_WIDTH_S,
                     max_runs: int = 12, engine: str | None = None) -> dict:
    """Item 6: the largest stable and smallest unstable delays (multiples
    of h) found by runs, starting from the h-grid points around `guess` (s)
    and bisecting until the bracket is at most `width` wide (and at least
    h).  `omega` (rad/s, the expected oscillation) sets the fitting window;
    `engine`: 'diagram' or 'exact' (default: `margin_engine`)."""
    h = scenario.communication.period
    engine = engine or margin_engine(scenario)
    duration = duration or SIM_DURATION_S[engine]
    window = 2 * math.pi / omega if omega else 2.0
    runs: dict[int, dict] = {}

    def unstable(steps: int) -> bool:
        if steps not in runs:
            runs[steps] = _margin_run(scenario, steps * h, duration=duration, engine=engine,
                                      window=window)
        return runs[steps]["unstable"]

    lo = max(1, int(math.floor(guess / h + 1e-9)))
    hi = lo + 1
    step = 1
    while unstable(lo) and len(runs) < max_runs and lo > 1:   # walk down to a stable delay
        hi, lo, step = lo, max(1, lo - step), 2 * step
    step = 1
    while not unstable(hi) and len(runs) < max_runs:          # walk up to an unstable delay
        lo, hi, step = hi, hi + step, 2 * step
    while (hi - lo) * h > width + 1e-12 and hi - lo > 1 and len(runs) < max_runs:
        mid = (lo + hi) // 2
        lo, hi = (lo, mid) if unstable(mid) else (mid, hi)
    ok = (not unstable(lo) and unstable(hi) and (hi - lo) * h <= width + 1e-12)
    return {"bracket": [lo * h, hi * h] if ok else None, "period": h,
            "runs": [runs[k] for k in sorted(runs)], "duration": duration, "engine": engine}


def bracket_check(sim: dict, sampled: dict) -> dict:
    """Adds `agrees`: the simulated bracket [stable, unstable] (s) holds the
    sampled loop's exact margin (the same loop the runs simulate: its
    last stable and first unstable delay lie inside), and `disagreement`
    (s): how far a bracket end lies on the wrong side of them (0 where it
    agrees; None without a bracket or a finite sampled margin)."""
    bracket, h = sim["bracket"], sim["period"]
    if bracket is None or sampled.get("unstable_periods") is None:
        sim["agrees"], sim["disagreement"] = None, None
        return sim
    stable, unstable = sampled["tau"], sampled["unstable_periods"] * h
    miss = max(0.0, bracket[0] - stable, unstable - bracket[1])
    sim["agrees"], sim["disagreement"] = bool(miss <= 1e-9), miss
    return sim


def jensen_report(systems: list[DelaySystem], *, guess: float | None) -> dict:
    """Item 4 over joints: the largest delay the Jensen LMI certifies, or
    why it was not solved (its unknowns grow as (2p + 1)·d(d+1)/2 for p
    delays and d states; past JENSEN_MAX_UNKNOWNS one solve takes minutes)."""
    first = systems[0]
    unknowns = lmi.jensen_unknowns(first)
    if unknowns > JENSEN_MAX_UNKNOWNS:
        return {"tau": None, "capped": False, "per_joint_group": [], "skipped": (
            f"not solved: {len(first.mults)} delays × {first.dim} states make an LMI of"
            f" {(len(first.mults) + 1) * first.dim} rows in {unknowns} unknowns"
            f" (limit {JENSEN_MAX_UNKNOWNS})")}
    bounds = [lmi.jensen_bound(systems[g[0]], guess=guess, tau_cap=LMI_CAP_S)
              for g in distinct_joints(systems)]
    return {"tau": None if any(b.tau is None for b in bounds) else min(b.tau for b in bounds),
            "capped": any(b.capped for b in bounds),
            "per_joint_group": [b.as_dict() for b in bounds]}


def _model_report(plan: Plan, model: str, *, simulate_margin: bool, printed: dict) -> dict:
    """One delay model's rows, on the plan (prepared again only where the
    scenario's own model is the other one)."""
    if plan.network.model != model:
        plan = prepare(with_overrides(plan.scenario, {"communication.model": model}))
    net = plan.network
    systems = joint_systems(net, model=model)
    first = systems[0]
    logger.info(f"analyze: {model} model: exact margin ({first.dim} states,"
                f" {len(first.mults)} delays, {len(distinct_joints(systems))} distinct joint loops)")
    exact = exact_margin(systems, laplacian=net.Kc)
    logger.info(f"analyze: {model} model: the sampled loop's margin")
    sampled = sampled_margin(net, model=model, guess=exact["tau"]).as_dict()
    logger.info(f"analyze: {model} model: Jensen LMI")
    jensen = jensen_report(systems, guess=exact["tau"])
    tau_s = float(np.max([link.delay for link in net.links], initial=0.0))
    abscissa = max(spectral.spectral_abscissa(systems[g[0]], tau_s)
                   for g in distinct_joints(systems))
    report = {
        "delay_free": delay_free_conditions(net),
        "eq45": eq45_bounds(net),
        "printed_lmi": printed,
        "jensen_lmi": jensen,
        "exact": exact,
        "sampled": sampled,
        "scenario_delay": tau_s,
        "continuous_spectral_abscissa": abscissa,
        "stable_at_scenario_delay": (bool(abscissa < 0) if net.direct   # wired directly: not sampled
                                     else sampled["stable_at_scenario_delay"]),
    }
    if net.scheduled:
        logger.info(f"analyze: {model} model: interval LMI for the varying message ages (a bisection"
                    " of LMI solves: 15-25 s on the paper scenario on 2 cores, longer for larger networks)")
        report["varying"] = varying_report(plan, model=model)
    if simulate_margin:
        report["simulated"] = _simulated_report(plan, exact=exact, sampled=sampled)
    return report


def _simulated_report(plan: Plan, *, exact: dict, sampled: dict) -> dict:
    """Item 6 where the sampled loop has a finite margin: the runs (one
    uniform delay; per-link delays are dropped, so the margin they are
    checked against is that of the uniform loop) start from it and their
    bracket is checked against it (`bracket_check`; not where the runs
    follow a schedule of lost or late messages, which the margin is not
    about)."""
    scenario, net = plan.scenario, plan.network
    if len({link.steps for link in net.links}) > 1:
        uniform = with_overrides(scenario, {"communication.link_delays": None})
        sampled = sampled_margin(Network.from_scenario(uniform), guess=exact["tau"]).as_dict()
    if sampled["unstable_periods"] is None:
        return {"bracket": None, "note": "no unstable delay of the sampled loop to bracket"}
    logger.info("analyze: simulated margin (up to 12 runs)")
    sim = simulated_margin(scenario, guess=sampled["unstable_periods"] * sampled["period"],
                           omega=exact["omega"])
    if net.scheduled:
        return sim | {"agrees": None, "disagreement": None,
                      "note": "the runs follow the scenario's schedule (loss, jitter); the margin is nominal"}
    return bracket_check(sim, sampled)


def varying_report(plan: Plan, *, model: str) -> dict:
    """Item 7: the interval LMI's largest certified extra age (periods)
    beside the scenario's jitter and its schedule's worst extra age."""
    scenario = plan.scenario
    seed, late = scenario.communication.seed, varying.held_extra_periods(plan.schedule)
    cert = varying.loss_certificate(scenario, seeds=[seed], model=model, late={seed: late})
    h = plan.grid.period
    delays = [link.delay for link in plan.network.links]
    ages = (None if cert.extra_periods is None
            else [min(delays), max(delays) + (cert.extra_periods + 1) * h])   # s, over the links
    return cert.as_dict() | {"period": h, "certified_ages_s": ages, "schedule_extra_periods": late,
                             "certifies": CERTIFIES, "mean_square": jump.mean_square_report(scenario),
                             "schedule_covered": bool(cert.extra_periods is not None
                                                      and late <= cert.extra_periods)}


def printed_lmi_report(net: Network) -> dict:
    """Item 3: (41) as printed on (36)'s matrices, and its soundness check
    (`not_applicable` on a directed graph)."""
    if net.directed:
        return not_applicable("(41)")
    groups = {}
    for k in range(net.n_joints):
        B0, B1 = paper_matrices(net, joint=k)
        key = (B0.tobytes(), B1.tobytes())
        if key not in groups:
            groups[key] = lmi.printed_bound(B0, B1, tau_cap=LMI_CAP_S)
    bounds = list(groups.values())
    tau = None if any(b.tau is None for b in bounds) else min(b.tau for b in bounds)
    return {"tau": tau, "capped": any(b.capped for b in bounds),
            "soundness": lmi.soundness_check(SCALAR_EXACT, tau_cap=LMI_CAP_S)}


def assumptions(run: Plan | Scenario) -> dict:
    """Where the scenario departs from what the linear analysis assumes (an
    exact controller model, so that (7) cancels the arm; a connected graph),
    each as a note, also given as a warning."""
    plan = as_plan(run)
    scale = plan.scenario.controller_model.mass_scale
    net = plan.network
    comps = graph_components(net.K, net.beta)
    notes = []
    if scale != 1.0:
        notes.append(f"controller_model.mass_scale = {scale:g} is not used by the analysis: it assumes"
                     " the controller's model is exact (inverse dynamics cancels the arm), so every"
                     " margin is that of the nominal model (mass_scale = 1); only the simulated"
                     " bracket runs the scenario's own loop")
    if len(comps) > 1:
        names = "; ".join(", ".join(robot_name(i) for i in c) for c in comps)
        notes.append(f"the network graph is disconnected ({names}): the margins are those of the"
                     " components' loops, and robots in different components never synchronise")
    for note in notes:
        warnings.warn(f"analyze: {note}", stacklevel=3)
    return {"exact_cancellation": scale == 1.0, "mass_scale": scale,
            "graph_components": [[robot_name(i) for i in c] for c in comps], "notes": notes}


def analyze(run: Plan | Scenario, *, models=tuple(DelayModel), out_dir=None,
            simulate_margin: bool = True) -> dict:
    """The stability report of a plan (a Scenario is prepared first) for
    each delay model (module doc); writes out_dir/analysis.json and the
    plots when out_dir is given.  Each stage is logged (INFO) as it starts."""
    for model in models:
        if model not in tuple(DelayModel):
            raise UsageError(f"unknown delay model '{model}' (use paper or local)")
    plan = as_plan(run)
    scenario = plan.scenario
    report = {"scenario": scenario.name, "lambda": plan.network.lam.tolist(),
              "period": plan.grid.period, "assumptions": assumptions(plan)}
    logger.info("analyze: printed LMI (41)")
    printed = printed_lmi_report(plan.network)
    report["models"] = {m: _model_report(plan, m, simulate_margin=simulate_margin, printed=printed)
                        for m in models}
    if out_dir is not None:
        out = Path(out_dir)
        atomic_write_text(out / "analysis.json", json.dumps(_jsonable(report), indent=2) + "\n")
        logger.info("analyze: plots")
        report["plots"] = plots.write_plots(scenario, report, out)
    return report


def _jsonable(value):
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (float, np.floating)):
        return float(value) if math.isfinite(value) else str(float(value))
    if isinstance(value, np.integer):
        return int(value)
    return value


def _fmt_tau(tau, *, capped=False, none="none") -> str:
    if tau is None:
        return none
    return f"≥ {tau:g} (cap)" if capped else f"{tau:.4f}"


def table_rows(report: dict) -> list[tuple[str, list[str]]]:
    """(method, one cell per model) rows of the report's table."""
    models = report["models"]
    rows = []

    def row(name, cell):
        rows.append((name, [cell(models[m]) for m in models]))

    row("delay-free: Kp>0, Kd−Kc≻0 (margin)", lambda r: _applicable(r["delay_free"], lambda d: (
        f"{d['kd_minus_kc_positive_definite'] and d['kp_positive']} ({d['kd_minus_kc_margin']:.3g})")))
    row("delay-free: Kd_i > 2ΣK_ij (16) (margin)", lambda r: _applicable(r["delay_free"], lambda d: (
        f"{d['shortcut_16']} ({d['shortcut_16_margin']:.3g})")))
    row("eq. (45) τ_c [s]", lambda r: _applicable(r["eq45"], lambda d: _fmt_tau(
        d["tau"], none="no bound (κ ≤ Λ)")))
    row("printed LMI (41) [s]", lambda r: _applicable(r["printed_lmi"], lambda d: _fmt_tau(
        d["tau"], capped=d["capped"])))
    row("Jensen LMI (sound) [s]", lambda r: "not solved (too large)" if "skipped" in r["jensen_lmi"]
        else _fmt_tau(r["jensen_lmi"]["tau"], capped=r["jensen_lmi"]["capped"]))
    row("exact margin, continuous delays [s]", lambda r: _fmt_tau(r["exact"]["tau"],
                                                                 none="stable for every delay"))
    row("crossing frequency [rad/s]", lambda r: (
        "—" if r["exact"]["omega"] is None else f"{r['exact']['omega']:.4f}"))
    if all("modal" in p for m in models for p in models[m]["exact"]["per_joint"]):
        row("exact margin by Laplacian modes [s]", lambda r: _modal_cell(r["exact"]["per_joint"]))
    row("sampled loop (what runs): stable up to", lambda r: _sampled_cell(r["sampled"]))
    row("stable at the scenario's delay (sampled)", lambda r: _verdict_cell(r))
    if all("varying" in models[m] for m in models):
        row("interval LMI: any switching of ages ≤ S+E [E]", lambda r: _varying_cell(r["varying"]))
        row("schedule's worst extra age [periods]", lambda r: (
            f"{r['varying']['schedule_extra_periods']}"
            f" ({_covered_text(r['varying'])})"))
        row("mean-square stable (at the loss rate)",
            lambda r: _mean_square_cell(r["varying"]["mean_square"]))
    if all("simulated" in models[m] for m in models):
        row("simulated bracket [s]", lambda r: _simulated_cell(r["simulated"]))
    return rows


def _sampled_cell(m: dict) -> str:
    """The sampled margin in periods and seconds, and where it fails."""
    if m["stable_for_every_delay"]:
        return f"every delay (torus test {m['torus_radius']:.3g} < 1)"
    if m["unstable_periods"] is None:
        return f"≥ {m['periods']} periods ({m['tau']:.2f} s; scanned, none unstable)"
    h = m["period"]
    return (f"{m['periods']} periods ({m['tau']:.2f} s); unstable at {m['unstable_periods']}"
            f" ({m['unstable_periods'] * h:.2f} s)")


def _verdict_cell(r: dict) -> str:
    verdict = r["stable_at_scenario_delay"]
    text = "undecided" if verdict is None else str(verdict)
    return f"{text} ({r['scenario_delay']:g} s)"


def _simulated_cell(sim: dict) -> str:
    if sim.get("bracket") is None:
        return "—"
    cell = "[{:.2f}, {:.2f}]".format(*sim["bracket"])
    if sim.get("agrees") is None:
        return cell
    return cell + (" (agrees)" if sim["agrees"] else
                   f" (DISAGREES with the sampled margin by {sim['disagreement']:.2f} s)")


def _mean_square_cell(m: dict) -> str:
    if not m["applicable"]:
        return "not computed (see JSON)"
    return f"{m['stable']} (ρ = {m['radius']:.6f}, E|x|² rate {m['rate_per_s']:+.3g}/s)"


def _covered_text(v: dict) -> str:
    if v["skipped"]:
        return "the LMI was not solved"
    return "covered" if v["schedule_covered"] else "not covered"


def _varying_cell(v: dict) -> str:
    if v["skipped"]:
        return "not solved (too large)"
    if v["extra_periods"] is None:
        return "none certified"
    burst = "" if v["burst"] is None else f", lost run ≤ {v['burst']} beside jitter {v['jitter']}"
    return f"{v['extra_periods']}{burst} ({lmi.interval_lmi_name(v['order'])} LMI)"


def _applicable(entry: dict, cell) -> str:
    return "not applicable (directed graph)" if entry.get("applicable") is False else cell(entry)


def _modal_cell(per_joint: list[dict]) -> str:
    modal = [p["modal"] for p in per_joint]
    if any(not m["applicable"] for m in modal):
        return "— (loop does not split)"
    finite = [m["tau"] for m in modal if m["tau"] is not None]
    return _fmt_tau(min(finite) if finite else None, none="stable for every delay")


def format_table(report: dict) -> str:
    """The report as a plain-text table: one row per method, one column per
    delay model, then the soundness verdict on (41)."""
    rows = table_rows(report)
    header = ["method", *report["models"]]
    widths = [max(len(header[c]), *(len(([name] + cells)[c]) for name, cells in rows))
              for c in range(len(header))]
    line = lambda cells: "  ".join(str(x).ljust(w) for x, w in zip(cells, widths))  # noqa: E731
    out = [f"stability of {report['scenario']} (Λ = {_lam_text(report['lambda'])},"
           f" h = {report['period']:g} s)", line(header), line(["-" * w for w in widths])]
    out += [line([name, *cells]) for name, cells in rows]
    printed = next(iter(report["models"].values()))["printed_lmi"]
    out.append("printed LMI (41) soundness check: " + (
        printed["soundness"]["explanation"] if "soundness" in printed else printed["reason"]))
    return "\n".join(out)


def _lam_text(lam) -> str:
    values = sorted({float(v) for row in lam for v in row})
    return ", ".join(f"{v:g}" for v in values)
