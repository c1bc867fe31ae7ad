"""The 6- and 7-joint arm scenarios (diagrams/arms6.yaml, arms7.yaml) in
every engine, both FMUs and the commands; heterogeneous networks (model
files of one joint count); the models' limits (docs/specification.md,
"Limits": no engine applies them, one warning per model says where a run
passed them); what is refused, in one line, before anything is built."""

import base64
import re
import warnings

import numpy as np
import pytest
import yaml

from drakesync import animation
from drakesync.cli import main
from drakesync.errors import RunRefused
from drakesync.native import build
from drakesync.network import robot_name
from drakesync.plan import prepare
from drakesync.scenario import Engine, load_scenario
from drakesync.simulate import choose_engine, engine_of, simulate

TIGHT = {"simulation.integrator.scheme": "runge_kutta5", "simulation.integrator.accuracy": 1e-10}
SHORT_S = 0.6           # past every link's delay (≤ 0.3 s): the coupling acts
LIMITS = "no engine applies a model's joint position or effort limits"

needs_compiler = pytest.mark.skipif(build.compiler() is None, reason="no C compiler")


@pytest.fixture(autouse=True)
def _cache(tmp_path_factory, monkeypatch):
    """Native builds into one fresh cache of this module's session."""
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path_factory.getbasetemp() / "xdg-cache"))


def _run(path, engine, **overrides):
    """(Result, the limit warnings' texts) of a run of `path`."""
    scenario = load_scenario(path, overrides={"simulation.duration": SHORT_S,
                                              "simulation.engine": engine, **overrides})
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        result = simulate(scenario)
    return result, [str(w.message) for w in caught if LIMITS in str(w.message)]


def _two_arms(repo_root, tmp_path, models=("iiwa14.urdf", "iiwa14_payload_5kg.urdf"), q0=None):
    """robots 1 and 3 of arms7 (or `models` with `q0`) as a 2-robot
    scenario file: one link each way, delays 0.1 and 0.2 s."""
    raw = yaml.safe_load((repo_root / "diagrams/arms7.yaml").read_text())
    robots = [raw["robots"][0], raw["robots"][2]]
    for k, (robot, model) in enumerate(zip(robots, models)):
        robot["model"] = str(repo_root / "drakesync/models" / model)
        if q0 is not None:
            robot["q0"] = q0[k]
    raw.update(name="two_arms", robots=robots)
    raw["network"]["weights"] = [[0.0, 0.5], [0.5, 0.0]]
    raw["communication"]["link_delays"] = [[0.0, 0.1], [0.2, 0.0]]
    path = tmp_path / "two_arms.yaml"
    path.write_text(yaml.safe_dump(raw))
    return path


# --- the three engines ------------------------------------------------------------


@needs_compiler
@pytest.mark.parametrize("name", ["arms7.yaml", "arms6.yaml"])
def test_arm_scenarios_agree_in_the_three_engines(diagrams_dir, name):
    """q of the native and exact engines and of a tight Diagram, the
    torques of each against the Diagram's controller (Drake's
    InverseDynamics), and no limit passed (the scenarios stay within
    them)."""
    diagram, w_diagram = _run(diagrams_dir / name, Engine.DIAGRAM, **TIGHT)
    native, w_native = _run(diagrams_dir / name, Engine.NATIVE)
    exact, w_exact = _run(diagrams_dir / name, Engine.EXACT)
    assert np.abs(native.q - exact.q).max() < 1e-8
    assert np.abs(native.q - diagram.q).max() < 1e-7
    scale = np.abs(diagram.tau).max()
    assert np.abs(exact.tau - diagram.tau).max() < 1e-6 * scale
    assert np.abs(native.tau - diagram.tau).max() < 1e-6 * scale
    assert w_diagram == w_native == w_exact == []


@needs_compiler
def test_arms7_with_model_error_native_agrees_with_the_diagram(diagrams_dir):
    """mass_scale 1.3: the arms' M and b in every derivative of the native
    engine (the traced C at s = 1.3 and s = 1) against the Diagram."""
    error = {"controller_model.mass_scale": 1.3}
    diagram, _ = _run(diagrams_dir / "arms7.yaml", Engine.DIAGRAM, **TIGHT, **error)
    native, _ = _run(diagrams_dir / "arms7.yaml", Engine.NATIVE, **error)
    nominal, _ = _run(diagrams_dir / "arms7.yaml", Engine.NATIVE)
    assert np.abs(native.q - nominal.q).max() > 1e-4
    assert np.abs(native.q - diagram.q).max() < 1e-7


# --- limits -------------------------------------------------------------------------


