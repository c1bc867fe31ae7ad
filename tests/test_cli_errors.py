"""Bad input: every user mistake exits 2 with one line and no traceback.

The command line runs as a subprocess, all cases at once (they are
independent), and each case is its own test.
"""

import os
import subprocess
import sys

import pytest
import yaml
from paths import PAPER as PAPER_YAML
from paths import REPO_ROOT as ROOT

DRAKESYNC = [sys.executable, "-m", "drakesync.cli"]
PAPER = yaml.safe_load(PAPER_YAML.read_text())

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
    assert (f"drakesync: warning: {path}: network.weights: the network graph is disconnected"
            " (robot1, robot2; robot3): robots in different components cannot synchronise") in process.stderr
    assert (tmp_path / "out" / "metrics.json").is_file()


# The scenario loader's refusals (issue 12), through the command line: one
# table of (scenario file text or None for a directory, options, words).
RING5_TEXT = (ROOT / "diagrams" / "ring5.yaml").read_text()
PAPER_TEXT = PAPER_YAML.read_text()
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
    # Issue 23: the loss in its normal form is one number; a named negative jitter entry; the
    # burst chain's keys asked for alike when the block is empty or absent; a relative accuracy.
    "loss text": (PAPER_TEXT, ["--set", "communication.loss=abc"],
                  ["communication.loss: expected a probability (one number for every link)", "'abc'"]),
    "loss true": (PAPER_TEXT, ["--set", "communication.loss=true"],
                  ["communication.loss: expected a probability", "got True"]),
    "loss flat list": (PAPER_TEXT, ["--set", "communication.loss=[0.1, 0.2, 0.3]"],
                       ["communication.loss: expected a probability", "N×N matrix"]),
    "negative jitter": (PAPER_TEXT, ["--set", "communication.jitter=[1.5, -0.5]"],
                        ["communication.jitter[1]: -0.5 is negative"]),
    "empty gilbert_elliott": (PAPER_TEXT, ["--set", "communication.loss_model=gilbert_elliott",
                                           "--set", "communication.gilbert_elliott={}"],
                              ["communication.gilbert_elliott.good_to_bad: missing key"]),
    "absent gilbert_elliott": (PAPER_TEXT, ["--set", "communication.loss_model=gilbert_elliott"],
                               ["communication.gilbert_elliott: missing key",
                                "needs good_to_bad and bad_to_good"]),
    "accuracy 10": (PAPER_TEXT, ["--set", "simulation.integrator.accuracy=10"],
                    ["simulation.integrator.accuracy: must be in (0, 1), got 10"]),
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


