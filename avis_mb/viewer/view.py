"""The model, live simulations and recorded runs in a browser, through meshcat.

:class:`ViewerServer` runs :mod:`avis_mb.viewer.server` (meshcat's server bound
to 127.0.0.1 unless a host is given) as a child process; :class:`AvisViewer`
draws the URDF's four bodies from Pinocchio's visual model (boxes in their URDF
colours), the inertial frame and the base frame as axes triads, and a label
with the displacement magnification.  Motions are nm to um, so the floor, base
and compliant-mode coordinates are drawn ``magnification`` times larger than
they are (the stage's mm stroke separately, 1x by default).

- :meth:`AvisViewer.show` draws one state;
- :meth:`AvisViewer.replay` sends a run log as a meshcat animation: the viewer's
  "Animations" panel has play/pause, the speed (timeScale) and a time slider that
  shows the current time;
- :class:`LiveView` is a loop hook that publishes the simulated plant's state at a
  display rate (30 Hz by default).
"""

from __future__ import annotations

import io as _io
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from avis_mb.model.coordinates import BASE, FLOOR
from avis_mb.model.errors import AvisError
from avis_mb.model.multibody import AvisModel
from avis_mb.io.runlog import LogError, log_fs_hz, read_log

__all__ = ["ViewerError", "ViewerServer", "AvisViewer", "LiveView", "default_magnification"]

Array = NDArray[np.float64]
CAMERA = (1.6, 0.9, 0.9)  # default camera position, in meshcat's y-up camera frame [m]


class ViewerError(AvisError, RuntimeError):
    """The viewer cannot start or cannot show what it was given; the message names the file, port or dataset."""


class ViewerServer:
    """meshcat's server as a child process, bound to ``host`` (127.0.0.1 by default).

    Parameters
    ----------
    host : str
        Address of the HTTP/websocket port; anything but loopback exposes the viewer to the network.
    port : int, optional
        HTTP/websocket port (default: a free one).
    """

    def __init__(self, host: str = "127.0.0.1", port: int | None = None) -> None:
        from avis_mb.viewer.server import free_port

        self.host = host
        self.port = free_port(host) if port is None else int(port)
        self.zmq_url = self.web_url = ""
        self._proc: subprocess.Popen | None = None

    def start(self, timeout_s: float = 20.0) -> "ViewerServer":
        """Start ``python -m avis_mb.viewer.server`` and wait for its URLs.

        Sets :attr:`zmq_url` and :attr:`web_url` from the lines the server prints.

        Parameters
        ----------
        timeout_s : float, optional
            Longest wait for the ``web_url=`` line [s]; the server is stopped if it passes.

        Returns
        -------
        ViewerServer
            This server (so that ``ViewerServer().start()`` can be assigned).

        Raises
        ------
        ViewerError
            If the server exits before printing its URL (the message carries its last stderr line)
            or gives none within ``timeout_s``.
        """
        self._proc = subprocess.Popen([sys.executable, "-u", "-m", "avis_mb.viewer.server", "--host", self.host,
                                       "--port", str(self.port)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                      text=True)
        t0 = time.monotonic()
        lines: list[str] = []
        while not self.web_url:
            line = self._proc.stdout.readline().strip()
            if not line and self._proc.poll() is not None:
                err = self._proc.stderr.read().strip().splitlines()
                raise ViewerError(f"viewer server on {self.host}:{self.port} did not start: "
                                  f"{err[-1] if err else 'exit code ' + str(self._proc.returncode)}")
            lines.append(line)
            if line.startswith("zmq_url="):
                self.zmq_url = line.split("=", 1)[1]
            elif line.startswith("web_url="):
                self.web_url = line.split("=", 1)[1]
            if time.monotonic() - t0 > timeout_s:
                self.stop()
                raise ViewerError(f"viewer server on {self.host}:{self.port} gave no URL in {timeout_s:g} s")
        return self

    def stop(self) -> None:
        """Terminate the server and wait for it."""
        if self._proc is not None and self._proc.poll() is None:
            self._proc.terminate()
            try:
                self._proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self._proc.kill()
                self._proc.wait()
        if self._proc is not None:
            for stream in (self._proc.stdout, self._proc.stderr):
                if stream is not None:
                    stream.close()

    def __enter__(self) -> "ViewerServer":
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


def _hex(rgba: Array) -> int:
    r, g, b = (np.clip(np.asarray(rgba[:3]), 0, 1) * 255).astype(int)
    return int(r) << 16 | int(g) << 8 | int(b)


def _label_png(text: str) -> bytes:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(10, 1.0), dpi=100)
    fig.patch.set_facecolor("white")
    fig.text(0.01, 0.5, text, fontsize=24, va="center", linespacing=1.3)
    buf = _io.BytesIO()
    fig.savefig(buf, format="png", facecolor="white")
    plt.close(fig)
    return buf.getvalue()


