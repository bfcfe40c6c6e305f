"""Frames of a recorded flight (`x8jax.visual.flight.FlightRecord`) as RGB images, and videos of them.

A frame is a numpy ``uint8`` array (height, width, 3) drawn by matplotlib's Agg canvas: on the
left an attitude indicator (the horizon moves, the aircraft symbol stays; the magenta symbol
sits where the aircraft would be at the target, so the two coincide when it is reached), the
bank angle, pitch and wind as numbers and the wind as an arrow seen from above, nose up; on the
right the roll and pitch traces against their target with the ±5 deg band, the aileron and
elevator positions, and the wind's north, east and down components. Everything reads host
arrays after the flight, so nothing here touches a compiled program.

`write_video` writes the frames as a GIF (Pillow, which matplotlib installs) or an MP4
(imageio with its ffmpeg binary: ``pip install "x8jax[video]"``).
"""

from __future__ import annotations

import os

import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Circle, FancyArrow, Polygon
from matplotlib.transforms import Affine2D

BAND_DEG = 5.0
PITCH_SPAN_DEG = 40.0  # the indicator's half height in pitch degrees
VIDEO_EXTRA = "video"
# The traces' half spans (deg; wind m/s); `FlightRenderer` widens one that a value exceeds.
DEFAULT_LIMITS = {"roll": 75.0, "pitch": 45.0, "surfaces": 30.0, "wind": 10.0}


def flown_steps(record) -> int:
    """Steps up to and including the one that left the bounds (all of them if none did)."""
    traj = record.trajectory
    exits = np.flatnonzero(np.asarray(traj.out_of_bounds))
    return int(exits[0]) + 1 if exits.size else int(np.asarray(traj.alive).shape[0])


