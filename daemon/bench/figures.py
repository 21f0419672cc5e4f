"""``foveate figures``: recompute the quantitative figures of the paper's Sec. 3.5.

Figures 11-14 of Barreto & Araujo are computed from the pan-tilt laws in
:mod:`foveate.control.pan_tilt` (Fick head, perspective camera, normalized image
coordinates, ``k*f = 225`` pixels per normalized unit on the authors' heads):

- Fig. 11 -- distance of the target from the image centre after one saccade with the
  classical decoupled command ``Theta + (atan x, -atan y)`` and with the exact command
  of Table 6, over ``delta_p, delta_t`` in [-60 deg, 60 deg] at tilts 23, 0, -23 deg.
- Fig. 12 -- exact (Eq. 52) and approximate (Eq. 53) image points of a grid of angular
  errors.
- Fig. 13 -- mean, standard deviations and covariance of the approximation error
  ``E = x - x_bar`` for Gaussian angular errors (sigma 12 deg pan, 8 deg tilt) as a
  function of the tilt, by Gauss-Hermite quadrature.
- Fig. 14 -- image velocity fields (egomotion and target-induced, Eq. 28).

Each figure has a pure function returning its data as a :data:`Table` (ordered mapping
of column name to a 1-D array), so it can be used without files. The command writes
``figNN.csv`` for every figure and, when matplotlib is installed (extra ``plots``),
``figNN.png`` rendered with the Agg backend.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy.polynomial.hermite_e import hermegauss
from numpy.typing import ArrayLike

from foveate.control import pan_tilt
from foveate.control.types import FloatArray

logger = logging.getLogger(__name__)

#: A figure's data: column name -> 1-D array, all of the same length, in column order.
Table = dict[str, FloatArray]

#: Pixels per normalized image unit on the MDOF and MVS heads (Sec. 3.5).
KF_PIXELS = 225.0

FIG11_TILTS_DEG: tuple[float, ...] = (23.0, 0.0, -23.0)
FIG11_DELTAS_DEG: tuple[float, ...] = tuple(float(d) for d in range(-60, 61))
FIG12_TILTS_DEG: tuple[float, ...] = (23.0, 0.0, -23.0)
FIG12_DELTAS_DEG: tuple[float, ...] = (-46.0, -23.0, 0.0, 23.0, 46.0)
FIG13_TILTS_DEG: tuple[float, ...] = tuple(float(t) for t in range(-45, 46))
FIG13_SIGMA_PAN_DEG = 12.0
FIG13_SIGMA_TILT_DEG = 8.0
#: Gauss-Hermite nodes per axis (before truncation); 40 and 80 agree to better than 1e-7.
FIG13_NODES = 40
#: Truncation of the Gaussian errors, in standard deviations (see :func:`fig13_data`).
FIG13_TRUNCATE_SIGMA = 6.0
FIG14_TILTS_DEG: tuple[float, ...] = (-23.0, 0.0, 23.0)
#: (case number, Theta_dot, Omega_dot) in rad/s, the three rows of Fig. 14.
FIG14_CASES: tuple[tuple[int, tuple[float, float], tuple[float, float]], ...] = (
    (1, (1.0, 0.0), (0.0, 0.0)),
    (2, (0.0, 1.0), (0.0, 0.0)),
    (3, (0.0, 1.0), (0.0, 1.0)),
)
#: Full field of view of the velocity plots (86 deg x 86 deg) and the small image
#: (24 deg x 18 deg) drawn inside it.
FIG14_FOV_DEG: tuple[float, float] = (86.0, 86.0)
FIG14_SMALL_FOV_DEG: tuple[float, float] = (24.0, 18.0)
#: Grid points per image axis (odd, so that the image centre is a grid point).
FIG14_GRID_SIZE = 15
#: Velocity-to-length divisor of the quiver arrows (1 normalized unit/s -> 1/12 unit).
FIG14_ARROW_SCALE = 12.0

FIG11_COLUMNS = ("tilt_deg", "delta_p_deg", "delta_t_deg", "residual_approx", "residual_exact")
FIG12_COLUMNS = (
    "tilt_deg",
    "delta_p_deg",
    "delta_t_deg",
    "x_exact",
    "y_exact",
    "x_approx",
    "y_approx",
)
FIG13_COLUMNS = ("tilt_deg", "mu_x", "mu_y", "sigma_x", "sigma_y", "cov_xy")
FIG14_COLUMNS = ("case", "tilt_deg", "x", "y", "x_dot", "y_dot")


def _pose(pan_rad: FloatArray, tilt_rad: FloatArray) -> FloatArray:
    """Stack pan and tilt arrays into angle pairs ``(..., 2)``."""
    pan, tilt = np.broadcast_arrays(pan_rad, tilt_rad)
    return np.stack([pan, tilt], axis=-1)


def _grid(tilts_deg: ArrayLike, deltas_p_deg: ArrayLike, deltas_t_deg: ArrayLike) -> FloatArray:
    """Cartesian product ``(n, 3)`` of tilt, delta_p, delta_t (tilt outermost)."""
    t, p, d = np.meshgrid(
        np.asarray(tilts_deg, dtype=float),
        np.asarray(deltas_p_deg, dtype=float),
        np.asarray(deltas_t_deg, dtype=float),
        indexing="ij",
    )
    return np.stack([t.ravel(), p.ravel(), d.ravel()], axis=-1)


def saccade_residuals(tilt_rad: ArrayLike, delta_rad: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """Normalized distance of the target from the image centre after one saccade.

    The camera starts at pan 0 and tilt ``tilt_rad`` (shape ``(...)``); the target is at
    world angles ``Theta + delta`` (``delta_rad`` shape ``(..., 2)``). The target's image
    point is computed with :func:`pan_tilt.image_point`, the head is sent to the
    decoupled command (approximate) or to the exact command of Table 6, and the target
    is re-projected at the new pose. Returns ``(residual_approx, residual_exact)``,
    each of shape ``(...)``, in normalized units (multiply by ``k*f`` for pixels).
    """
    tilt = np.asarray(tilt_rad, dtype=float)
    delta = np.asarray(delta_rad, dtype=float)
    theta = _pose(np.zeros_like(tilt), tilt)
    omega = theta + delta
    x = pan_tilt.image_point(omega, theta)
    after_approx = pan_tilt.image_point(omega, pan_tilt.decoupled_command(x, theta))
    after_exact = pan_tilt.image_point(omega, pan_tilt.position_command(x, theta))
    return np.linalg.norm(after_approx, axis=-1), np.linalg.norm(after_exact, axis=-1)


def fig11_data(
    tilts_deg: Sequence[float] = FIG11_TILTS_DEG,
    deltas_deg: Sequence[float] = FIG11_DELTAS_DEG,
) -> Table:
    """Fig. 11: saccade residual over a grid of initial angular errors.

    Rows are the product ``tilts_deg x deltas_deg (delta_p) x deltas_deg (delta_t)``,
    tilt outermost; columns :data:`FIG11_COLUMNS`.
    """
    grid = _grid(tilts_deg, deltas_deg, deltas_deg)
    rad = np.radians(grid)
    approx, exact = saccade_residuals(rad[:, 0], rad[:, 1:])
    return dict(
        zip(FIG11_COLUMNS, (grid[:, 0], grid[:, 1], grid[:, 2], approx, exact), strict=True)
    )


def fig12_data(
    tilts_deg: Sequence[float] = FIG12_TILTS_DEG,
    deltas_deg: Sequence[float] = FIG12_DELTAS_DEG,
) -> Table:
    """Fig. 12: exact (Eq. 52) and approximate (Eq. 53) image points of an error grid.

    Rows are the product ``tilts_deg x deltas_deg (delta_p) x deltas_deg (delta_t)``;
    columns :data:`FIG12_COLUMNS` (image points in normalized units).
    """
    grid = _grid(tilts_deg, deltas_deg, deltas_deg)
    rad = np.radians(grid)
    exact = pan_tilt.image_point_from_error(rad[:, 1:], rad[:, 0])
    approx = pan_tilt.approx_image_point(rad[:, 1:], rad[:, 0])
    columns = (grid[:, 0], grid[:, 1], grid[:, 2], exact[:, 0], exact[:, 1])
    return dict(zip(FIG12_COLUMNS, (*columns, approx[:, 0], approx[:, 1]), strict=True))


def approximation_error(delta_rad: ArrayLike, tilt_rad: ArrayLike) -> FloatArray:
    """``E = x - x_bar`` (Eq. 54): exact minus approximate image point, ``(..., 2)``."""
    delta = np.asarray(delta_rad, dtype=float)
    tilt = np.asarray(tilt_rad, dtype=float)
    exact: FloatArray = pan_tilt.image_point_from_error(delta, tilt)
    approx: FloatArray = pan_tilt.approx_image_point(delta, tilt)
    return exact - approx


def fig13_data(
    tilts_deg: Sequence[float] = FIG13_TILTS_DEG,
    sigma_pan_deg: float = FIG13_SIGMA_PAN_DEG,
    sigma_tilt_deg: float = FIG13_SIGMA_TILT_DEG,
    nodes: int = FIG13_NODES,
) -> Table:
    """Fig. 13: statistics of the approximation error ``E`` versus camera tilt.

    ``delta_p ~ N(0, sigma_pan)`` and ``delta_t ~ N(0, sigma_tilt)`` are independent.
    The moments of ``E`` are integrated with a ``nodes x nodes`` tensor Gauss-Hermite
    rule (probabilists' weight). ``E`` has poles where the target is 90 deg off the
    optical axis (e.g. ``delta_p = 90 deg``), so strictly the Gaussian moments do not
    exist; the distribution is truncated to ``+-FIG13_TRUNCATE_SIGMA`` standard
    deviations per axis (nodes outside are dropped, weights renormalized), which moves
    the moments by less than 1e-7 and keeps nodes away from the poles. Columns
    :data:`FIG13_COLUMNS`: means, standard deviations and covariance of ``(E_x, E_y)`` in
    normalized units.
    """
    if nodes < 2:
        raise ValueError(f"fig13 needs at least 2 quadrature nodes per axis, got {nodes}")
    u, w = hermegauss(nodes)
    keep = np.abs(u) <= FIG13_TRUNCATE_SIGMA
    u, w = u[keep], w[keep]
    delta = np.stack(
        np.meshgrid(
            math.radians(sigma_pan_deg) * u, math.radians(sigma_tilt_deg) * u, indexing="ij"
        ),
        axis=-1,
    )  # (m, m, 2)
    tilts = np.asarray(tilts_deg, dtype=float)
    m = u.size
    shape = (tilts.size, m, m)
    tilt_rad = np.broadcast_to(np.radians(tilts)[:, None, None], shape)
    delta_all = np.broadcast_to(delta[None, :, :, :], (*shape, 2))
    err = approximation_error(delta_all, tilt_rad)  # (tilts, m, m, 2)
    if not np.all(np.isfinite(err)):
        raise ValueError(
            "fig13: non-finite approximation error inside the quadrature box "
            f"(+-{FIG13_TRUNCATE_SIGMA} sigma); tilts {tilts_deg} are out of range"
        )
    weights = np.broadcast_to(np.outer(w, w)[None, :, :], shape)
    weights = weights / weights.sum(axis=(1, 2), keepdims=True)
    mu = np.einsum("tij,tijk->tk", weights, err)
    dev = err - mu[:, None, None, :]
    var = np.einsum("tij,tijk->tk", weights, dev**2)
    cov = np.einsum("tij,tij->t", weights, dev[..., 0] * dev[..., 1])
    sigma = np.sqrt(var)
    return dict(
        zip(
            FIG13_COLUMNS,
            (tilts, mu[:, 0], mu[:, 1], sigma[:, 0], sigma[:, 1], cov),
            strict=True,
        )
    )


def fig14_data(
    tilts_deg: Sequence[float] = FIG14_TILTS_DEG,
    grid_size: int = FIG14_GRID_SIZE,
    fov_deg: tuple[float, float] = FIG14_FOV_DEG,
) -> Table:
    """Fig. 14: image velocity fields (Eq. 28) over the field of view.

    For each case of :data:`FIG14_CASES` (camera rate ``Theta_dot``, world rate of the
    target ``Omega_dot``, rad/s) and each tilt (pan 0), the image velocity of the target
    seen at every point of a ``grid_size x grid_size`` grid spanning ``fov_deg`` is
    computed with :func:`pan_tilt.image_velocity`. Columns :data:`FIG14_COLUMNS`.
    """
    if grid_size < 1:
        raise ValueError(f"fig14 grid_size must be positive, got {grid_size}")
    half_x = math.tan(math.radians(fov_deg[0]) / 2.0)
    half_y = math.tan(math.radians(fov_deg[1]) / 2.0)
    # Symmetric steps with an exact 0 in the middle (for odd grid sizes).
    steps = np.arange(grid_size) - (grid_size - 1) / 2.0
    unit = steps / max(steps.max(), 1.0)
    gx, gy = np.meshgrid(half_x * unit, half_y * unit, indexing="ij")
    points = np.stack([gx.ravel(), gy.ravel()], axis=-1)
    n = points.shape[0]
    blocks: list[FloatArray] = []
    for case, theta_dot, omega_dot in FIG14_CASES:
        for tilt_deg in tilts_deg:
            theta = np.array([0.0, math.radians(tilt_deg)])
            x_dot = pan_tilt.image_velocity(
                points, theta, np.asarray(omega_dot), np.asarray(theta_dot)
            )
            block = np.column_stack(
                [np.full(n, float(case)), np.full(n, float(tilt_deg)), points, x_dot]
            )
            blocks.append(block)
    data = np.concatenate(blocks, axis=0)
    return {name: data[:, i] for i, name in enumerate(FIG14_COLUMNS)}


def write_csv(table: Table, path: Path) -> int:
    """Write ``table`` as CSV with a header row; returns the number of data rows."""
    columns = list(table)
    data = np.column_stack([np.asarray(table[c], dtype=float) for c in columns])
    np.savetxt(path, data, delimiter=",", header=",".join(columns), comments="", fmt="%.12g")
    return int(data.shape[0])


def read_csv(path: Path) -> Table:
    """Read a CSV written by :func:`write_csv` back into a :data:`Table`."""
    with path.open() as fh:
        header = fh.readline().strip().split(",")
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    return {name: data[:, i] for i, name in enumerate(header)}


# ---------------------------------------------------------------------------- plots


def _new_figure(
    figsize: tuple[float, float], layout: Literal["constrained"] | None = "constrained"
) -> Any:
    """A matplotlib Figure attached to an Agg canvas (no pyplot global state)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize, layout=layout)
    FigureCanvasAgg(fig)
    return fig