def default_magnification(q_i: Array, target_m: float = 0.05) -> float:
    """A power of ten that draws the largest base excursion of ``q_i`` (N, 6) about ``target_m`` large.

    The excursion is the largest deviation from the mean pose over the samples: of the
    translations [m], or of the angles [rad] times 0.3 m, whichever is larger (NaNs ignored).

    Parameters
    ----------
    q_i : array_like, shape (N, 6)
        Base poses [x_i, y_i, z_i, theta_ix, theta_iy, theta_iz] [m, rad].
    target_m : float, optional
        Drawn size of the largest excursion to aim at [m].

    Returns
    -------
    float
        Magnification 10^k [-], the largest power of ten not drawing it above ``target_m``;
        1.0 if there is no motion.
    """
    q = np.asarray(q_i, dtype=float)
    excursion = np.nanmax(np.abs(q[:, :3] - np.nanmean(q[:, :3], axis=0))) if q.size else 0.0
    excursion = max(excursion, np.nanmax(np.abs(q[:, 3:] - np.nanmean(q[:, 3:], axis=0))) * 0.3 if q.size else 0.0)
    if not excursion > 0:
        return 1.0
    return float(10.0 ** np.floor(np.log10(target_m / excursion)))


class AvisViewer:
    """The AVIS in a meshcat scene.

    Parameters
    ----------
    model : AvisModel
        The model whose URDF visuals (boxes) are drawn and whose kinematics places them.
    zmq_url : str
        The server's command socket (:attr:`ViewerServer.zmq_url`).
    magnification : float
        Drawn / true displacement of the floor, base and compliant-mode coordinates.
    stage_magnification : float
        The same for the stage's dx_m (mm stroke: 1 by default).
    draw_scene : bool, optional
        Create the objects, frames, camera and label and show the rest pose; False when
        another viewer already drew the scene and this one only moves it.
    """

    PREFIX = "avis"

    def __init__(self, model: AvisModel, zmq_url: str, magnification: float = 1.0,
                 stage_magnification: float = 1.0, draw_scene: bool = True) -> None:
        import meshcat
        import meshcat.geometry as g

        self.model = model
        self.zmq_url = zmq_url
        self.vis = meshcat.Visualizer(zmq_url=zmq_url)
        self._g = g
        self.gmodel = pin.buildGeomFromUrdfString(model.model, model.urdf_text, pin.GeometryType.VISUAL)
        self.gdata = self.gmodel.createData()
        self._pdata = model.model.createData()
        self._pin_index = model.pinocchio_index
        self._rest = np.zeros(14)
        self.magnification, self.stage_magnification = magnification, stage_magnification
        self._base_frame = model.model.getFrameId("base")
        if not draw_scene:  # another viewer drew the scene; this one only moves it
            return
        for obj in self.gmodel.geometryObjects:
            if not hasattr(obj.geometry, "halfSide"):
                raise ViewerError(f"{model.urdf_source}: visual '{obj.name}' is not a box")
            self.vis[f"{self.PREFIX}/{obj.name}"].set_object(
                g.Box(2 * np.asarray(obj.geometry.halfSide)), g.MeshLambertMaterial(color=_hex(obj.meshColor)))
        self.vis[f"{self.PREFIX}/inertial_frame"].set_object(g.triad(0.4))
        self.vis[f"{self.PREFIX}/base_frame"].set_object(g.triad(0.25))
        self.vis["/Cameras/default/rotated/<object>"].set_property("position", list(CAMERA))
        self.set_label()
        self.show(np.zeros(14))

    def set_label(self, extra: str = "") -> None:
        """The on-screen label: the magnifications (and ``extra``).

        Parameters
        ----------
        extra : str, optional
            A second line of text (e.g. the replayed file and its length).
        """
        g = self._g
        text = f"displacement magnification {self.magnification:g}x (stage {self.stage_magnification:g}x)"
        if extra:
            text += f"\n{extra}"
        tex = g.ImageTexture(image=g.PngImage(_label_png(text)))
        # a thin box whose +x face carries the text: its texture's u axis runs along the box's z, so the
        # box is long in z and turned a quarter about x to lie horizontal, then turned to face the camera
        self.vis[f"{self.PREFIX}/label"].set_object(g.Box([0.0005, 0.15, 1.5]), g.MeshBasicMaterial(map=tex))
        yaw = np.arctan2(-CAMERA[2], CAMERA[0])  # meshcat's camera frame: y up, z = -y of the scene
        rz = np.array([[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1]])
        rx = np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]])
        T = _translation([-0.25, 0.35, 0.55])
        T[:3, :3] = rz @ rx
        self.vis[f"{self.PREFIX}/label"].set_transform(T)

    def _drawn(self, q: Array) -> Array:
        """The drawn coordinates (thesis order) for a true state ``q`` (14): the rest pose plus the magnified motion."""
        q = np.asarray(q, dtype=float)
        d = self._rest + (q - self._rest) * self.magnification
        d[12] = q[12] * self.stage_magnification
        return d

    def transforms(self, q: Array) -> dict[str, Array]:
        """4x4 transforms of every drawn object for the state ``q`` (14, thesis order).

        The state is drawn magnified about the rest pose (``magnification``, and
        ``stage_magnification`` for dx_m).

        Parameters
        ----------
        q : ndarray, shape (14,)
            True coordinates in thesis order (3.5) [m, rad].

        Returns
        -------
        dict of str to ndarray, shape (4, 4)
            Homogeneous transform in the scene [m] per meshcat path: every visual box and the base frame.
        """
        qp = np.zeros(14)
        qp[self._pin_index] = self._drawn(q)
        pin.forwardKinematics(self.model.model, self._pdata, qp)
        pin.updateFramePlacements(self.model.model, self._pdata)
        pin.updateGeometryPlacements(self.model.model, self._pdata, self.gmodel, self.gdata)
        out = {f"{self.PREFIX}/{o.name}": self.gdata.oMg[i].homogeneous for i, o in enumerate(self.gmodel.geometryObjects)}
        out[f"{self.PREFIX}/base_frame"] = self._pdata.oMf[self._base_frame].homogeneous
        return out

    def show(self, q: Array) -> None:
        """Draw the state ``q`` (14 coordinates, thesis order).

        Parameters
        ----------
        q : ndarray, shape (14,)
            True coordinates in thesis order (3.5) [m, rad]; drawn magnified as in :meth:`transforms`.
        """
        for path, T in self.transforms(q).items():
            self.vis[path].set_transform(T)

    def replay(self, log_path: str | Path, fps: float = 30.0, magnification: float | None = None,
               play: bool = True, at_s: float | None = None) -> int:
        """Send a run log as an animation (base pose, stage; the floor and compliant mode at rest).

        The base's motion about its mean pose in the log is magnified (the static sag is drawn as
        it is); until the animation plays, the scene shows the state at ``at_s`` (default: the start).

        Parameters
        ----------
        log_path : path
            A run log of :mod:`avis_mb.io.runlog`.
        fps : float
            Frames per simulated second.
        magnification : float, optional
            Default: :func:`default_magnification` of the log's base motion (shown in the label).
        play : bool, optional
            Start playing the animation at once.
        at_s : float, optional
            Time of the state shown until the animation plays [s] (default: the first sample).

        Returns
        -------
        int
            Frames sent.

        Raises
        ------
        ViewerError
            If the file is missing or not a run log, or its coordinates do not fit this model.
        """
        import meshcat.animation as anim

        try:
            log = read_log(log_path)
        except LogError as exc:
            raise ViewerError(str(exc)) from None
        missing = [c for c in ("q_i_true", "x_m_true") if c not in log]
        if missing:
            raise ViewerError(f"{log_path}: the log leaves out {', '.join(missing)} (--log-channels); a replay "
                              "draws the base pose and the stage from them")
        q_i, x_m, t = log["q_i_true"], log["x_m_true"], log["t"]
        if q_i.ndim != 2 or q_i.shape[1] != len(BASE):
            raise ViewerError(f"{log_path}: 'q_i_true' has {q_i.shape[1] if q_i.ndim == 2 else 'no'} base coordinates; "
                              f"this model's base has {len(BASE)} (a log of a different model?)")
        good = np.isfinite(q_i).all(axis=1) & np.isfinite(x_m)
        if not good.any():
            raise ViewerError(f"{log_path}: no sample with a true base pose to show (a hardware log has none)")
        self.magnification = default_magnification(q_i[good]) if magnification is None else magnification
        fs = log_fs_hz(log)
        step = max(int(round(fs / fps)), 1)
        idx = np.nonzero(good)[0][::step]
        animation = anim.Animation(default_framerate=fps)
        self._rest = np.zeros(14)
        self._rest[BASE] = np.mean(q_i[good], axis=0)
        q = np.zeros(14)
        k0 = idx[0] if at_s is None else int(np.argmin(np.abs(t - at_s)))
        q[BASE], q[12] = q_i[k0], x_m[k0]
        self.show(q)  # until the animation plays
        for frame, k in enumerate(idx):
            q[BASE], q[12] = q_i[k], x_m[k]
            with animation.at_frame(self.vis, frame) as fr:
                for path, T in self.transforms(q).items():
                    fr[path].set_transform(T)
        self.set_label(f"replay {Path(log_path).name}, {t[idx[-1]]:.2f} s")
        self.vis.set_animation(animation, play=play)
        return len(idx)


