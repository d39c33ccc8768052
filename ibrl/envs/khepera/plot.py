"""Figures of the room: Figure-2-style path plots and the reward map.

Uses matplotlib's object API on an Agg canvas (no pyplot state, no display),
imported lazily so importing the env stays cheap.  Every figure is written
atomically (a temporary file in the same folder, then ``os.replace``).
"""

from __future__ import annotations

import os
import tempfile
from typing import Sequence

import numpy as np

from ibrl.core.sums import sequential_sum
from ibrl.envs.khepera.layout import RoomLayout

_COLORS = ["tab:blue", "tab:red", "tab:green", "tab:purple", "tab:orange", "tab:brown"]


def reward_map(layout: RoomLayout, falloff: float = 300.0, cell: float = 10.0) -> np.ndarray:
    """The env's noise-free reward at every ``cell`` mm of the room, best over the four headings.

    float64 ``(ny, nx)``, row ``j`` at ``y = (j + 0.5) * cell``; ``NaN`` where
    the robot does not fit.  The reward is the mean normalised light on the
    four front sensors, as :class:`~ibrl.envs.khepera.env.KheperaLightEnv`
    computes it.
    """
    from ibrl.envs.khepera.sensors import FRONT_SENSORS, SensorArray

    sensors = SensorArray(layout, falloff=falloff)
    nx, ny = int(layout.width // cell), int(layout.height // cell)
    out = np.full((ny, nx), np.nan)
    for j in range(ny):
        y = (j + 0.5) * cell
        for i in range(nx):
            x = (i + 0.5) * cell
            if layout.pose_problem(x, y) is None:
                out[j, i] = max(
                    sequential_sum(sensors.light_intensity(x, y, o)[s] for s in FRONT_SENSORS) / len(FRONT_SENSORS) for o in range(4)
                )
    return out


def plot_paths(
    layout: RoomLayout,
    paths: Sequence[np.ndarray],
    path_png: str | os.PathLike,
    title: str | None = None,
    labels: Sequence[str] | None = None,
    dpi: int = 120,
    background: np.ndarray | None = None,
) -> str:
    """Draw ``paths`` (each an array of (x, y) mm, one row per step) in ``layout``.

    Room walls, boxes, the lamp (L), the 3 x 2 region grid dashed, each path
    as a line with its start marked X and its end as a dot (the legend says
    which mark is which, beside each path's label).  ``background``
    (an array from :func:`reward_map`) is drawn under them as a heat map.
    Returns the path written.
    """
    fig, ax = _room_figure(layout, title, background)
    for k, path in enumerate(paths):
        xy = np.asarray(path, dtype=float).reshape(-1, 2)
        if len(xy) == 0:
            continue
        color = _COLORS[k % len(_COLORS)]
        label = labels[k] if labels is not None and k < len(labels) else None
        ax.plot(xy[:, 0], xy[:, 1], color=color, linewidth=1.5, marker=".", markersize=3, label=label)
        ax.plot([xy[0, 0]], [xy[0, 1]], marker="x", markersize=12, markeredgewidth=3, color=color, linestyle="none")
        ax.plot([xy[-1, 0]], [xy[-1, 1]], marker="o", markersize=6, color=color, linestyle="none")
    if any(len(np.asarray(p).reshape(-1, 2)) for p in paths):  # the marks' meaning, whatever the labels
        ax.plot([], [], marker="x", markersize=9, markeredgewidth=2.5, color="black", linestyle="none", label="path start")
        ax.plot([], [], marker="o", markersize=6, color="black", linestyle="none", label="path end")
    if ax.get_legend_handles_labels()[1]:
        ax.legend(loc="lower right", fontsize=8)
    return _save(fig, path_png, dpi)


def plot_reward_map(layout: RoomLayout, path_png: str | os.PathLike, falloff: float = 300.0,
                    title: str | None = None, dpi: int = 120) -> str:
    """The room's :func:`reward_map` with the evaluation starts marked; returns the path written."""
    fig, ax = _room_figure(layout, title, reward_map(layout, falloff))
    for k, (x, y, o) in enumerate(layout.starts):
        ax.plot([x], [y], marker="x", markersize=12, markeredgewidth=3, color=_COLORS[k % len(_COLORS)],
                linestyle="none")
        ax.annotate(f"start {k}", (x, y), textcoords="offset points", xytext=(8, -14), fontsize=9)
    return _save(fig, path_png, dpi)


def _room_figure(layout: RoomLayout, title: str | None, background: np.ndarray | None):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.patches import Rectangle

    fig = Figure(figsize=(8.0 + (1.2 if background is not None else 0.0), 8.0 * layout.height / layout.width + 0.6))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    if background is not None:
        image = ax.imshow(background, origin="lower", extent=(0, layout.width, 0, layout.height), cmap="magma",
                          vmin=0.0, vmax=max(float(np.nanmax(background)), 1e-9), interpolation="nearest")
        fig.colorbar(image, ax=ax, fraction=0.03, pad=0.02, label="reward, best heading")
    ax.add_patch(Rectangle((0, 0), layout.width, layout.height, fill=False, linewidth=2.5, edgecolor="black"))
    for x0, y0, x1, y1 in layout.boxes:
        ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, facecolor="0.6", edgecolor="black"))
    for xs in layout.x_splits:
        ax.plot([xs, xs], [0, layout.height], linestyle="--", color="0.5", linewidth=1)
    for ys in layout.y_splits:
        ax.plot([0, layout.width], [ys, ys], linestyle="--", color="0.5", linewidth=1)
    lx, ly = layout.light
    ax.plot([lx], [ly], marker="*", markersize=18, color="gold", markeredgecolor="black", linestyle="none")
    ax.annotate("L", (lx, ly), textcoords="offset points", xytext=(8, 8), fontsize=12, fontweight="bold")
    ax.set_xlim(-10, layout.width + 10)
    ax.set_ylim(-10, layout.height + 10)
    ax.set_aspect("equal")
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    if title:
        ax.set_title(title)
    return fig, ax


def _save(fig, path_png: str | os.PathLike, dpi: int) -> str:
    fig.tight_layout()
    path_png = os.fspath(path_png)
    folder = os.path.dirname(os.path.abspath(path_png))
    os.makedirs(folder, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=".paths-", suffix=".png", dir=folder)
    try:
        with os.fdopen(fd, "wb") as fh:
            fig.savefig(fh, format="png", dpi=dpi)
        # mkstemp makes 600; give the mode a plain open() would (666 less the umask: 644 under umask 022),
        # like every other file a run writes
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path_png)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path_png