def _image_axes(ax: Any) -> None:
    """Image-plane axes: x right, y down (as in the camera frame), equal scale."""
    ax.set_aspect("equal")
    ax.invert_yaxis()
    ax.set_xlabel("x (normalized)")
    ax.set_ylabel("y (normalized, down)")


def plot_fig11(table: Table, path: Path) -> None:
    """Heat maps of the decoupled command's saccade residual, one panel per tilt."""
    tilts = list(dict.fromkeys(table["tilt_deg"].tolist()))
    deltas = np.unique(table["delta_p_deg"])
    n = deltas.size
    exact_max = float(np.max(table["residual_exact"]))
    approx_all = table["residual_approx"]
    vmax = float(np.max(approx_all))
    fig = _new_figure((5.0 * len(tilts), 4.6))
    axes = fig.subplots(1, len(tilts), squeeze=False)[0]
    mesh = None
    for ax, tilt in zip(axes, tilts, strict=True):
        sel = table["tilt_deg"] == tilt
        z = table["residual_approx"][sel].reshape(n, n)  # [delta_p, delta_t]
        mesh = ax.pcolormesh(deltas, deltas, z.T, shading="nearest", vmin=0.0, vmax=vmax)
        levels = [0.01, 0.05, 0.1, 0.2, 0.3, 0.5]
        levels = [lv for lv in levels if lv < float(z.max())]
        if levels:
            cs = ax.contour(deltas, deltas, z.T, levels=levels, colors="white", linewidths=0.7)
            ax.clabel(cs, fontsize=7, fmt="%.2g")
        ax.set_title(
            f"tilt {tilt:+.0f} deg: max {z.max():.3f} ({z.max() * KF_PIXELS:.0f} px)",
            fontsize=10,
        )
        ax.set_xlabel("initial delta_p (deg)")
        ax.set_ylabel("initial delta_t (deg)")
        ax.set_aspect("equal")
    if mesh is not None:
        fig.colorbar(mesh, ax=list(axes), label="distance to centre (normalized; x225 = px)")
    fig.suptitle(
        "Fig. 11: distance to the image centre after a saccade with "
        "Theta + (atan x, -atan y); exact command (Table 6) max residual "
        f"{exact_max:.1e}"
    )
    fig.savefig(path, dpi=110)