class FlightRenderer:
    """One matplotlib figure, redrawn for each frame (built once: a frame costs one draw).

    ``duration_s`` spans the traces' time axis; ``dt`` is the step [s]; entry i of a record is
    drawn at time ``dt * (i + first_step)``: 1 for records made after each step (a flight), 0
    where the first entry is the reset's (the Gymnasium environment).
    """

    def __init__(self, duration_s: float, dt: float = 0.01, width_px: int = 720,
                 height_px: int = 368, title: str = "", limits: dict | None = None,
                 first_step: int = 1):
        self.dt, self.first_step = dt, first_step
        self.limits = {**DEFAULT_LIMITS, **(limits or {})}
        self.background = None  # the static pixels, redrawn when a limit widens
        dpi = 80
        self.figure = Figure(figsize=(width_px / dpi, height_px / dpi), dpi=dpi)
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        self.canvas = FigureCanvasAgg(self.figure)
        grid = self.figure.add_gridspec(4, 2, width_ratios=(1.0, 1.45), left=0.02, right=0.985,
                                        top=0.93 if title else 0.98, bottom=0.09, hspace=0.12,
                                        wspace=0.12)
        if title:
            self.figure.suptitle(title, fontsize=9)
        self._indicator(self.figure.add_subplot(grid[:, 0]))
        names = ("roll", "pitch", "surfaces", "wind")
        self.axes = {}
        for row, name in enumerate(names):
            ax = self.figure.add_subplot(grid[row, 1], sharex=self.axes.get("roll"))
            ax.set_xlim(0.0, duration_s)
            ax.grid(alpha=0.3)
            ax.tick_params(labelsize=7)
            if row < len(names) - 1:
                ax.tick_params(labelbottom=False)
            self.axes[name] = ax
        self.axes["wind"].set_xlabel("time [s]", fontsize=8)
        self.lines, self.bands = {}, {}
        for name in ("roll", "pitch"):
            ax = self.axes[name]
            self.bands[name] = ax.add_patch(Polygon(np.zeros((1, 2)), color="tab:green",
                                                    alpha=0.18, lw=0))
            self.lines[name + "_ref"], = ax.plot([], [], "--", color="tab:green", lw=1)
            self.lines[name], = ax.plot([], [], color="tab:blue", lw=1.2)
            ax.set_ylabel(f"{name} [deg]", fontsize=8)
        for name, label in (("aileron", "aileron"), ("elevator", "elevator")):
            self.lines[name], = self.axes["surfaces"].plot([], [], lw=1, label=label)
        self.axes["surfaces"].set_ylabel("surface [deg]", fontsize=8)
        for name in ("north", "east", "down"):
            self.lines["wind_" + name], = self.axes["wind"].plot([], [], lw=1, label=name)
        self.axes["wind"].set_ylabel("wind [m/s]", fontsize=8)
        for name in ("surfaces", "wind"):
            self.axes[name].legend(fontsize=6, loc="upper right", ncol=3)
        for name, ax in self.axes.items():
            ax.set_ylim(-self.limits[name], self.limits[name])
        # Blitting: the moving artists are drawn over a saved background of everything else.
        self.moving = [*self.bands.values(), *self.lines.values()]
        for artist in self.moving + [self.indicator]:
            artist.set_animated(True)

    def _indicator(self, ax) -> None:
        """The attitude indicator's artists; `frame` moves them."""
        ax.set_xlim(-1.05, 1.05)
        ax.set_ylim(-1.5, 1.12)
        ax.set_aspect("equal")
        ax.axis("off")
        self.indicator = ax
        dial = Circle((0, 0), 1.0, transform=ax.transData)
        self.horizon = [ax.add_patch(Polygon([(-3, 0), (3, 0), (3, 3), (-3, 3)], color="#5b9bd5")),
                        ax.add_patch(Polygon([(-3, 0), (3, 0), (3, -3), (-3, -3)],
                                             color="#a0703c"))]
        self.horizon += ax.plot([-3, 3], [0, 0], color="white", lw=1.5)
        for pitch in (-30, -20, -10, 10, 20, 30):
            y = pitch / PITCH_SPAN_DEG
            half = 0.25 if pitch % 20 == 0 else 0.15
            self.horizon += ax.plot([-half, half], [y, y], color="white", lw=0.8)
            self.horizon.append(ax.text(half + 0.04, y, f"{pitch}", color="white", fontsize=6,
                                        va="center"))
        for artist in self.horizon:
            artist.set_clip_path(dial)
        wing = dict(lw=3, solid_capstyle="round")
        self.target_symbol = ax.plot([-0.62, -0.2, np.nan, 0.2, 0.62], [0, 0, np.nan, 0, 0],
                                     color="magenta", ls="--", lw=2)
        self.target_symbol[0].set_clip_path(dial)
        ax.plot([-0.55, -0.18, -0.1], [0, 0, -0.08], color="orange", **wing)
        ax.plot([0.55, 0.18, 0.1], [0, 0, -0.08], color="orange", **wing)
        ax.plot([0], [0], "o", color="orange", ms=4)
        ax.add_patch(Circle((0, 0), 1.0, fill=False, lw=2, color="black"))
        for bank in (-60, -45, -30, -20, -10, 0, 10, 20, 30, 45, 60):
            a = np.deg2rad(90 + bank)
            r0 = 0.9 if bank % 30 else 0.85
            ax.plot([r0 * np.cos(a), np.cos(a)], [r0 * np.sin(a), np.sin(a)], color="black",
                    lw=1)
        self.readout = ax.text(-1.04, -1.08, "", fontsize=7, family="monospace", va="top")
        self.clock = ax.text(-1.04, 1.1, "", fontsize=8, va="top")
        self.compass = ax.inset_axes((0.8, 0.0, 0.2, 0.2))
        self.compass.set_xlim(-1.2, 1.2)
        self.compass.set_ylim(-1.2, 1.2)
        self.compass.set_aspect("equal")
        self.compass.axis("off")
        self.compass.add_patch(Circle((0, 0), 1.1, fill=False, lw=0.8, color="gray"))
        self.compass.text(0, 1.15, "nose", fontsize=5, ha="center", va="bottom")
        self.wind_arrow = None

    def frame(self, record, index: int) -> np.ndarray:
        """The frame at step ``index`` of ``record`` (a FlightRecord of host arrays, (steps, ...)):
        the traces up to it, the indicator at it; uint8 (height, width, 3)."""
        traj = record.trajectory
        n = index + 1
        time_s = self.dt * (np.arange(n) + self.first_step)
        attitude = np.rad2deg(np.asarray(traj.attitude[:n], float))
        target = np.rad2deg(np.asarray(traj.target[:n], float))
        surfaces = np.rad2deg(np.asarray(traj.surfaces[:n], float))
        wind = np.asarray(record.wind_ned[:n], float)
        for i, name in enumerate(("roll", "pitch")):
            self.lines[name].set_data(time_s, attitude[:, i])
            self.lines[name + "_ref"].set_data(time_s, target[:, i])
            self.bands[name].set_xy(np.concatenate([
                np.column_stack([time_s, target[:, i] - BAND_DEG]),
                np.column_stack([time_s[::-1], target[::-1, i] + BAND_DEG])]))
        for i, name in enumerate(("aileron", "elevator")):
            self.lines[name].set_data(time_s, surfaces[:, i])
        for i, name in enumerate(("north", "east", "down")):
            self.lines["wind_" + name].set_data(time_s, wind[:, i])
        self._attitude(attitude[-1], target[-1], float(np.asarray(record.euler[index, 2])),
                       wind[-1], time_s[-1])
        latest = {"roll": attitude[-1, 0], "pitch": attitude[-1, 1],
                  "surfaces": np.abs(surfaces[-1]).max(), "wind": np.abs(wind[-1]).max()}
        for name, value in latest.items():
            if np.isfinite(value) and abs(value) > self.limits[name]:
                self.limits[name] = 1.25 * abs(float(value))
                self.axes[name].set_ylim(-self.limits[name], self.limits[name])
                self.background = None
        if self.background is None:
            self.canvas.draw()
            self.background = self.canvas.copy_from_bbox(self.figure.bbox)
        self.canvas.restore_region(self.background)
        for artist in self.moving + [self.indicator]:
            self.figure.draw_artist(artist)
        return np.asarray(self.canvas.buffer_rgba())[..., :3].copy()

    def _attitude(self, attitude_deg, target_deg, psi, wind_ned, time_s: float) -> None:
        """Move the horizon, the target symbol and the wind arrow to this step."""
        phi = np.deg2rad(attitude_deg[0])
        phi_ref = np.deg2rad(target_deg[0])
        data = self.indicator.transData
        horizon = Affine2D().translate(0, -attitude_deg[1] / PITCH_SPAN_DEG).rotate(phi)
        for artist in self.horizon:
            artist.set_transform(horizon + data)
        to_target = (Affine2D().rotate(-phi_ref)
                     .translate(0, (target_deg[1] - attitude_deg[1]) / PITCH_SPAN_DEG)
                     .rotate(phi))
        self.target_symbol[0].set_transform(to_target + data)
        north, east, down = wind_ned
        horizontal = np.hypot(north, east)
        # The wind's direction seen from above with the nose up: its heading minus the nose's.
        relative = np.arctan2(east, north) - psi
        if self.wind_arrow is not None:
            self.wind_arrow.remove()
        length = 0.0 if horizontal < 1e-6 else 0.9
        self.wind_arrow = self.compass.add_patch(FancyArrow(
            -0.5 * length * np.sin(relative), -0.5 * length * np.cos(relative),
            length * np.sin(relative), length * np.cos(relative), width=0.08,
            head_width=0.3 if length else 0.0, length_includes_head=True, color="tab:red"))
        self.readout.set_text(
            f"roll  {attitude_deg[0]:6.1f}  target {target_deg[0]:6.1f} deg\n"
            f"pitch {attitude_deg[1]:6.1f}  target {target_deg[1]:6.1f} deg\n"
            f"wind  {horizontal:5.1f} m/s horiz., {-down:+5.1f} up")
        self.clock.set_text(f"t = {time_s:5.2f} s")


