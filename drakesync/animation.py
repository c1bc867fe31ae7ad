"""3-D pictures of a run: a Meshcat recording saved as one HTML file, and
still frames rendered by headless Chromium.

`write_animation_html(result, html_path)` records a run's logged samples in
Meshcat after the run, so that drawing never changes the physics (64 frames
per simulated second: every arm in its colour, and a translucent "ghost" arm
at every robot's base that moves along the desired trajectory q_d(t)), and
writes `meshcat.StaticHtml()`: one self-contained page (scripts and scene
inlined, no network needed) with Meshcat's playback controls (Open Controls
-> Animations).  The Meshcat server listens on
localhost only and is released when the run is over.

`write_still_html(result, path, t)` poses the same scene at one instant of a
run (no simulation, no animation) and `screenshot(html, png)` renders a page
with headless Chromium (Debian package `chromium`) into a PNG.
"""

from __future__ import annotations

import gc
import logging
import shutil
import signal
import subprocess
import tempfile
from pathlib import Path

import numpy as np
from pydrake.geometry import Meshcat, MeshcatParams, Rgba, SceneGraph
from pydrake.math import RigidTransform
from pydrake.multibody.tree import BodyIndex
from pydrake.systems.framework import DiagramBuilder

from drakesync import arm
from drakesync.network import robot_name
from drakesync.results import Result, atomic_write_text
from drakesync.scenario import Scenario
from drakesync.style import robot_color
from drakesync.trajectory import desired

logger = logging.getLogger(__name__)

FRAMES_PER_SECOND = 64.0
GHOST_RGBA = Rgba(0.15, 0.15, 0.15, 0.25)
GHOST_PATH = "/drake/desired"           # the ghost arms (q_d)
ROBOTS_PATH = "/drake/robots"           # the arms (animation and still frames)


def start_meshcat() -> Meshcat:
    """A Meshcat server bound to localhost (a free port from 7000 on),
    without the realtime-rate plot."""
    return Meshcat(MeshcatParams(host="localhost", show_stats_plot=False))


class ArmKinematics:
    """Each robot's arm (its own plant, based where the Diagram puts it) for
    forward kinematics and the shapes of its visual geometry."""

    def __init__(self, scenario: Scenario):
        builder = DiagramBuilder()
        scene_graph = builder.AddSystem(SceneGraph())
        self.n_robots = scenario.n_robots
        self.plants = [arm.add_arm(builder, scenario=scenario, robot_index=i,
                                   scene_graph=scene_graph) for i in range(scenario.n_robots)]
        self.contexts = [plant.CreateDefaultContext() for plant in self.plants]
        inspector = scene_graph.model_inspector()
        # visuals[i]: (body, [(shape, X_BG), ...]) for every body with visuals
        self.visuals = []
        for plant in self.plants:
            bodies = []
            for index in range(plant.num_bodies()):
                body = plant.get_body(BodyIndex(index))
                geometries = plant.GetVisualGeometriesForBody(body)
                if geometries:
                    bodies.append((body, [(inspector.GetShape(g), inspector.GetPoseInFrame(g))
                                          for g in geometries]))
            self.visuals.append(bodies)
        self._keep = (builder, scene_graph)

    def body_paths(self, prefix: str, i: int) -> list[str]:
        return [f"{prefix}/{robot_name(i)}/{body.name()}" for body, _ in self.visuals[i]]

    def draw(self, meshcat: Meshcat, prefix: str, i: int, rgba: Rgba) -> None:
        """Robot i's visual geometry under `prefix/robotK/<body>/`."""
        for path, (_, shapes) in zip(self.body_paths(prefix, i), self.visuals[i]):
            for k, (shape, X_BG) in enumerate(shapes):
                meshcat.SetObject(f"{path}/visual{k}", shape, rgba)
                meshcat.SetTransform(f"{path}/visual{k}", X_BG)

    def poses(self, i: int, q: np.ndarray) -> list[RigidTransform]:
        """World poses of robot i's bodies with visuals at joints q."""
        plant, context = self.plants[i], self.contexts[i]
        plant.SetPositions(context, q)
        return [plant.EvalBodyPoseInWorld(context, body) for body, _ in self.visuals[i]]


def set_camera(meshcat: Meshcat, n_robots: int) -> None:
    """An oblique view of the row of arms (bases along +y, arms in x-z)."""
    middle = 0.5 * (n_robots - 1) * arm.BASE_SPACING_M
    meshcat.SetCameraPose(camera_in_world=np.array([2.6, middle - 2.6, 1.5]),
                          target_in_world=np.array([0.0, middle, 0.0]))


def _record_arm(animation, kinematics: ArmKinematics, prefix: str, i: int,
                q_frames: np.ndarray) -> None:
    """Robot i's body poses at joints q_frames (F, n), one per frame."""
    paths = kinematics.body_paths(prefix, i)
    for frame, q in enumerate(q_frames):
        for path, X_WB in zip(paths, kinematics.poses(i, q)):
            animation.SetTransform(frame, path, X_WB)