@needs_compiler
def test_no_engine_clamps_at_the_effort_limits_and_each_says_so_once_per_model(repo_root, tmp_path):
    """Gains that ask joint 1 of both arms for more than its 320 N·m: the Diagram (whose
    MultibodyPlant would clamp the actuation at the limit) runs the same
    unclamped loop as the exact and native engines, and every engine warns once per
    model file, naming the robot's model key and the joint."""
    path = _two_arms(repo_root, tmp_path)
    runs = {engine: _run(path, engine, **{"gains.kp": 1000, "simulation.duration": 0.2}, **TIGHT)
            for engine in Engine}
    diagram, exact, native = (runs[engine][0] for engine in (Engine.DIAGRAM, Engine.EXACT, Engine.NATIVE))
    assert np.abs(diagram.tau[:, :, 0]).max() > 1.5 * 320
    assert np.abs(exact.q - diagram.q).max() < 1e-7
    assert np.abs(exact.tau - diagram.tau).max() < 1e-6 * np.abs(diagram.tau).max()
    assert np.abs(native.q - exact.q).max() < 1e-6          # one RK6 step a period at Kp = 1000
    for engine, (_, lines) in runs.items():
        assert len(lines) == 2, engine
        for k, line in enumerate(lines):
            assert line.startswith(f"{path}: robots[{k}].model: joint 'joint1' passes its effort"
                                   f" limit ±320 N·m (robot{k + 1}, t = 0 s)"), line


@pytest.mark.parametrize("engine", list(Engine))
def test_a_position_limit_passed_warns_once_naming_the_model_and_joint(repo_root, tmp_path, engine):
    """Robot 2 starts with joint 2 at 2.2 rad, past the iiwa's ±120° (2.094
    rad), with gains low enough for the torques to stay within the effort
    limits: one warning, for robot 2's model, whatever the engine."""
    if engine == Engine.NATIVE and build.compiler() is None:
        pytest.skip("no C compiler")
    q0 = [[0.9, 0.6, 0.3, -0.9, 1.0, 1.1, 1.3], [0.75, 2.2, 0.65, -0.8, 0.9, 1.2, 1.2]]
    path = _two_arms(repo_root, tmp_path, q0=q0)
    _, lines = _run(path, engine, **{"simulation.duration": 0.3, "gains.kp": 1, "gains.kd": 2})
    assert lines == [f"{path}: robots[1].model: joint 'joint2' passes its position limit ±2.094 rad"
                     f" (robot2, t = 0 s): {LIMITS} (docs/specification.md, Limits)"]


# --- heterogeneous networks and what is refused -----------------------------------------


