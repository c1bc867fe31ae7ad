"""Bad input: every user mistake exits 2 with one line and no traceback.

The command line runs as a subprocess, all cases at once (they are
independent), and each case is its own test.
"""

import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
DRAKESYNC = [sys.executable, "-m", "drakesync.cli"]
PAPER = yaml.safe_load((ROOT / "diagrams" / "paper.yaml").read_text())

ONE_JOINT_URDF = """<?xml version="1.0"?>
<robot name="one">
  <link name="base"/>
  <link name="rod"><inertial><mass value="1"/>
    <inertia ixx="0" ixy="0" ixz="0" iyy="0.1" iyz="0" izz="0.1"/></inertial></link>
  <joint name="j" type="continuous"><parent link="base"/><child link="rod"/>
    <axis xyz="0 -1 0"/></joint>
  <transmission type="SimpleTransmission" name="t"><actuator name="m"/><joint name="j"/>
    <mechanicalReduction>1</mechanicalReduction></transmission>
</robot>
"""


def _edit(path_keys, value):
    def edit(data):
        node = data
        for key in path_keys[:-1]:
            node = node[key]
        if value is _DELETE:
            del node[path_keys[-1]]
        else:
            node[path_keys[-1]] = value
        return data
    return edit


_DELETE = object()

# case -> (edit of the paper scenario or raw text, words the message must contain)
CASES = {
    "missing file": (None, ["no such scenario file"]),
    "yaml syntax": ("robots: [\n  - {name: a", ["YAML syntax error"]),
    "unknown key": (_edit(["gains", "kdd"], 3), ["gains.kdd", "unknown key"]),
    "missing key": (_edit(["gains", "kp"], _DELETE), ["gains.kp", "missing"]),
    "q0 length": (_edit(["robots", 1, "q0"], [1.0]), ["robots[1].q0", "same number of joints"]),
    "gain length": (_edit(["gains", "kd"], [20, 15]), ["gains.kd", "has 2 entries"]),
    "joint gain length": (_edit(["gains", "kp"], [[1, 2, 3]] * 3), ["gains.kp", "2 numbers"]),
    "nan": (_edit(["gains", "kp"], float("nan")), ["gains.kp", "finite"]),
    "inf": (_edit(["communication", "delay"], float("inf")), ["communication.delay", "finite"]),
    "text for number": (_edit(["communication", "delay"], "half"), ["communication.delay",
                                                                   "expected a number"]),
    "negative weight": (_edit(["network", "weights", 0, 1], -0.8), ["network.weights",
                                                                    "non-negative"]),
    "no spanning tree": (_edit(["network", "weights"], [[0, 0, 0], [0, 0, 0], [0.5, 0.2, 0]]),
                         ["network.weights", "no spanning tree"]),
    "diagonal": (_edit(["network", "weights", 1, 1], 0.3), ["network.weights", "diagonal"]),
    "weights shape": (_edit(["network", "weights"], [[0, 1], [1, 0]]), ["network.weights",
                                                                        "3×3"]),
    "negative delay": (_edit(["communication", "delay"], -0.5), ["communication.delay",
                                                                 "non-negative"]),
    "delay not multiple": (_edit(["communication", "delay"], 0.505), ["communication.delay",
                                                                      "whole number"]),
    "period": (_edit(["communication", "period"], 0.0), ["communication.period", "positive"]),
    "duration": (_edit(["simulation", "duration"], -1), ["simulation.duration", "positive"]),
    "delay model": (_edit(["communication", "model"], "lagged"), ["communication.model",
                                                                  "paper, local"]),
    "negative kp": (_edit(["gains", "kp"], -18), ["gains.kp", "positive"]),
    "missing model file": (_edit(["robots", 0, "model"], "nothere.urdf"), ["robots[0].model",
                                                                           "no such model"]),
    "wrong joint count": (_edit(["robots", 2, "model"], "one.urdf"), ["robots[2].model",
                                                                      "1 positions"]),
    "bad set path": ("--set", ["communication.dlay", "unknown key path"]),
}


def _launch(case, tmp):
    edit, _ = CASES[case]
    path = tmp / f"{case.replace(' ', '_')}.yaml"
    extra = []
    if edit is None:
        path = tmp / "does_not_exist.yaml"
    elif edit == "--set":
        path.write_text(yaml.safe_dump(PAPER))
        extra = ["--set", "communication.dlay=0.5"]
    elif isinstance(edit, str):
        path.write_text(edit)
    else:
        import copy
        path.write_text(yaml.safe_dump(edit(copy.deepcopy(PAPER))))
    return subprocess.Popen(
        DRAKESYNC + ["simulate", str(path), "--no-plots", "--out", str(tmp / "out")] + extra,
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=tmp,
        env={**os.environ, "PYTHONPATH": str(ROOT)})