def _translation(p: Array) -> Array:
    T = np.eye(4)
    T[:3, 3] = p
    return T


class LiveView:
    """Loop hook (``run_loop(..., on_sample=LiveView(viewer, io))``): show the plant's state live at ``display_hz``.

    Every ``fs / display_hz`` samples the loop copies the state (14 numbers) into shared memory;
    a separate publisher process draws the newest copy and sends it to meshcat, so neither the
    drawing nor meshcat's request/reply round trips run in (or lock) the loop's process.
    ``frames`` counts the frames the publisher sent (after :meth:`close`).
    ``scripts/bench_viewer.py`` measures the slow-down.  Use it as a context manager, or call
    :meth:`close`, to stop the publisher.

    Parameters
    ----------
    viewer : AvisViewer
        The viewer whose scene, URL and magnification the publisher uses.
    io : object
        The source of the state: ``fs_hz`` [Hz] and ``pose_into(out)``, which fills the 14
        coordinates in thesis order (:meth:`avis_mb.io.sim_io.SimulatedIO.pose_into`).
    display_hz : float
        Frames per second drawn [Hz].
    """

    def __init__(self, viewer: AvisViewer, io: Any, display_hz: float = 30.0) -> None:
        import multiprocessing as mp
        from multiprocessing import shared_memory

        self.viewer, self.io = viewer, io
        self.every = max(int(round(io.fs_hz / display_hz)), 1)
        self._shm = shared_memory.SharedMemory(create=True, size=8 * 18)
        self._buf = np.ndarray((18,), dtype=np.float64, buffer=self._shm.buf)
        self._buf[:] = 0.0  # [sequence, stop, frames sent, publisher ready, q (14)]
        ctx = mp.get_context("spawn")
        self._proc = ctx.Process(target=_publish, name="avis-live-view", daemon=True,
                                 args=(self._shm.name, viewer.model.params, viewer.zmq_url, viewer.magnification,
                                       viewer.stage_magnification, 1.0 / display_hz))
        self._proc.start()
        t0 = time.monotonic()
        while self._buf[3] == 0.0 and self._proc.is_alive() and time.monotonic() - t0 < 60:
            time.sleep(0.01)
        if self._buf[3] == 0.0:
            self.close()
            raise ViewerError("the live-view publisher did not start")
        self.frames = 0
        self._q = self._buf[4:18]

    def __call__(self, k: int, meas: Any) -> None:
        if k % self.every:  # run_loop calls only every ``every`` samples; other callers may not
            return
        self.io.pose_into(self._q)
        self._buf[0] += 1.0

    def close(self) -> None:
        """Let the publisher send the newest frame, stop it, release the shared memory."""
        if getattr(self, "_shm", None) is None:
            return
        self._buf[1] = 1.0
        self._proc.join(timeout=10)
        if self._proc.is_alive():
            self._proc.terminate()
            self._proc.join()
        self.frames = int(self._buf[2])
        self._q = self._buf = None  # views into the shared memory go before it closes
        self._shm.close()
        self._shm.unlink()
        self._shm = None

    def __enter__(self) -> "LiveView":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _publish(shm_name: str, params: Any, zmq_url: str, magnification: float, stage_magnification: float,
             period_s: float) -> None:  # pragma: no cover - runs in the publisher process
    from multiprocessing import shared_memory

    import os

    if hasattr(os, "sched_setaffinity") and (os.cpu_count() or 1) > 1:
        os.sched_setaffinity(0, {os.cpu_count() - 1})  # keep off the core the loop is likely on
    shm = shared_memory.SharedMemory(name=shm_name)
    buf = np.ndarray((18,), dtype=np.float64, buffer=shm.buf)
    viewer = AvisViewer(AvisModel(params), zmq_url, magnification, stage_magnification, draw_scene=False)
    buf[3] = 1.0
    seen = 0.0
    try:
        while True:
            stop = buf[1] != 0.0
            seq = buf[0]
            if seq != seen:
                seen = seq
                viewer.show(buf[4:18].copy())
                buf[2] += 1.0
            if stop:
                return
            time.sleep(period_s)
    finally:
        del buf
        shm.close()