def plot_fig12(table: Table, path: Path) -> None:
    """Exact (solid, o) and approximate (dashed, *) image grids, one panel per tilt."""
    tilts = list(dict.fromkeys(table["tilt_deg"].tolist()))
    deltas = np.unique(table["delta_p_deg"])
    n = deltas.size
    fig = _new_figure((4.6 * len(tilts), 4.8))
    axes = fig.subplots(1, len(tilts), squeeze=False)[0]
    for ax, tilt in zip(axes, tilts, strict=True):
        sel = table["tilt_deg"] == tilt
        grids = {
            "exact": ("x_exact", "y_exact", "-", "o", "tab:blue"),
            "approx": ("x_approx", "y_approx", "--", "*", "tab:red"),
        }
        for label, (cx, cy, style, marker, color) in grids.items():
            gx = table[cx][sel].reshape(n, n)  # [delta_p, delta_t]
            gy = table[cy][sel].reshape(n, n)
            for i in range(n):
                ax.plot(gx[i, :], gy[i, :], style, color=color, linewidth=0.9)
                ax.plot(gx[:, i], gy[:, i], style, color=color, linewidth=0.9)
            ax.plot(gx.ravel(), gy.ravel(), marker, color=color, linestyle="none", label=label)
        _image_axes(ax)
        ax.set_title(f"tilt {tilt:+.0f} deg")
        ax.legend(loc="upper right", fontsize=8)
    fig.suptitle(
        "Fig. 12: exact (solid, Eq. 52) and approximate (dashed, Eq. 53) image points, "
        "delta in {-46, -23, 0, 23, 46} deg"
    )
    fig.savefig(path, dpi=110)


