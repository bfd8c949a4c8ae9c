"""Frames of an episode for ``render()``: the pedal, the torque split, beta in the ECE band.

One matplotlib figure on an Agg canvas, built once per env and updated in place each frame
(``Line2D.set_data``, then one canvas draw), so a frame costs a few tens of milliseconds:
fast enough for ``gymnasium.wrappers.RecordVideo`` at the env's ``render_fps`` (2, one
frame per 0.5 s control interval). Four panels share the time axis:

1. the pedal stroke [mm] and, on the right-hand axis, the driver's demand [kN m at the
   wheels];
2. the front EM, rear EM and friction torques applied [kN m];
3. beta, the front share of the applied torque, inside the ECE R13-H band the allocator
   allows at that braking intensity (eq. 9-19, with the ABS's adhesion share);
4. the energy stored in the battery so far [kJ] and, on the right, the speed [m/s].

matplotlib is an optional dependency (the ``train`` extra); an env built with a
``render_mode`` without it raises a ``ValueError`` saying so.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

RENDER_MODES = ("rgb_array", "human")
"""The render modes of the env (and None: no rendering)."""

TORQUE_COLOURS = {"demand": "#CC79A7", "front_em": "#0072B2", "rear_em": "#009E73",
                  "friction": "#D55E00"}
"""Colours of the torques, the same in the frames and in ``train.figures`` (Okabe and Ito's
colour-blind-safe palette)."""

FRAME_SIZE_PX = (800, 600)
"""Width and height of an ``rgb_array`` frame [pixels] (8 x 6 in at 100 dpi)."""

_SERIES = ("time_s", "pedal_mm", "demand_knm", "front_em_knm", "rear_em_knm", "friction_knm",
           "beta", "beta_lo", "beta_hi", "speed_mps", "battery_kj")


def check_render_mode(mode: Any) -> str | None:
    """The render mode, validated; matplotlib must be importable for one.

    Raises:
        ValueError: for a mode outside ``RENDER_MODES`` (and None), or without matplotlib.
    """
    if mode is None:
        return None
    if mode not in RENDER_MODES:
        raise ValueError(f"render_mode: must be None or one of {RENDER_MODES}, got {mode!r}")
    try:
        import matplotlib  # noqa: F401
    except ImportError as exc:
        raise ValueError(f"render_mode={mode!r} needs matplotlib: pip install "
                         "'regen-env[video]' (or [train])") from exc
    return str(mode)


@dataclass
class EpisodeRenderer:
    """The episode so far, and the figure that draws it."""

    title: str = ""
    """Shown above the panels (the profile's name)."""
    series: dict[str, list[float]] = field(
        default_factory=lambda: {k: [] for k in _SERIES})
    _fig: Any = None
    _axes: Any = None
    _lines: dict[str, Any] = field(default_factory=dict)
    _band: Any = None

    def __getstate__(self) -> dict[str, Any]:
        """The episode so far without its figure, for ``copy.deepcopy`` and pickle.

        A copy (or a subprocess vector env's) draws a figure of its own at its first frame.
        matplotlib's artists do not survive a copy: the copied band was not in the copied
        axes, and a pickled canvas loses its renderer.
        """
        state = self.__dict__.copy()
        state.update(_fig=None, _axes=None, _lines={}, _band=None)
        return state

    def reset(self, title: str) -> None:
        """Start a new episode."""
        self.title = title
        for values in self.series.values():
            values.clear()

    def add(self, **values: float) -> None:
        """Append one step's values (every key of ``_SERIES``)."""
        for key in _SERIES:
            self.series[key].append(float(values[key]))

    def frame(self) -> np.ndarray:
        """The figure as an RGB array, shape (height, width, 3), uint8."""
        fig = self._figure()
        s = {k: np.asarray(v) for k, v in self.series.items()}
        t = s["time_s"]
        # a line of one point (the reset's) has no segment to draw: show its point
        marker = "o" if t.size == 1 else "None"
        for key, line in self._lines.items():
            line.set_data(t, s[key])
            line.set_marker(marker)
        if self._band is not None:
            self._band.remove()
        self._band = self._axes[2].fill_between(t, s["beta_lo"], s["beta_hi"], step="pre",
                                                color="0.85", label="ECE band")
        t_end = max(float(t[-1]) if t.size else 0.0, 1.0)
        for ax in self._axes:
            ax.set_xlim(0.0, t_end)
            ax.relim()
            ax.autoscale_view(scalex=False)
        self._axes[2].set_ylim(-0.02, 1.02)
        self._axes[0].set_title(self.title, fontsize=10, loc="left")
        fig.canvas.draw()
        rgba = np.asarray(fig.canvas.buffer_rgba())
        return np.ascontiguousarray(rgba[..., :3])

    def _figure(self) -> Any:
        if self._fig is not None:
            return self._fig
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        w, h = FRAME_SIZE_PX
        # a fixed layout: a constrained one would be recomputed at every frame
        fig = Figure(figsize=(w / 100, h / 100), dpi=100)
        fig.subplots_adjust(left=0.08, right=0.92, top=0.95, bottom=0.08, hspace=0.12)
        FigureCanvasAgg(fig)
        left = fig.subplots(4, 1, sharex=True)
        right = [left[0].twinx(), left[3].twinx()]
        # (axis, series, label, colour): the demand and the speed on the right-hand axes
        c = TORQUE_COLOURS
        styles = ((left[0], "pedal_mm", "pedal [mm]", "k"),
                  (right[0], "demand_knm", "demand [kN m]", c["demand"]),
                  (left[1], "front_em_knm", "front EM", c["front_em"]),
                  (left[1], "rear_em_knm", "rear EM", c["rear_em"]),
                  (left[1], "friction_knm", "friction", c["friction"]),
                  (left[2], "beta", "β", c["front_em"]),  # the front's share
                  (left[3], "battery_kj", "stored [kJ]", "#E69F00"),
                  (right[1], "speed_mps", "speed [m/s]", "k"))
        for ax, key, label, colour in styles:
            (self._lines[key],) = ax.plot([], [], color=colour, label=label,
                                          drawstyle="steps-pre")
        for ax, ylabel in zip([*left, *right], ("pedal [mm]", "torque [kN m]", "β (ECE band)",
                                                "stored [kJ]", "demand [kN m]", "speed [m/s]"),
                              strict=True):
            # an axis of one line is labelled in its colour: the twin axes share a panel
            lines = ax.get_lines()
            ax.set_ylabel(ylabel, fontsize=8, color=lines[0].get_color() if len(lines) == 1
                          else "k")
            ax.tick_params(labelsize=7)
        for ax in left:
            ax.grid(alpha=0.3)
        left[1].legend(fontsize=7, loc="upper right")
        left[-1].set_xlabel("time [s]", fontsize=8)
        self._fig, self._axes = fig, [*left, *right]
        return fig


_WINDOW: dict[str, Any] = {}


def show_frame(frame: np.ndarray) -> None:
    """Show a frame in a matplotlib window (``render_mode="human"``), reusing it."""
    import matplotlib.pyplot as plt

    if "image" not in _WINDOW or not plt.fignum_exists(_WINDOW["fig"].number):
        fig = plt.figure(figsize=(FRAME_SIZE_PX[0] / 100, FRAME_SIZE_PX[1] / 100), dpi=100)
        ax = fig.add_axes((0.0, 0.0, 1.0, 1.0))
        ax.set_axis_off()
        _WINDOW.update(fig=fig, image=ax.imshow(frame))
    else:
        _WINDOW["image"].set_data(frame)
    plt.pause(1e-3)


def close_window() -> None:
    """Close the human-mode window."""
    if "fig" in _WINDOW:
        import matplotlib.pyplot as plt

        plt.close(_WINDOW.pop("fig"))
        _WINDOW.clear()