def write_animation_html(result: Result, html_path: str | Path) -> Path:
    """The logged run of `result` as one self-contained HTML animation:
    every arm in its colour at q_i(t), the ghost arms at q_d(t), at
    FRAMES_PER_SECOND (joints interpolated linearly between samples)."""
    html_path = Path(html_path)
    scenario = result.scenario
    kinematics = ArmKinematics(scenario)
    meshcat = start_meshcat()
    try:
        meshcat.StartRecording(frames_per_second=FRAMES_PER_SECOND,
                               set_visualizations_while_recording=False)
        animation = meshcat.get_mutable_recording()
        t_frames = np.arange(int(np.floor(float(result.t[-1]) * FRAMES_PER_SECOND)) + 1) / FRAMES_PER_SECOND
        q_d, _, _ = desired(scenario, t_frames)
        for i in range(scenario.n_robots):
            q_frames = np.stack([np.interp(t_frames, result.t, result.q[:, i, j])
                                 for j in range(scenario.n_joints)], axis=1)
            kinematics.draw(meshcat, ROBOTS_PATH, i, Rgba(*robot_color(i), 1.0))
            _record_arm(animation, kinematics, ROBOTS_PATH, i, q_frames)
            kinematics.draw(meshcat, GHOST_PATH, i, GHOST_RGBA)
            _record_arm(animation, kinematics, GHOST_PATH, i, q_d)
        meshcat.StopRecording()
        set_camera(meshcat, scenario.n_robots)
        meshcat.PublishRecording()
        atomic_write_text(html_path, meshcat.StaticHtml())
    finally:
        del meshcat
        gc.collect()
    return html_path


def write_still_html(result: Result, html_path: str | Path, t: float) -> Path:
    """The scene of `result` at time t (s): every arm in its colour at the
    logged q_i(t), the ghost arms at q_d(t); no animation."""
    html_path = Path(html_path)
    scenario = result.scenario
    k = int(np.argmin(np.abs(result.t - t)))
    kinematics = ArmKinematics(scenario)
    meshcat = start_meshcat()
    try:
        for i in range(scenario.n_robots):
            for prefix, rgba, q in ((ROBOTS_PATH, Rgba(*robot_color(i), 1.0), result.q[k, i]),
                                    (GHOST_PATH, GHOST_RGBA, result.q_d[k])):
                kinematics.draw(meshcat, prefix, i, rgba)
                for path, X_WB in zip(kinematics.body_paths(prefix, i), kinematics.poses(i, q)):
                    meshcat.SetTransform(path, X_WB)
        set_camera(meshcat, scenario.n_robots)
        atomic_write_text(html_path, meshcat.StaticHtml())
    finally:
        del meshcat
        gc.collect()
    return html_path


class ChromiumMissing(RuntimeError):
    """No headless Chromium to render with."""


class ChromiumHung(ChromiumMissing):
    """Headless Chromium started but did not finish rendering (it hangs now
    and then on a loaded machine); treated as no Chromium to render with."""


class ChromiumFailed(ChromiumMissing):
    """Headless Chromium ended without a screenshot (it crashes under a
    memory cap, e.g. exit -5); treated as no Chromium to render with."""


def _ending(returncode: int) -> str:
    """`exit 1`, or `killed by SIGTRAP (exit -5)` for a signal."""
    if returncode >= 0:
        return f"exit {returncode}"
    try:
        name = signal.Signals(-returncode).name
    except ValueError:
        name = f"signal {-returncode}"
    return f"killed by {name} (exit {returncode})"


def chromium_binary() -> str | None:
    for name in ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable"):
        path = shutil.which(name)
        if path:
            return path
    return None


def screenshot(html_path: str | Path, png_path: str | Path, *, size=(1280, 720),
               wait_ms: int = 4000, timeout_s: float = 120.0, attempts: int = 2) -> Path:
    """Renders a local page with headless Chromium (software WebGL) into a
    PNG of `size` pixels.  Raises ChromiumMissing when there is no browser,
    ChromiumHung when it does not finish, ChromiumFailed when it ends
    without a screenshot.
    Headless Chromium now and then hangs at start-up on a loaded machine:
    each of `attempts` tries gets timeout_s / attempts seconds."""
    binary = chromium_binary()
    if binary is None:
        raise ChromiumMissing("headless Chromium not found (Debian: apt-get install chromium)")
    given = Path(png_path)
    html_path, png_path = Path(html_path).resolve(), given.resolve()
    png_path.parent.mkdir(parents=True, exist_ok=True)
    for attempt in range(1, attempts + 1):
        try:
            done = _run_chromium(binary, html_path, png_path, size=size, wait_ms=wait_ms,
                                 timeout_s=timeout_s / attempts)
        except subprocess.TimeoutExpired:
            logger.warning("chromium did not finish in %.0f s (try %d of %d)",
                           timeout_s / attempts, attempt, attempts)
            continue
        if png_path.is_file() and png_path.stat().st_size > 0:
            return given
        last = ((done.stderr or "").strip().splitlines() or ["no message"])[-1]
        raise ChromiumFailed(f"headless Chromium wrote no screenshot ({_ending(done.returncode)}:"
                             f" {' '.join(last.split())[:200]})")
    raise ChromiumHung(f"headless Chromium did not render {html_path.name} in {attempts} tries"
                       f" of {timeout_s / attempts:.0f} s")


def _run_chromium(binary: str, html_path: Path, png_path: Path, *, size, wait_ms: int,
                  timeout_s: float) -> subprocess.CompletedProcess:
    with tempfile.TemporaryDirectory(prefix="drakesync-chromium-") as profile:
        command = [
            binary, "--headless", "--no-sandbox", "--disable-gpu", "--use-angle=swiftshader",
            "--enable-unsafe-swiftshader", "--disable-quic", "--no-first-run",
            "--disable-background-networking", "--disable-component-update", "--disable-sync",
            "--disable-dev-shm-usage", "--hide-scrollbars", f"--user-data-dir={profile}",
            f"--window-size={size[0]},{size[1]}", f"--virtual-time-budget={wait_ms}",
            f"--screenshot={png_path}", html_path.as_uri()]
        return subprocess.run(command, capture_output=True, text=True, timeout=timeout_s)
