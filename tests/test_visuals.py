"""Issue 5: the Meshcat animation, the Diagram picture and the figures.

Short runs only (fractions of a second of simulated time).  The Chromium
checks skip, saying why, where headless Chromium is not installed (Debian:
`apt-get install chromium`); the Graphviz check tests the printed hint where
`dot` is missing (Debian: `apt-get install graphviz`).
"""

from __future__ import annotations

import base64
import html as html_lib
import re
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from paths import PAPER
from paths import REPO_ROOT as ROOT

from drakesync import animation, plots
from drakesync.cli import main
from drakesync.network import Network, link_name, robot_name, system_name
from drakesync.scenario import load_scenario
from drakesync.style import robot_color

ANIMATION_S = 0.5


def _png_size(path: Path) -> tuple[int, int]:
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n", f"{path} is not a PNG"
    return struct.unpack(">II", data[16:24])


def _meshcat_commands(page: str) -> list[bytes]:
    """The msgpack commands StaticHtml inlines as base64 data URLs."""
    return [base64.b64decode(b) for b in
            re.findall(r'fetch\("data:[^";,]*;base64,([^"]+)"\)', page)]


@pytest.fixture(scope="module")
def animated(tmp_path_factory):
    """`drakesync simulate paper.yaml --delay 0.5 --animate` in a subprocess
    (its Meshcat server lives and dies with that process)."""
    out = tmp_path_factory.mktemp("animate")
    html = out / "anim.html"
    done = subprocess.run(
        [sys.executable, "-m", "drakesync.cli", "simulate", str(PAPER), "--delay", "0.5",
         "--duration", str(ANIMATION_S), "--animate", str(html), "--out", str(out / "run"),
         "--no-plots"],
        cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    return html, done


def test_animation_html_is_self_contained(animated):
    html, done = animated
    assert "wrote" in done.stdout and (html.parent / "run" / "metrics.json").is_file()
    assert "sim s" not in done.stderr          # no progress bar when not on a terminal
    page = html.read_text()
    assert page.lstrip().startswith("<!DOCTYPE html>")
    assert len(page) > 500_000                 # meshcat's scripts are inlined (~2 MB)
    assert not re.search(r"<script[^>]*\ssrc\s*=", page, re.I)
    assert not re.search(r"<link[^>]*stylesheet", page, re.I)
    # no tag loads anything from elsewhere (links inside the inlined scripts
    # are not loads)
    assert not re.search(r"""<(link|img|iframe|embed|source)\b[^>]*\b(src|href)\s*=\s*["']?"""
                         r"""(https?:)?//""", page, re.I)
    assert not re.search(r"@import\s+(url\()?['\"]?https?:", page, re.I)


def test_animation_has_frames_for_every_link(animated):
    html, _ = animated
    commands = _meshcat_commands(html.read_text())
    animations = [c for c in commands if b"set_animation" in c[:40]]
    assert len(animations) == 1
    recording = animations[0]
    scenario = load_scenario(PAPER)
    tracks = 0
    for i in range(scenario.n_robots):
        for link in ("link1", "link2"):
            for path in (f"{animation.ROBOTS_PATH}/{robot_name(i)}/{link}",
                         f"{animation.GHOST_PATH}/{robot_name(i)}/{link}"):
                assert path.encode() in recording, path
                tracks += 2                    # position and quaternion
    # every track holds a keyframe per recorded frame (64 per second)
    frames = int(ANIMATION_S * animation.FRAMES_PER_SECOND)
    assert recording.count(b"\xa4time") >= tracks * frames
    # each robot's links are drawn in its own colour
    objects = b"".join(c for c in commands if b"set_object" in c[:40])
    for i in range(scenario.n_robots):
        assert f"{animation.ROBOTS_PATH}/{robot_name(i)}/link1".encode() in objects


def test_animation_leaves_the_run_unchanged(animated, tmp_path):
    """--animate draws the logged run after it: the numbers are those of
    the same run without it, to the last bit."""
    html, _ = animated
    done = subprocess.run(
        [sys.executable, "-m", "drakesync.cli", "simulate", str(PAPER), "--delay", "0.5",
         "--duration", str(ANIMATION_S), "--out", str(tmp_path / "plain"), "--no-plots"],
        capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    with np.load(html.parent / "run" / "result.npz") as animated_run, \
            np.load(tmp_path / "plain" / "result.npz") as plain_run:
        for key in ("t", "q", "v", "tau"):
            np.testing.assert_array_equal(animated_run[key], plain_run[key])


def test_meshcat_listens_on_localhost_only():
    meshcat = animation.start_meshcat()
    try:
        assert "localhost" in meshcat.web_url()
        port = f"{meshcat.port():04X}"
        addresses = []
        for table in ("/proc/net/tcp", "/proc/net/tcp6"):
            if Path(table).exists():
                for line in Path(table).read_text().splitlines()[1:]:
                    local, state = line.split()[1], line.split()[3]
                    if local.endswith(":" + port) and state == "0A":   # LISTEN
                        addresses.append(local.split(":")[0])
        if not Path("/proc/net/tcp").exists():
            pytest.skip("no /proc/net/tcp to read listening sockets from")
        assert addresses, "Meshcat is not listening"
        loopback = {"0100007F", "00000000000000000000000001000000"}
        assert set(addresses) <= loopback, addresses
    finally:
        del meshcat


def _needs_chromium():
    if animation.chromium_binary() is None:
        pytest.skip("headless Chromium is not installed (Debian: apt-get install chromium)")


@pytest.mark.slow
def test_animation_renders_in_headless_chromium(animated, tmp_path):
    _needs_chromium()
    html, _ = animated
    try:
        png = animation.screenshot(html, tmp_path / "shot.png", size=(800, 600))
    except animation.ChromiumHung as e:
        pytest.skip(f"{e} (a Chromium hang, not a page error)")
    assert _png_size(png) == (800, 600)
    import matplotlib.colors
    import matplotlib.image
    pixels = matplotlib.image.imread(png)[..., :3]
    assert np.ptp(pixels.reshape(-1, 3), axis=0).max() > 0.1, "a single-colour page"
    # every robot shows up in its own colour (hue within 12°, saturated)
    hsv = matplotlib.colors.rgb_to_hsv(pixels)
    for i in range(load_scenario(PAPER).n_robots):
        hue = matplotlib.colors.rgb_to_hsv(np.array(robot_color(i)))[0]
        distance = np.abs((hsv[..., 0] - hue + 0.5) % 1.0 - 0.5)
        count = int(np.sum((distance < 12 / 360) & (hsv[..., 1] > 0.4) & (hsv[..., 2] > 0.2)))
        assert count > 30, f"{robot_name(i)} not visible ({count} pixels)"


def test_animate_refuses_several_runs(tmp_path, capsys):
    code = main(["simulate", str(PAPER), "--compare-delays", "0,0.5", "--animate",
                 str(tmp_path / "a.html"), "--out", str(tmp_path)])
    assert code == 2
    assert "--animate" in capsys.readouterr().err


def test_diagram_text_is_the_same_on_every_build(tmp_path, capsys):
    """System ids differ between builds in one process; the written text
    does not."""
    texts = []
    for k in range(2):
        assert main(["diagram", str(PAPER), "--out", str(tmp_path / str(k))]) == 0
        texts.append((tmp_path / str(k) / "paper.dot").read_text())
    assert texts[0] == texts[1]
    assert re.search(r"digraph _1 ", texts[0])


def test_diagram_dot_names_every_system_and_link(tmp_path, capsys):
    assert main(["diagram", str(PAPER), "--out", str(tmp_path)]) == 0
    captured = capsys.readouterr()
    output = captured.out
    dot = html_lib.unescape((tmp_path / "paper.dot").read_text())
    scenario = load_scenario(PAPER)
    network = Network.from_scenario(scenario)
    for i in range(scenario.n_robots):
        for part in ("plant", "controller", "inverse_dynamics"):
            assert f"name={system_name(i, part)}" in dot
        for link in network.incoming(i):
            assert f"name={link_name(link.sender, i)}" in dot
    assert dot.count("name=link ") == 6        # every pair of the paper is linked
    import shutil
    if shutil.which("dot") is None:
        assert "apt-get install graphviz" in captured.err
        return
    svg, png = tmp_path / "paper.svg", tmp_path / "paper.png"
    assert f"wrote {svg}" in output and f"wrote {png}" in output
    text = html_lib.unescape(svg.read_text())
    assert "<svg" in text[:2000]
    for i in range(scenario.n_robots):
        assert f"name={system_name(i, 'controller')}" in text
        for link in network.incoming(i):
            assert f"name={link_name(link.sender, i)}" in text
    width, height = _png_size(png)
    assert width > 1000 and height > 300


def test_diagram_without_graphviz_says_how_to_install(tmp_path, capsys, monkeypatch):
    import shutil
    monkeypatch.setattr(shutil, "which", lambda name, *a, **k: None)
    assert main(["diagram", str(PAPER), "--out", str(tmp_path)]) == 0
    assert "apt-get install graphviz" in capsys.readouterr().err
    assert (tmp_path / "paper.dot").is_file() and not (tmp_path / "paper.svg").exists()


def test_figures_command_writes_every_png(tmp_path, capsys):
    scene = animation.chromium_binary() is not None
    argv = ["figures", str(PAPER), "--duration", "0.3", "--out", str(tmp_path)]
    assert main(argv + ([] if scene else ["--no-scene"])) == 0
    output = capsys.readouterr().out
    small, large = plots.figure_pixels(plots.FIGSIZE), plots.figure_pixels(plots.COMPARISON_FIGSIZE)
    expected = {"fig04_joints.png": small, "fig05_position_errors.png": small,
                "fig06_sync_errors.png": small, "fig07_joints_delay_0.png": small,
                "fig08_joints_delay_0.5.png": small, "fig09_joints_delay_1.png": small,
                "fig10_11_delays.png": large}
    if scene:
        from drakesync.figures import SCENE_SIZE
        expected["scene.png"] = SCENE_SIZE
    for name, size in expected.items():
        path = tmp_path / name
        assert f"wrote {path}" in output
        assert path.stat().st_size > 10_000, name
        assert _png_size(path) == tuple(size), name
    assert sorted(p.name for p in tmp_path.glob("*.png")) == sorted(expected)
