"""Memory and run-length limits estimated from a scenario (drakesync.limits)."""

import re

import pytest
from paths import DIAGRAMS

from drakesync.diagram import build_network
from drakesync.errors import RunRefused, UsageError
from drakesync.limits import (
    DEFAULT_MEMORY_LIMIT_BYTES,
    MAX_STEPS_ENV,
    MEMORY_LIMIT_ENV,
    check_limits,
    check_memory,
    check_run_length,
    format_size,
    parse_size,
)
from drakesync.network_link import NetworkLink
from drakesync.plan import estimate_memory
from drakesync.scenario import load_scenario


@pytest.fixture(autouse=True)
def default_limits(monkeypatch):
    monkeypatch.delenv(MEMORY_LIMIT_ENV, raising=False)
    monkeypatch.delenv(MAX_STEPS_ENV, raising=False)


def _paper(**overrides):
    return load_scenario(DIAGRAMS / "paper.yaml", overrides=overrides)


def test_paper_estimate_counts_every_delay_line_and_sample():
    e = estimate_memory(_paper())
    # 6 links + 3 own-history lines, 50 steps each: 9 · 51 · 2n doubles (n = 2).
    assert e.delay_line_bytes == 9 * 51 * 4 * 8
    # 30 s / 0.01 s + 1 samples of 4nN + n = 26 signals.
    assert (e.samples, e.log_bytes) == (3001, 3001 * 26 * 8)
    assert e.min_steps == 3000
    assert e.peak_bytes == 6 * e.delay_line_bytes + 2 * e.log_bytes
    assert check_limits(_paper()) == e


def test_local_model_and_zero_delay_have_fewer_lines():
    assert estimate_memory(_paper(**{"communication.model": "local"})).delay_line_bytes == 6 * 51 * 4 * 8
    e = estimate_memory(_paper(**{"communication.delay": 0.0}))
    assert e.delay_line_bytes == 0 and e.min_steps == 3000        # max_step 0.01 s


def test_ring5_link_delays_give_their_own_lengths():
    s = load_scenario(DIAGRAMS / "ring5.yaml")
    lines = [10, 40, 20, 30, 30, 25, 15, 50, 35, 45]        # link steps, then own histories
    own = [[20, 35], [10, 30], [30, 15], [25, 45], [40, 50]]
    doubles = sum((k + 1) * 4 for k in lines) + sum((k + 1) * 4 for steps in own for k in steps)
    assert estimate_memory(s).delay_line_bytes == doubles * 8


def test_lossy_links_count_their_rings_as_the_diagram_holds_them():
    """Loss and jitter: every line's state is its ring (the depth its drawn
    schedule needs), counted as the built Diagram's discrete state."""
    scenario = _paper(**{"communication.loss": 0.3, "communication.jitter": 3,
                         "simulation.duration": 5.0})
    net = build_network(scenario, logging=False)
    context = net.diagram.CreateDefaultContext()
    held = sum(context.get_discrete_state(k).size() for k in range(context.num_discrete_state_groups()))
    visible = sum(isinstance(line.system, NetworkLink) for line in net.delays.values())
    assert visible == len(net.delays) == 15    # 6 links; per robot 2 like-aged own lines, the oldest
    e = estimate_memory(scenario)
    assert e.delay_line_bytes == (held - visible) * 8       # less each ring's visible index
    assert e.delay_line_bytes > estimate_memory(_paper(**{"simulation.duration": 5.0})).delay_line_bytes


@pytest.mark.filterwarnings("ignore:.*longer than the run")
def test_huge_delay_is_refused_with_the_estimate_and_the_override(monkeypatch):
    s = _paper(**{"communication.delay": 100000})
    with pytest.raises(RunRefused) as info:
        check_memory(s)
    message = str(info.value)
    assert "\n" not in message
    assert re.match(r".*paper\.yaml: the run would need about 16\.1 GiB of memory \(delay lines 2\.68 GiB"
                    r" of state, logs 610 KiB for 3001 samples\), past the limit of 4 GiB; .*"
                    r"set DRAKESYNC_MEMORY_LIMIT \(e\.g\. 16GiB\) to allow it$", message), message
    monkeypatch.setenv(MEMORY_LIMIT_ENV, "20GiB")
    assert check_memory(s).peak_bytes > DEFAULT_MEMORY_LIMIT_BYTES
    assert check_memory(s, limit_bytes=17 * 2**30).delay_line_bytes == 9 * 10_000_001 * 4 * 8


def test_tiny_log_period_is_refused_for_memory_and_length():
    s = _paper(**{"simulation.log_period": 1e-6})
    with pytest.raises(RunRefused, match=r"logs 5\.81 GiB for 30000001 samples"):
        check_memory(s)
    with pytest.raises(RunRefused, match=r"at least 3e\+07 integrator steps"):
        check_run_length(s)


def test_tiny_period_is_refused_for_its_length(monkeypatch):
    s = _paper(**{"communication.period": 1e-7})
    with pytest.raises(RunRefused) as info:
        check_run_length(s)
    assert re.search(r"paper\.yaml: the run takes at least 3e\+08 integrator steps .* past the limit of"
                     r" 1e\+07; .* set DRAKESYNC_MAX_STEPS to allow it$", str(info.value))
    monkeypatch.setenv(MAX_STEPS_ENV, "1e9")
    assert check_run_length(s) == 300_000_000


@pytest.mark.parametrize("text, expected", [
    ("4294967296", 2**32), ("4GiB", 2**32), ("4.5 GB", 4_500_000_000), ("512mib", 2**29), ("1e9", 10**9),
])
def test_parse_size(text, expected):
    assert parse_size(text) == expected


@pytest.mark.parametrize("text", ["lots", "4 parsecs", "", "-1GB"])
def test_bad_limit_is_a_usage_error(text, monkeypatch):
    monkeypatch.setenv(MEMORY_LIMIT_ENV, text)
    with pytest.raises(UsageError, match=rf"^{MEMORY_LIMIT_ENV}=.*: expected bytes or a size such as 16GiB$"):
        check_memory(_paper())


def test_format_size():
    assert [format_size(b) for b in (800, 12 * 2**10, 1.5 * 2**30)] == ["800 B", "12 KiB", "1.5 GiB"]


def test_a_long_diagram_run_is_announced():
    """log_period 1e-6 s for 1 s: a million samples at 0.7 ms each on the
    Diagram, said up front (the step count is known); the paper run and the
    fast engines are not."""
    from drakesync.limits import warn_if_long
    from drakesync.plan import prepare
    long = {"simulation.duration": 1.0, "simulation.log_period": 1e-6}
    with pytest.warns(UserWarning, match=r"paper\.yaml: this Diagram run takes at least 1e\+06 integrator"
                                         r" steps and logs 1e\+06 samples: expect about 13 minutes"):
        assert warn_if_long(prepare(_paper(**long, **{"simulation.engine": "diagram"}))) > 600
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert warn_if_long(prepare(_paper(**{"simulation.engine": "diagram"}))) < 10
        warn_if_long(prepare(_paper(**long, **{"simulation.engine": "native"})))
