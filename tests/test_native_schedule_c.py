"""drakesync/native/schedule.c, the arrival schedule in plain C, against
NumPy: its Philox4x64-10 doubles against `schedule.uniforms` (and raw words
against `numpy.random.Philox`, the counter's carry included), its jitter
search against `numpy.searchsorted`, and `dss_draw`'s held array against
`make_schedule`, bit for bit, for every kind of scenario; the prefix
property and `dss_ring_depth` against `schedule.ring_depth`.

The C text is compiled with the system compiler (`$CC` or `cc`; the tests
skip with the reason where there is none) twice: with the 128-bit product
of GCC/Clang and with the portable one (-DDSS_NO_INT128), each warning-free
under -std=c99 -Wall -Wextra (-Werror), behind the small exported wrapper
below that reaches its static helpers.
"""

import ctypes
import os
import shlex
import shutil
import subprocess

import numpy as np
import pytest
from paths import REPO_ROOT as REPO

from drakesync.network import Network
from drakesync.scenario import jitter_probabilities, load_scenario, loss_matrix
from drakesync.schedule import make_schedule, ring_depth, uniforms

SOURCE = REPO / "drakesync" / "native" / "schedule.c"
PAPER = REPO / "diagrams" / "paper.yaml"
RING5 = REPO / "diagrams" / "ring5.yaml"
FLAGS = ["-std=c99", "-O2", "-fno-math-errno", "-Wall", "-Wextra", "-fPIC", "-Werror"]

# Test scaffolding: exported doors to schedule.c's static Philox and jitter
# search (the library's own entry points are dss_draw and dss_ring_depth).
WRAPPER = r"""
#include "schedule.c"

void dsst_raw(const uint64_t *key, const uint64_t *counter, long size, uint64_t *out)
{
    dss_philox g;
    long i;
    dss_philox_init(&g, key, counter);
    for (i = 0; i < size; i++)
        out[i] = dss_philox_next(&g);
}

void dsst_uniforms(uint64_t seed, int sender, int receiver, int stream, long size, double *out)
{
    dss_philox g;
    long i;
    dss_philox_link(&g, seed, sender, receiver, stream);
    for (i = 0; i < size; i++)
        out[i] = dss_philox_double(&g);
}

void dsst_jitter(const double *cumulative, int n, const double *u, long size, int *out)
{
    long i;
    for (i = 0; i < size; i++)
        out[i] = dss_jitter_periods(cumulative, n, u[i]);
}
"""

INT_P = ctypes.POINTER(ctypes.c_int)
DOUBLE_P = ctypes.POINTER(ctypes.c_double)
U64_P = ctypes.POINTER(ctypes.c_uint64)


class Spec(ctypes.Structure):
    """dss_spec, field for field."""

    _fields_ = [
        ("seed", ctypes.c_uint64),
        ("n_links", ctypes.c_int),
        ("sender", INT_P),
        ("receiver", INT_P),
        ("steps", INT_P),
        ("scheduled", INT_P),
        ("loss", DOUBLE_P),
        ("gilbert_elliott", ctypes.c_int),
        ("good_to_bad", ctypes.c_double),
        ("bad_to_good", ctypes.c_double),
        ("loss_good", ctypes.c_double),
        ("loss_bad", ctypes.c_double),
        ("n_jitter", ctypes.c_int),
        ("jitter", DOUBLE_P),
    ]


def _compiler() -> list[str] | None:
    words = shlex.split(os.environ.get("CC", "")) or ["cc"]
    return words if shutil.which(words[0]) else None


def _run(command: list[str]) -> None:
    done = subprocess.run(command, capture_output=True, text=True)
    assert done.returncode == 0 and not done.stderr.strip(), done.stderr


@pytest.fixture(scope="module", params=["int128", "portable"])
def lib(request, tmp_path_factory):
    words = _compiler()
    if words is None:
        print("no C compiler ($CC or cc): the C schedule is not tested")
        pytest.skip("no C compiler ($CC or cc)")
    tmp = tmp_path_factory.mktemp(f"schedule_c_{request.param}")
    defines = ["-DDSS_NO_INT128"] if request.param == "portable" else []
    # The text alone, as it will sit in an FMU's source: no warning.
    _run([*words, *FLAGS, "-pedantic", *defines, "-c", str(SOURCE), "-o", str(tmp / "schedule.o")])
    wrapper = tmp / "wrapper.c"
    wrapper.write_text(WRAPPER)
    library = tmp / "schedule_test.so"
    _run([*words, *FLAGS, *defines, "-shared", f"-I{SOURCE.parent}", "-o", str(library), str(wrapper), "-lm"])
    c = ctypes.CDLL(str(library))
    c.dss_draw.argtypes = [ctypes.POINTER(Spec), ctypes.c_long, INT_P]
    c.dss_draw.restype = ctypes.c_int
    c.dss_ring_depth.argtypes = [INT_P, ctypes.c_long, ctypes.c_int]
    c.dss_ring_depth.restype = ctypes.c_long
    c.dsst_raw.argtypes = [U64_P, U64_P, ctypes.c_long, U64_P]
    c.dsst_uniforms.argtypes = [ctypes.c_uint64, ctypes.c_int, ctypes.c_int, ctypes.c_int, ctypes.c_long,
                                DOUBLE_P]
    c.dsst_jitter.argtypes = [DOUBLE_P, ctypes.c_int, DOUBLE_P, ctypes.c_long, INT_P]
    return c