def plot_fig13(table: Table, path: Path) -> None:
    """Means (left) and standard deviations / covariance (right) of E versus tilt."""
    tilt = table["tilt_deg"]
    fig = _new_figure((10.0, 4.2))
    left, right = fig.subplots(1, 2)
    left.plot(tilt, table["mu_x"], "-", label="mu_x")
    left.plot(tilt, table["mu_y"], "--", label="mu_y")
    left.set_title("averages of E")
    right.plot(tilt, table["sigma_x"], "-", label="sigma_x")
    right.plot(tilt, table["sigma_y"], "--", label="sigma_y")
    right.plot(tilt, table["cov_xy"], ":", label="cov_xy")
    right.set_title("standard deviations of E")
    for ax in (left, right):
        ax.set_xlabel("camera tilt (deg)")
        ax.set_ylabel("normalized units (x225 = px)")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(
        "Fig. 13: approximation error E = x - x_bar, delta_p ~ N(0, 12 deg), delta_t ~ N(0, 8 deg)"
    )
    fig.savefig(path, dpi=110)


def _rectangle(ax: Any, fov_deg: tuple[float, float], style: str) -> None:
    hx = math.tan(math.radians(fov_deg[0]) / 2.0)
    hy = math.tan(math.radians(fov_deg[1]) / 2.0)
    ax.plot([-hx, hx, hx, -hx, -hx], [-hy, -hy, hy, hy, -hy], style, color="black", lw=0.9)


