"""The prepared run (drakesync.plan): what a scenario implies is derived once,
and every engine reads it from the Plan."""

import collections

import numpy as np
import pytest

from drakesync import arm, plan, schedule
from drakesync.cli import main
from drakesync.network import Network
from drakesync.plan import prepare
from drakesync.scenario import load_scenario
from drakesync.simulate import choose_engine, engine_of, simulate

LOSSY = {"communication.loss": 0.1, "communication.seed": 3, "simulation.duration": 1.0}


@pytest.fixture
def counts(monkeypatch):
    """Counts Network.from_scenario, make_schedule and model-file parses of
    controller models (by file name) while a test runs."""
    seen = collections.Counter()

    def counting(name, function):
        def wrapper(*args, **kwargs):
            seen[name] += 1
            return function(*args, **kwargs)
        return wrapper

    monkeypatch.setattr(Network, "from_scenario",
                        classmethod(counting("network", Network.from_scenario.__func__)))
    draw = counting("schedule", schedule.make_schedule)
    monkeypatch.setattr(schedule, "make_schedule", draw)
    monkeypatch.setattr(plan, "make_schedule", draw)
    make_model = arm.make_controller_model

    def parse(*, scenario, robot_index):
        seen[arm.arm_model_file(scenario, robot_index).name] += 1
        return make_model(scenario=scenario, robot_index=robot_index)
    monkeypatch.setattr(arm, "make_controller_model", parse)
    return seen


@pytest.mark.parametrize("engine", ["exact", "native", "diagram"])
def test_one_simulate_derives_everything_once(engine, paper_yaml, counts):
    scenario = load_scenario(paper_yaml, overrides={**LOSSY, "simulation.engine": engine})
    counts.clear()
    result = simulate(scenario)
    assert result.schedule is not None and result.schedule.held.shape == (101, 6)
    assert counts == {"network": 1, "schedule": 1, "planar_2link.urdf": 1}


def test_the_simulate_command_derives_everything_once(paper_yaml, tmp_path, counts):
    sets = [item for key, value in LOSSY.items() for item in ("--set", f"{key}={value}")]
    assert main(["simulate", str(paper_yaml), *sets, "--engine", "exact", "--no-plots",
                 "--out", str(tmp_path / "run")]) == 0
    assert counts == {"network": 1, "schedule": 1, "planar_2link.urdf": 1}


def test_a_sweep_point_checks_and_chooses_on_one_plan(paper_yaml, counts):
    prepared = prepare(load_scenario(paper_yaml, overrides=LOSSY))
    counts.clear()
    assert choose_engine(prepared) == "exact"
    assert engine_of("native").check(prepared) == []
    assert counts == {"planar_2link.urdf": 1}          # parsed on first use, then kept


def test_the_link_table_is_the_network_links(diagrams_dir):
    net = prepare(load_scenario(diagrams_dir / "ring5.yaml")).network
    table = net.table
    assert [(link.sender, link.receiver, link.steps) for link in net.links] == \
        list(zip(table.sender.tolist(), table.receiver.tolist(), table.steps.tolist()))
    for i in range(net.n_robots):
        incoming = net.incoming(i)
        assert [link.sender for link in incoming] == table.sender[table.ptr[i]:table.ptr[i + 1]].tolist()
        assert table.longest[i] == net.own_history_steps(i)[-1]
    np.testing.assert_array_equal(table.beta, [net.beta[link.receiver, link.sender] for link in net.links])
    np.testing.assert_array_equal(table.weight, [net.K[link.receiver, link.sender] for link in net.links])


@pytest.mark.parametrize("duration, log_period, samples, log_every", [
    (0.3, 0.01, 31, 1), (30.0, 0.1, 301, 10), (1.0, 0.015, 67, None),
])
def test_the_time_grid(paper_yaml, duration, log_period, samples, log_every):
    grid = prepare(load_scenario(paper_yaml, overrides={
        "simulation.duration": duration, "simulation.log_period": log_period})).grid
    assert grid.n_samples == samples and grid.log_every == log_every
    assert grid.n_periods == round(duration / 0.01) + 1
    if log_every:                                   # on the communication grid exactly
        np.testing.assert_array_equal(grid.log_times, np.arange(samples) * log_every * 0.01)


def test_a_robots_part_of_the_plan(diagrams_dir):
    prepared = prepare(load_scenario(diagrams_dir / "ring5.yaml"))
    robot = prepared.robot(2)
    assert robot.name == "robot3"
    assert [link.sender for link in robot.incoming] == [1, 3]
    np.testing.assert_array_equal(robot.kp, prepared.network.kp[2])
    assert robot.arm is prepared.arms[0] and robot.arm.robots == (0, 1, 2, 3, 4)


def test_a_native_fmu_export_derives_everything_once(paper_yaml, tmp_path, counts):
    """The native FMU's spec, sources and constants read one plan."""
    from drakesync.fmu.native import export_native_fmu
    export_native_fmu(paper_yaml, tmp_path / "paper.fmu")
    assert counts == {"network": 1, "planar_2link.urdf": 1}