@pytest.fixture(scope="module")
def outcomes(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("bad")
    (tmp / "one.urdf").write_text(ONE_JOINT_URDF)
    running = {case: _launch(case, tmp) for case in CASES}
    results = {}
    for case, process in running.items():
        stdout, stderr = process.communicate(timeout=300)
        results[case] = (process.returncode, stdout, stderr)
    assert not (tmp / "out").exists(), "a refused scenario must write nothing"
    return results


@pytest.mark.parametrize("case", list(CASES))
def test_bad_input_exits_2_with_one_line(case, outcomes):
    code, stdout, stderr = outcomes[case]
    assert code == 2, stderr
    assert "Traceback" not in stderr
    lines = stderr.strip().splitlines()
    assert len(lines) == 1, stderr
    for word in CASES[case][1]:
        assert word in lines[0], lines[0]


def test_disconnected_graph_warns_and_runs(tmp_path):
    import copy
    data = copy.deepcopy(PAPER)
    data["network"]["weights"] = [[0, 0.8, 0], [0.8, 0, 0], [0, 0, 0]]
    data["simulation"]["duration"] = 0.2
    path = tmp_path / "split.yaml"
    path.write_text(yaml.safe_dump(data))
    process = subprocess.run(DRAKESYNC + ["simulate", str(path), "--no-plots", "--out",
                                          str(tmp_path / "out")],
                             capture_output=True, text=True, env={**os.environ,
                                                                  "PYTHONPATH": str(ROOT)})
    assert process.returncode == 0, process.stderr
    assert "disconnected" in process.stderr and "cannot synchronise" in process.stderr
    assert (tmp_path / "out" / "metrics.json").is_file()


# The scenario loader's refusals (issue 12), through the command line: one
# table of (scenario file text or None for a directory, options, words).
RING5_TEXT = (ROOT / "diagrams" / "ring5.yaml").read_text()
PAPER_TEXT = (ROOT / "diagrams" / "paper.yaml").read_text()
LOADER_CASES = {
    "directory": (None, [], ["is a directory, not a scenario file"]),
    "gains not a mapping": (PAPER_TEXT, ["--set", "gains=5"],
                            ["gains: expected a mapping with kp, kd, lambda"]),
    "absolute name": (PAPER_TEXT, ["--set", "name=/abs/path"], ["name: '/abs/path'", "plain file name"]),
    "name outside results": (PAPER_TEXT.replace("name: paper", "name: ../../x"), [],
                             ["name: '../../x'", "plain file name"]),
    "top level a list": ("- 1\n- 2\n", ["--duration", "0.2"],
                         ["expected a mapping of keys at the top level"]),
    "duplicate key": (PAPER_TEXT + "gains:\n  kp: 1\n  kd: 1\n", [],
                      ["duplicate key 'gains'", "first at line"]),
    "delay with link_delays": (RING5_TEXT, ["--delay", "1"],
                               ["communication.delay: a uniform delay", "link_delays"]),
    "compare-delays with link_delays": (RING5_TEXT, ["--compare-delays", "0,1"],
                                        ["communication.delay: a uniform delay"]),
    "velocity implicit euler": (PAPER_TEXT, ["--set", "simulation.integrator.scheme=velocity_implicit_euler"],
                                ["velocity_implicit_euler cannot be used here", "implicit_euler"]),
    "log period past the run": (PAPER_TEXT, ["--duration", "0.2", "--set", "simulation.log_period=0.5"],
                                ["simulation.log_period: 0.5 s is not shorter than simulation.duration"]),
}


@pytest.fixture(scope="module")
def loader_outcomes(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("loader") / "work"
    tmp.mkdir()
    running = {}
    for case, (text, options, _) in LOADER_CASES.items():
        path = tmp / f"{case.replace(' ', '_')}.yaml"
        if text is None:
            path.mkdir()
        else:
            path.write_text(text)
        running[case] = subprocess.Popen(
            DRAKESYNC + ["simulate", str(path), "--no-plots"] + options,
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=tmp,
            env={**os.environ, "PYTHONPATH": str(ROOT)})
    results = {}
    for case, process in running.items():
        stdout, stderr = process.communicate(timeout=300)
        results[case] = (process.returncode, stdout, stderr)
    assert not (tmp / "results").exists() and not (tmp.parent.parent / "x").exists()
    return results


@pytest.mark.parametrize("case", list(LOADER_CASES))
def test_loader_refusal_exits_2_with_one_line(case, loader_outcomes):
    code, stdout, stderr = loader_outcomes[case]
    assert code == 2, stderr
    lines = stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in stderr, stderr
    for word in LOADER_CASES[case][2]:
        assert word in lines[0], lines[0]