def _p(array: np.ndarray, kind):
    return array.ctypes.data_as(kind)


def c_uniforms(lib, *, seed, sender, receiver, stream, size) -> np.ndarray:
    out = np.empty(size, dtype=np.float64)
    lib.dsst_uniforms(seed, sender, receiver, stream, size, _p(out, DOUBLE_P))
    return out


def c_raw(lib, *, key, counter, size) -> np.ndarray:
    key, counter = np.array(key, dtype=np.uint64), np.array(counter, dtype=np.uint64)
    out = np.empty(size, dtype=np.uint64)
    lib.dsst_raw(_p(key, U64_P), _p(counter, U64_P), size, _p(out, U64_P))
    return out


def c_draw(lib, scenario, n_periods: int) -> np.ndarray:
    """held (n_periods, n_links) from dss_draw, the spec filled from the
    scenario as a driver does: links in Network.links order, the loss of
    each link from loss_matrix, the jitter probabilities."""
    network = Network.from_scenario(scenario)
    comm = scenario.communication
    links = network.links
    arrays = {
        "sender": np.array([link.sender for link in links], dtype=np.intc),
        "receiver": np.array([link.receiver for link in links], dtype=np.intc),
        "steps": np.array([link.steps for link in links], dtype=np.intc),
        "scheduled": np.array([link.scheduled for link in links], dtype=np.intc),
    }
    matrix = loss_matrix(comm, scenario.n_robots)
    loss = np.array([matrix[link.sender, link.receiver] for link in links], dtype=np.float64)
    jitter = np.ascontiguousarray(jitter_probabilities(comm), dtype=np.float64)
    chain = comm.gilbert_elliott
    spec = Spec(seed=comm.seed, n_links=len(links), loss=_p(loss, DOUBLE_P),
                gilbert_elliott=int(comm.loss_model == "gilbert_elliott"),
                n_jitter=len(jitter), jitter=_p(jitter, DOUBLE_P),
                **{key: _p(value, INT_P) for key, value in arrays.items()})
    if chain is not None:
        spec.good_to_bad, spec.bad_to_good = chain.good_to_bad, chain.bad_to_good
        spec.loss_good, spec.loss_bad = chain.loss_good, chain.loss_bad
    held = np.full((n_periods, len(links)), -7, dtype=np.intc)
    assert lib.dss_draw(ctypes.byref(spec), n_periods, _p(held, INT_P)) == 0
    return held


def c_ring_depth(lib, held: np.ndarray) -> int:
    held = np.ascontiguousarray(held, dtype=np.intc)
    return lib.dss_ring_depth(_p(held, INT_P), held.shape[0], held.shape[1])


# --- Philox ----------------------------------------------------------------

SEEDS = [0, 1, 4, 2**40 + 7, 2**63 - 1]
LINKS = [(0, 1), (1, 0), (4, 3), (9, 2), (2**31 - 1, 2**31 - 1)]
SIZES = [1, 3, 4, 5, 8, 9, 1001]      # across the 4-output blocks


@pytest.mark.parametrize("seed", SEEDS)
def test_uniforms_match_numpy_philox(lib, seed):
    compared = 0
    for sender, receiver in LINKS:
        for stream in (0, 1, 2, 3):
            for size in SIZES:
                expected = uniforms(seed=seed, sender=sender, receiver=receiver, stream=stream, size=size)
                got = c_uniforms(lib, seed=seed, sender=sender, receiver=receiver, stream=stream, size=size)
                np.testing.assert_array_equal(got, expected)
                compared += size
    assert compared > 20_000