def test_delay_option_and_set_say_which_wins(tmp_path):
    """`--delay` beside `--set communication.delay=...`: one warning names
    the winner (--delay); 0.505 s, off the period grid, shows that it is
    what the loader read."""
    path = tmp_path / "paper.yaml"
    path.write_text(PAPER_TEXT)
    options = ["--no-plots", "--set", "communication.delay=1", "--delay", "0.505"]
    process = subprocess.run(DRAKESYNC + ["simulate", str(path)] + options, capture_output=True, text=True,
                             cwd=tmp_path, env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert process.returncode == 2 and "Traceback" not in process.stderr
    assert process.stderr.splitlines() == [
        "drakesync: warning: --delay 0.505 wins over --set communication.delay=1"
        " (both set communication.delay)",
        f"drakesync: error: {path}: communication.delay: 0.505 s is not a whole number of communication"
        " periods h = 0.01 s"]


# Damaged `communication.schedule` files (issue 23): one line "not a schedule
# file: ...", exit 2.  Each case writes SCHEDULE (the file the scenario
# replays) from the bytes of a good schedule.npz.

def _flip_in_held(good: bytes) -> bytes:
    """A byte in the middle of held.npy's compressed data flipped."""
    import io
    import zipfile
    info = zipfile.ZipFile(io.BytesIO(good)).getinfo("held.npy")
    start = info.header_offset + 30 + len(info.filename.encode()) + len(info.extra)
    data = bytearray(good)
    data[start + info.compress_size // 2] ^= 0xFF
    return bytes(data)


def _resaved(**replace):
    def damage(good: bytes) -> bytes:
        import io

        import numpy as np
        arrays = dict(np.load(io.BytesIO(good)))
        arrays.update(replace)
        buffer = io.BytesIO()
        np.savez(buffer, **{k: v for k, v in arrays.items() if v is not None})
        return buffer.getvalue()
    return damage


def _single_npy(good: bytes) -> bytes:
    import io

    import numpy as np
    buffer = io.BytesIO()
    np.save(buffer, np.load(io.BytesIO(good))["held"])
    return buffer.getvalue()


SCHEDULE_CASES = {
    "truncated": (lambda good: good[: len(good) // 2], ["BadZipFile"]),
    "100-byte head": (lambda good: good[:100], ["BadZipFile"]),
    "flipped byte in held.npy": (_flip_in_held, ["damaged"]),
    "npy under the npz name": (_single_npy, ["one ndarray, not an .npz archive of held"]),
    "empty": (lambda good: b"", ["empty or cut short"]),
    "period of shape (2,)": (_resaved(period=[0.01, 0.01]), ["period must be one number", "(2,)"]),
    "period as text": (_resaved(period="0.01"), ["period must be one number", "<U4"]),
    "held missing": (_resaved(held=None), ["no held in it"]),
}


@pytest.fixture(scope="module")
def schedule_outcomes(tmp_path_factory):
    import copy

    from drakesync.network import Network
    from drakesync.scenario import with_overrides
    from drakesync.schedule import make_schedule
    tmp = tmp_path_factory.mktemp("schedules")
    data = copy.deepcopy(PAPER)
    data["simulation"]["duration"] = 0.2
    data["communication"]["delay"] = 0.1
    (tmp / "lossy.yaml").write_text(yaml.safe_dump(data))
    from drakesync.scenario import load_scenario
    lossy = with_overrides(load_scenario(tmp / "lossy.yaml"), {"communication.loss": 0.2})
    make_schedule(lossy, Network.from_scenario(lossy)).save(tmp / "good.npz")
    good = (tmp / "good.npz").read_bytes()
    running = {}
    for k, (case, (damage, _)) in enumerate(SCHEDULE_CASES.items()):
        (tmp / f"s{k}.npz").write_bytes(damage(good))
        scenario = tmp / f"s{k}.yaml"
        scenario.write_text(yaml.safe_dump({**data, "communication": {**data["communication"],
                                                                      "schedule": f"s{k}.npz"}}))
        running[case] = (f"s{k}.npz", subprocess.Popen(
            DRAKESYNC + ["simulate", str(scenario), "--no-plots", "--out", str(tmp / f"out{k}")],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=tmp,
            env={**os.environ, "PYTHONPATH": str(ROOT)}))
    results = {}
    for case, (name, process) in running.items():
        stdout, stderr = process.communicate(timeout=300)
        results[case] = (name, process.returncode, stderr)
    assert not list(tmp.glob("out*")), "a refused scenario must write nothing"
    return results


@pytest.mark.parametrize("case", list(SCHEDULE_CASES))
def test_damaged_schedule_file_exits_2_with_one_line(case, schedule_outcomes):
    name, code, stderr = schedule_outcomes[case]
    lines = stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in stderr, stderr
    assert "communication.schedule: not a schedule file: " in lines[0] and name in lines[0], lines[0]
    for word in SCHEDULE_CASES[case][1]:
        assert word in lines[0], lines[0]
    assert code == 2


def test_an_empty_compare_delays_is_refused():
    """Issue 23: `--compare-delays ''` ran the scenario once, without a word."""
    run = subprocess.run([*DRAKESYNC, "simulate", str(PAPER_YAML), "--compare-delays", ""],
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == 2
    assert run.stderr.strip().splitlines() == ["drakesync: error: --compare-delays: give at least one delay"]