def frames(record, dt: float = 0.01, fps: float = 25.0, title: str = ""):
    """The flight's frames at ``fps`` frames per second of flight time (every
    ``round(1 / (fps dt))``-th step, and always its last flown step), as a generator."""
    n = flown_steps(record)
    every = max(1, int(round(1.0 / (fps * dt))))
    traj = record.trajectory
    spans = {"roll": np.rad2deg(traj.attitude[:n, 0]), "pitch": np.rad2deg(traj.attitude[:n, 1]),
             "surfaces": np.rad2deg(traj.surfaces[:n]), "wind": record.wind_ned[:n]}
    limits = {name: max(DEFAULT_LIMITS[name] if name != "wind" else 1.0,
                        1.1 * float(np.nanmax(np.abs(v)))) for name, v in spans.items()}
    renderer = FlightRenderer(n * dt, dt, title=title, limits=limits)
    indices = list(range(every - 1, n, every))
    if not indices or indices[-1] != n - 1:
        indices.append(n - 1)
    for index in indices:
        yield renderer.frame(record, index)


def display_problem() -> str | None:
    """Why no window can open (``render_mode="human"``), or None where one can: on Linux
    without ``DISPLAY`` or ``WAYLAND_DISPLAY``, or under a matplotlib backend that draws no
    windows."""
    import sys

    import matplotlib
    if sys.platform.startswith("linux") and not (os.environ.get("DISPLAY")
                                                 or os.environ.get("WAYLAND_DISPLAY")):
        return ('render_mode "human" needs a display, and neither DISPLAY nor WAYLAND_DISPLAY '
                'is set; use render_mode "rgb_array" (frames as arrays, e.g. for '
                'gymnasium.wrappers.RecordVideo)')
    backend = matplotlib.get_backend().lower()
    if backend in ("agg", "pdf", "ps", "svg", "cairo", "template"):
        return (f'render_mode "human" needs an interactive matplotlib backend; the backend is '
                f'{backend!r} (set MPLBACKEND, e.g. to TkAgg or QtAgg), or use render_mode '
                f'"rgb_array"')
    return None