def plot_fig14(table: Table, path: Path) -> None:
    """Quiver plots of the image velocity: rows are the cases, columns the tilts."""
    cases = list(dict.fromkeys(table["case"].tolist()))
    tilts = list(dict.fromkeys(table["tilt_deg"].tolist()))
    titles = {
        1.0: "Theta_dot=(1,0), Omega_dot=0",
        2.0: "Theta_dot=(0,1), Omega_dot=0",
        3.0: "Theta_dot=(0,1), Omega_dot=(0,1)",
    }
    # A fixed layout: the constrained engine costs more than drawing these nine panels.
    fig = _new_figure((3.6 * len(tilts), 3.7 * len(cases)), layout=None)
    fig.subplots_adjust(left=0.08, right=0.98, bottom=0.06, top=0.92, wspace=0.12, hspace=0.3)
    axes = fig.subplots(len(cases), len(tilts), squeeze=False, sharex=True, sharey=True)
    for r, case in enumerate(cases):
        for c, tilt in enumerate(tilts):
            ax = axes[r][c]
            sel = (table["case"] == case) & (table["tilt_deg"] == tilt)
            ax.quiver(
                table["x"][sel],
                table["y"][sel],
                table["x_dot"][sel],
                table["y_dot"][sel],
                angles="xy",
                scale_units="xy",
                scale=FIG14_ARROW_SCALE,
                width=0.005,
            )
            _rectangle(ax, FIG14_FOV_DEG, "-")
            _rectangle(ax, FIG14_SMALL_FOV_DEG, ":")
            ax.set_aspect("equal")
            ax.set_title(f"{titles.get(case, str(case))}\ntilt {tilt:+.0f} deg", fontsize=9)
            if r == len(cases) - 1:
                ax.set_xlabel("x (normalized)")
            if c == 0:
                ax.set_ylabel("y (normalized, down)")
    axes[0][0].invert_yaxis()  # shared by every panel: image y points down
    fig.suptitle(
        "Fig. 14: image velocity fields (normalized units per s; "
        f"arrows scaled 1/{FIG14_ARROW_SCALE:g})"
    )
    fig.savefig(path, dpi=110)