def test_different_joint_counts_are_refused_in_one_line(repo_root, tmp_path, capsys):
    """A 7-joint and a 6-joint arm: with 7 angles in q0 the model is refused
    (its key, its joint count), with 6 the q0 is; exit status 2, one line."""
    seven = [0.9, 0.6, 0.3, -0.9, 1.0, 1.1, 1.3]
    for q0, key, words in (
            ([seven, seven], "robots[1].model", "model 'ur5e.urdf' has 6 positions, 6 velocities and 6"
             " actuators; every robot needs 7 actuated joints, as many as its q0 has (synchronisation"
             " is joint by joint)"),
            ([seven, seven[:6]], "robots[1].q0", "has 6 angles, robot 1 has 7")):
        path = _two_arms(repo_root, tmp_path, models=("iiwa14.urdf", "ur5e.urdf"), q0=q0)
        assert main(["simulate", str(path), "--engine", "exact", "--no-plots",
                     "--out", str(tmp_path / "out")]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1, err
        assert f"{path.name}: {key}" in err and words in err, err


def test_native_and_exact_refuse_a_prismatic_joint_before_building(repo_root, tmp_path, monkeypatch):
    """A prismatic joint: both engines' `check` names the robot's model key
    and the joint, nothing is compiled, and the sweep's choice is the
    Diagram."""
    model = tmp_path / "slider.urdf"       # tests/models/prismatic_2joint.urdf, actuated
    model.write_text((repo_root / "tests/models/prismatic_2joint.urdf").read_text().replace(
        "</robot>", "".join(f'<transmission type="SimpleTransmission" name="t_{j}"><actuator name="m_{j}"/>'
                            f'<joint name="{j}"/><mechanicalReduction>1</mechanicalReduction></transmission>'
                            for j in ("turn", "slide")) + "</robot>"))
    raw = {"name": "slider", "robots": [{"name": "a", "q0": [0.1, 0.2], "model": str(model)},
                                        {"name": "b", "q0": [0.0, 0.1], "model": str(model)}],
        "gains": {"kp": 10, "kd": 20, "lambda": 2}, "network": {"weights": [[0, 1], [1, 0]]},
        "simulation": {"duration": 0.1}}
    path = tmp_path / "slider.yaml"
    path.write_text(yaml.safe_dump(raw))
    monkeypatch.setattr(build, "compile_library", lambda *a, **k: pytest.fail("compiled"))
    plan = prepare(load_scenario(path))
    for engine in (Engine.NATIVE, Engine.EXACT):
        reasons = engine_of(engine).check(plan)
        if engine == Engine.NATIVE and build.compiler() is None:
            continue
        assert reasons == [f"{path}: robots[0].model: engine {engine} supports revolute and fixed joints;"
                           " joint 'slide' is prismatic; use engine: diagram"]
        with pytest.raises(RunRefused):
            engine_of(engine).run(plan)
    assert choose_engine(plan) == Engine.DIAGRAM


# --- the commands on the arm scenarios ----------------------------------------------


def test_diagram_command_draws_the_7_joint_network(diagrams_dir, tmp_path):
    assert main(["diagram", str(diagrams_dir / "arms7.yaml"), "--out", str(tmp_path)]) == 0
    dot = (tmp_path / "arms7.dot").read_text()
    assert all(f"robot{i}.plant" in dot for i in range(1, 5))


@needs_compiler
def test_simulate_animates_the_6_joint_network(diagrams_dir, tmp_path):
    """--animate: one HTML file whose recording moves every link of every
    robot (Meshcat's commands, inlined as base64)."""
    html = tmp_path / "arms6.html"
    assert main(["simulate", str(diagrams_dir / "arms6.yaml"), "--engine", "native", "--duration", "0.4",
                 "--out", str(tmp_path / "run"), "--animate", str(html)]) == 0
    commands = [base64.b64decode(b) for b in
                re.findall(r'fetch\("data:[^";,]*;base64,([^"]+)"\)', html.read_text())]
    (recording,) = [c for c in commands if b"set_animation" in c[:40]]
    for i in range(3):
        for link in range(1, 7):
            assert f"{animation.ROBOTS_PATH}/{robot_name(i)}/link{link}".encode() in recording
    assert (tmp_path / "run" / "sync_errors.png").stat().st_size > 0


@pytest.mark.slow
def test_figures_command_on_arms7(diagrams_dir, tmp_path):
    """The paper's figures of arms7: uniform delays 0, 0.5 and 1 s in place
    of its link_delays (about 13 s: seven-panel figures)."""
    assert main(["figures", str(diagrams_dir / "arms7.yaml"), "--quick", "--duration", "0.2", "--no-scene",
                 "--out", str(tmp_path)]) == 0
    assert (tmp_path / "fig10_11_delays.png").stat().st_size > 0
    assert (tmp_path / "fig09_joints_delay_1.png").stat().st_size > 0


@needs_compiler
def test_sweep_chooses_exact_then_native_on_arms7(diagrams_dir, tmp_path):
    """The sweep's engine choice: exact without model error, native with
    it (the exact engine refuses model error)."""
    out = tmp_path / "sweep"
    assert main(["sweep", str(diagrams_dir / "arms7.yaml"), "--set", "simulation.duration=0.2",
                 "--set", "controller_model.mass_scale=1,1.3", "--workers", "1", "--no-plots",
                 "--no-margin", "--out", str(out)]) == 0
    rows = (out / "sweep.csv").read_text().splitlines()
    header = rows[0].split(",")
    engines = {float(r.split(",")[header.index("controller_model.mass_scale")]):
               r.split(",")[header.index("engine")] for r in rows[1:]}
    assert engines == {1.0: Engine.EXACT, 1.3: Engine.NATIVE}


@pytest.mark.slow
def test_analyze_command_on_arms7(diagrams_dir, tmp_path, capsys):
    """analyze (without the simulated margin) on the 7-joint network: the
    report for both delay models, stable at the scenario's link delays
    (about 50 s here: the sampled loop's scan)."""
    assert main(["analyze", str(diagrams_dir / "arms7.yaml"), "--no-simulate", "--out", str(tmp_path)]) == 0
    assert (tmp_path / "analysis.json").stat().st_size > 0
    table = capsys.readouterr().out
    row = next(line for line in table.splitlines() if line.startswith("stable at the scenario's delay"))
    assert row.count("True (0.3 s)") == 2, row


def test_analyze_command_on_arms6(diagrams_dir, tmp_path, capsys):
    """analyze on the 6-joint network (11 path delays): the Jensen LMI of
    1035 unknowns is not solved (a bisection of minute-long solves took
    about 25 minutes), the rest is reported in seconds: the continuous and
    the sampled loop stable for every delay."""
    assert main(["analyze", str(diagrams_dir / "arms6.yaml"), "--no-simulate", "--out", str(tmp_path)]) == 0
    rows = dict(line.split("  ", 1) for line in capsys.readouterr().out.splitlines()
                if line.startswith(("Jensen LMI", "exact margin, continuous", "sampled loop", "stable at")))
    assert rows["Jensen LMI (sound) [s]"].split() == ["not", "solved", "(too", "large)"] * 2
    assert rows["exact margin, continuous delays [s]"].count("stable for every delay") == 2
    assert rows["sampled loop (what runs): stable up to"].count("every delay (torus test") == 2
    assert rows["stable at the scenario's delay (sampled)"].count("True (0.3 s)") == 2


# --- both FMUs ----------------------------------------------------------------------


@needs_compiler
@pytest.mark.slow
def test_both_fmus_run_the_7_joint_network_in_fmpy_and_agree(diagrams_dir, tmp_path, monkeypatch):
    """arms7 (four model files of 7 joints) exported as the Diagram FMU
    (FMI 2, integrator accuracy 1e-8) and the native FMU (FMI 3, built with
    an empty cache), driven by fmpy for 0.6 s: q within 1e-7 rad of each
    other and of the native engine."""
    pytest.importorskip("pythonfmu")
    fmpy = pytest.importorskip("fmpy")
    from drakesync.fmu.export import export_fmu
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "empty-cache"))
    path = diagrams_dir / "arms7.yaml"
    fmus = {"diagram": export_fmu(path, tmp_path / "diagram.fmu", fmi=2,
                                  overrides={"simulation.integrator.accuracy": 1e-8}),
            "native": export_fmu(path, tmp_path / "native.fmu", fmi=3, native=True)}
    names = [f"robot{i}.q[{j}]" for i in range(1, 5) for j in range(1, 8)]
    q = {}
    for kind, fmu in fmus.items():
        out = fmpy.simulate_fmu(str(fmu), fmi_type="CoSimulation", stop_time=SHORT_S, step_size=0.01,
                                output_interval=0.01, output=names)
        q[kind] = np.column_stack([out[name] for name in names])
    engine, _ = _run(path, Engine.NATIVE)
    assert q["native"].shape == q["diagram"].shape == (61, 28)
    assert np.abs(q["native"] - q["diagram"]).max() < 1e-7
    assert np.abs(q["native"] - engine.q.reshape(len(engine.q), -1)).max() < 1e-9
    assert np.abs(q["native"][-1] - q["native"][0]).max() > 0.1          # the arms moved