def test_raw_words_match_numpy_with_the_counter_carry(lib):
    # Counters next to 2^64 in words 0, 1 and 2: NumPy adds 1 to word 0 and
    # carries before each block of 4 outputs.
    max64 = 2**64 - 1
    for counter in ([0, 0, 0, 0], [max64 - 2, 0, 0, 5], [max64 - 1, max64, 7, 1],
                    [max64 - 1, max64, max64, 3], [max64, max64, max64, max64]):
        key = [2**40 + 7, (3 << 32) + 1]
        bits = np.random.Philox(key=key)
        bits.state = {"bit_generator": "Philox",
                      "state": {"counter": np.array(counter, dtype=np.uint64),
                                "key": np.array(key, dtype=np.uint64)},
                      "buffer": np.zeros(4, dtype=np.uint64), "buffer_pos": 4,
                      "has_uint32": 0, "uinteger": 0}
        np.testing.assert_array_equal(c_raw(lib, key=key, counter=counter, size=41), bits.random_raw(41))


def test_jitter_search_is_numpy_searchsorted_right(lib):
    # Zero probabilities (equal cumulative values), u on and next to every
    # cumulative value, the last clipped to J.
    for probs in ([0.5, 0.0, 0.25, 0.0, 0.25], [1 / 6] * 6, [0.0, 1.0], [0.1, 0.2, 0.3, 0.4],
                  [0.3, 0.7 - 1e-12], [1.0]):
        cumulative = np.cumsum(np.array(probs, dtype=np.float64))
        u = np.concatenate([cumulative, np.nextafter(cumulative, 0), np.nextafter(cumulative, 2),
                            [0.0, 1 - 2**-53], np.random.default_rng(3).random(500)])
        u = u[(u >= 0) & (u < 1)]
        expected = np.minimum(np.searchsorted(cumulative, u, side="right"), len(cumulative) - 1)
        got = np.empty(len(u), dtype=np.intc)
        lib.dsst_jitter(_p(cumulative, DOUBLE_P), len(cumulative), _p(u, DOUBLE_P), len(u), _p(got, INT_P))
        np.testing.assert_array_equal(got, expected)


# --- held against make_schedule ---------------------------------------------

DIRECTED = [[0.0, 0.8, 0.5], [0.0, 0.0, 0.2], [0.0, 0.0, 0.0]]     # robot 3 leads: 3 -> 2 -> 1, 3 -> 1
SCENARIOS = {
    "paper loss 0.3 jitter 5": (PAPER, {"communication.loss": 0.3, "communication.jitter": 5,
                                        "communication.seed": 4}),
    "paper seed 0": (PAPER, {"communication.loss": 0.3, "communication.jitter": 2}),
    "large seed": (PAPER, {"communication.loss": 0.25, "communication.jitter": 3,
                           "communication.seed": 2**40 + 7}),
    "largest seed": (PAPER, {"communication.loss": 0.25, "communication.seed": 2**63 - 1}),
    "per-link loss": (PAPER, {"communication.loss": [[0, 0.2, 0], [0.5, 0, 0], [0, 0.9, 0]],
                              "communication.seed": 11}),
    "per-link loss and jitter": (PAPER, {"communication.loss": [[0, 0.2, 0.05], [0.5, 0, 0.3], [0.6, 0.9, 0]],
                                         "communication.jitter": [0.5, 0.0, 0.5], "communication.seed": 3}),
    "gilbert_elliott": (PAPER, {"communication.loss_model": "gilbert_elliott", "communication.seed": 9,
                                "communication.gilbert_elliott": {"good_to_bad": 0.05, "bad_to_good": 0.25,
                                                                  "loss_good": 0.02, "loss_bad": 0.9}}),
    "gilbert_elliott defaults, jitter": (PAPER, {"communication.loss_model": "gilbert_elliott",
                                                 "communication.gilbert_elliott": {"good_to_bad": 0.1,
                                                                                   "bad_to_good": 0.3},
                                                 "communication.jitter": 4, "communication.delay": 0.0}),
    "jitter list": (PAPER, {"communication.jitter": [0.1, 0.2, 0.3, 0.4], "communication.loss": 0.1,
                            "communication.seed": 5}),
    "jitter only, no delay": (PAPER, {"communication.jitter": [0.7, 0.0, 0.1, 0.2],
                                      "communication.delay": 0.0, "communication.seed": 6}),
    "ring5 per-link delays": (RING5, {"communication.loss": 0.2, "communication.jitter": 3,
                                      "communication.seed": 12}),
    "directed": (PAPER, {"network.weights": DIRECTED, "communication.loss": 0.4, "communication.jitter": 2,
                         "communication.link_delays": [[0, 0, 0], [0.3, 0, 0], [0.1, 0.05, 0]],
                         "communication.seed": 2**40 + 7}),
}