def render_modes() -> list:
    """The render modes this machine offers: ``rgb_array``, and ``human`` where a window can
    open (so Gymnasium's checker, which makes every declared mode, passes headless)."""
    return ["rgb_array"] + ([] if display_problem() else ["human"])


class Window:
    """A pyplot window showing frames (``render_mode="human"``)."""

    def __init__(self, fps: float):
        import matplotlib.pyplot as plt
        self.plt, self.pause = plt, 1.0 / fps
        self.image = None

    def show(self, frame: np.ndarray) -> None:
        if self.image is None:
            figure = self.plt.figure("x8jax", figsize=(frame.shape[1] / 80, frame.shape[0] / 80))
            axes = figure.add_axes((0, 0, 1, 1))
            axes.axis("off")
            self.image = axes.imshow(frame)
        else:
            self.image.set_data(frame)
        self.plt.pause(self.pause)

    def close(self) -> None:
        if self.image is not None:
            self.plt.close(self.image.figure)
            self.image = None


VIDEO_SUFFIXES = (".gif", ".mp4")


def check_video_path(path) -> str:
    """The video's format from ``path``'s suffix; a clear error for any other suffix, or for an
    MP4 without the ``video`` extra installed."""
    suffix = os.path.splitext(str(path))[1].lower()
    if suffix not in VIDEO_SUFFIXES:
        raise ValueError(f"video {path}: unknown format {suffix or '(no suffix)'!r}; choose "
                         f"one of {', '.join(VIDEO_SUFFIXES)}")
    if suffix == ".mp4":
        try:
            import imageio_ffmpeg  # noqa: F401
            import imageio  # noqa: F401
        except ImportError as error:
            raise ValueError(f"video {path}: writing MP4 needs imageio and imageio-ffmpeg: "
                             f'pip install "x8jax[{VIDEO_EXTRA}]" (or write a .gif, which '
                             f"needs nothing extra)") from error
    return suffix


def write_video(frame_iter, path, fps: float = 25.0) -> int:
    """Write ``frame_iter`` (uint8 (h, w, 3) arrays) to ``path`` (.gif or .mp4) at ``fps``;
    returns the number of frames."""
    suffix = check_video_path(path)
    if suffix == ".gif":
        from PIL import Image
        images = [Image.fromarray(f) for f in frame_iter]
        if not images:
            raise ValueError(f"video {path}: no frames")
        images[0].save(path, save_all=True, append_images=images[1:], loop=0,
                       duration=int(round(1000 / fps)), optimize=False)
        return len(images)
    import imageio.v2 as imageio
    count = 0
    with imageio.get_writer(path, fps=fps, codec="libx264", macro_block_size=16,
                            quality=7) as writer:
        for f in frame_iter:
            writer.append_data(f)
            count += 1
    return count