# --- the benchmark's rows ----------------------------------------------------------


@needs_compiler
@pytest.mark.slow
def test_arms_benchmark_rows(tmp_path, monkeypatch):
    """`bench.py --arms --short`: every row measured, the runs close to the
    tight Diagram (so that neither the rows nor their command can rot)."""
    from paths import BENCHMARKS
    monkeypatch.syspath_prepend(str(BENCHMARKS))
    import bench
    document = bench.main(["--arms", "--short", "--out", str(tmp_path)])
    assert (tmp_path / "arms.json").stat().st_size > 0
    rows = {(r["scenario"], r["mass_scale"], r["engine"], r["measurement"]): r for r in document["rows"]}
    for scale in bench.ARMS_MASS_SCALES:
        for measurement in ("cold build s", "warm build s", "rebuild in process s", "s per sim s"):
            assert rows[("arms7", scale, "native", measurement)]["value"] > 0
        assert rows[("arms7", scale, "native", "s per sim s")]["max_dq_rad"] < 1e-7
    assert rows[("arms7", 1.0, "exact", "s per sim s")]["max_dq_rad"] < 1e-8
    assert ("arms7", 1.3, "exact", "build s") not in rows          # the exact engine refuses model error


@needs_compiler
def test_a_process_traces_each_arm_model_once(diagrams_dir, monkeypatch):
    """A second build of arms6 in the same process (a sweep worker's next
    point) takes the traced code it kept: no tracing, the same library."""
    from drakesync.native import codegen, program
    scenario = load_scenario(diagrams_dir / "arms6.yaml", overrides={"gains.kp": 12})
    first = program(scenario)
    monkeypatch.setattr(codegen, "trace_model", lambda *a, **k: pytest.fail("traced again"))
    again = program(load_scenario(diagrams_dir / "arms6.yaml", overrides={"gains.kp": 13}))
    assert again.cache_hit and again.path == first.path and again.source == first.source