def _scenario(name):
    path, overrides = SCENARIOS[name]
    return load_scenario(path, overrides={"simulation.duration": 5.0, **overrides})


def _expected(scenario, n_periods):
    schedule = make_schedule(scenario, Network.from_scenario(scenario), n_periods=n_periods)
    assert schedule is not None                     # some link is scheduled
    return schedule.held


@pytest.mark.parametrize("name", list(SCENARIOS))
@pytest.mark.parametrize("n_periods", [1, 2, 501])
def test_held_matches_make_schedule(lib, name, n_periods):
    scenario = _scenario(name)
    expected = _expected(scenario, n_periods)
    held = c_draw(lib, scenario, n_periods)
    np.testing.assert_array_equal(held, expected)
    assert c_ring_depth(lib, held) == ring_depth(expected)


@pytest.mark.parametrize("name", ["paper loss 0.3 jitter 5", "gilbert_elliott", "ring5 per-link delays",
                                  "directed", "per-link loss"])
def test_held_matches_make_schedule_over_10000_periods(lib, name):
    scenario = _scenario(name)
    expected = _expected(scenario, 10_000)
    held = c_draw(lib, scenario, 10_000)
    np.testing.assert_array_equal(held, expected)
    assert c_ring_depth(lib, held) == ring_depth(expected)


def test_the_scenarios_cover_what_they_claim():
    # The cases above exercise what their names say: fixed links next to
    # drawn ones, unequal and directed delays, losses and late messages.
    per_link = Network.from_scenario(_scenario("per-link loss"))
    assert [link.scheduled for link in per_link.links].count(False) == 3
    ring = Network.from_scenario(_scenario("ring5 per-link delays"))
    assert len({link.steps for link in ring.links}) > 5
    directed = Network.from_scenario(_scenario("directed"))
    assert [(link.sender, link.receiver, link.steps) for link in directed.links] == [(1, 0, 30), (2, 0, 10),
                                                                                     (2, 1, 5)]
    held = _expected(_scenario("paper loss 0.3 jitter 5"), 501)
    ages = np.arange(501)[:, None] - held
    assert ages.max() > 55 and (np.diff(held, axis=0) == 0).any()


def test_a_longer_draw_starts_with_a_shorter_one(lib):
    for name in ("paper loss 0.3 jitter 5", "gilbert_elliott", "directed"):
        scenario = _scenario(name)
        long = c_draw(lib, scenario, 3000)
        for n in (1, 7, 500, 2999):
            np.testing.assert_array_equal(c_draw(lib, scenario, n), long[:n])


def test_ring_depth_by_hand_and_empty(lib):
    # tests/test_schedule.py's hand case: message 0 still held at period 3.
    held = np.array([[-1, 0, 0, 0, 3, 3, 4, 6, 7, 8, 9]], dtype=np.intc).T
    assert c_ring_depth(lib, held) == ring_depth(held) == 4
    assert c_ring_depth(lib, np.full((5, 2), -1, dtype=np.intc)) == ring_depth(np.full((5, 2), -1)) == 6
    assert c_ring_depth(lib, np.zeros((0, 3), dtype=np.intc)) == ring_depth(np.zeros((0, 3))) == 1


def test_draw_refuses_arguments_out_of_range(lib):
    sender, receiver, steps, scheduled = (np.array([v], dtype=np.intc) for v in (1, 0, 2, 1))
    loss = np.array([0.5])
    spec = Spec(seed=1, n_links=1, sender=_p(sender, INT_P), receiver=_p(receiver, INT_P),
                steps=_p(steps, INT_P), scheduled=_p(scheduled, INT_P), loss=_p(loss, DOUBLE_P))
    held = np.full((4, 1), -7, dtype=np.intc)
    assert lib.dss_draw(ctypes.byref(spec), -1, _p(held, INT_P)) == -2
    assert lib.dss_draw(ctypes.byref(spec), 0, _p(held, INT_P)) == 0 and (held == -7).all()
    spec.loss = None                                 # a Bernoulli link needs its loss
    assert lib.dss_draw(ctypes.byref(spec), 4, _p(held, INT_P)) == -2
    spec.loss, steps[0] = _p(loss, DOUBLE_P), -1
    assert lib.dss_draw(ctypes.byref(spec), 4, _p(held, INT_P)) == -2
    steps[0] = 2
    assert lib.dss_draw(ctypes.byref(spec), 4, _p(held, INT_P)) == 0
    np.testing.assert_array_equal(held[:, 0], [-1, -1, *held[2:, 0]])
    assert set(held[2:, 0].tolist()) <= {-1, 0, 1}