# ------------------------------------------------------------------------------ CLI

#: (file stem, data function, plot function)
FIGURES: tuple[tuple[str, Callable[[], Table], Callable[[Table, Path], None]], ...] = (
    ("fig11", fig11_data, plot_fig11),
    ("fig12", fig12_data, plot_fig12),
    ("fig13", fig13_data, plot_fig13),
    ("fig14", fig14_data, plot_fig14),
)


def _have_matplotlib() -> bool:
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        return False
    return True


def write_figures(out_dir: Path) -> list[tuple[Path, int | None]]:
    """Compute every figure and write its CSV (and PNG when matplotlib is available).

    Returns the written files as ``(path, row count)``; PNGs have ``None`` as count.
    """
    out_dir.mkdir(parents=True, exist_ok=True)
    plots = _have_matplotlib()
    if not plots:
        logger.warning(
            "matplotlib is not installed: writing CSVs only; PNGs need `pip install foveate[plots]`"
        )
    written: list[tuple[Path, int | None]] = []
    for stem, compute, plot in FIGURES:
        table = compute()
        csv_path = out_dir / f"{stem}.csv"
        rows = write_csv(table, csv_path)
        logger.info("wrote %s (%d rows)", csv_path, rows)
        written.append((csv_path, rows))
        if plots:
            png_path = out_dir / f"{stem}.png"
            plot(table, png_path)
            logger.info("wrote %s", png_path)
            written.append((png_path, None))
    return written
