"""``foveate figures``: files and columns, and the paper's Sec. 3.5 claims checked on the data.

Reference values are computed here from first principles (rotation matrices and the
pinhole projection, NOTES conventions: x right, y down, z forward, R(Θ) = Rx(-α_t) Ry(-α_p)),
independently of :mod:`foveate.control.pan_tilt`.
"""

from __future__ import annotations

import contextlib
import csv
import importlib.util
import io
import logging
import math
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.typing import NDArray

from foveate.control import pan_tilt
from foveate.daemon.bench import figures
from foveate.daemon.cli.main import main

Array = NDArray[np.float64]
HAVE_MATPLOTLIB = importlib.util.find_spec("matplotlib") is not None

EXPECTED_COLUMNS = {
    "fig11": ["tilt_deg", "delta_p_deg", "delta_t_deg", "residual_approx", "residual_exact"],
    "fig12": [
        "tilt_deg",
        "delta_p_deg",
        "delta_t_deg",
        "x_exact",
        "y_exact",
        "x_approx",
        "y_approx",
    ],
    "fig13": ["tilt_deg", "mu_x", "mu_y", "sigma_x", "sigma_y", "cov_xy"],
    "fig14": ["case", "tilt_deg", "x", "y", "x_dot", "y_dot"],
}
EXPECTED_ROWS = {
    "fig11": 3 * 121**2,
    "fig12": 3 * 5**2,
    "fig13": 91,
    "fig14": 3 * 3 * figures.FIG14_GRID_SIZE**2,
}


# ----------------------------------------------------------------- first principles


def _rotation(pan: Array, tilt: Array) -> Array:
    """World -> camera rotation Rx(-tilt) @ Ry(-pan), shape (..., 3, 3)."""
    pan, tilt = np.broadcast_arrays(np.asarray(pan, float), np.asarray(tilt, float))
    cp, sp, ct, s_t = np.cos(pan), np.sin(pan), np.cos(tilt), np.sin(tilt)
    one, zero = np.ones_like(pan), np.zeros_like(pan)
    ry = np.stack(
        [
            np.stack([cp, zero, -sp], -1),
            np.stack([zero, one, zero], -1),
            np.stack([sp, zero, cp], -1),
        ],
        -2,
    )
    rx = np.stack(
        [
            np.stack([one, zero, zero], -1),
            np.stack([zero, ct, s_t], -1),
            np.stack([zero, -s_t, ct], -1),
        ],
        -2,
    )
    return rx @ ry


def _direction(phi: Array, psi: Array) -> Array:
    """Unit world direction of pan-tilt angles (phi right, psi up; Y is down)."""
    return np.stack([np.sin(phi) * np.cos(psi), -np.sin(psi), np.cos(phi) * np.cos(psi)], -1)


def _project(pan: Array, tilt: Array, direction: Array) -> Array:
    """Normalized image point of a world direction seen from pose (pan, tilt)."""
    c = np.einsum("...ij,...j->...i", _rotation(pan, tilt), direction)
    assert np.all(c[..., 2] > 0), "target behind the camera"
    return c[..., :2] / c[..., 2:3]


def _world_angles(direction: Array) -> tuple[Array, Array]:
    x, y, z = direction[..., 0], direction[..., 1], direction[..., 2]
    return np.arctan2(x, z), np.arctan2(-y, np.hypot(x, z))


def _error_fp(delta_p: Array, delta_t: Array, tilt: float) -> Array:
    """E = exact - approximate image point for the camera at (0, tilt)."""
    psi = tilt + delta_t
    d = (np.sin(delta_p) * np.cos(psi), -np.sin(psi), np.cos(delta_p) * np.cos(psi))
    r = _rotation(np.asarray(0.0), np.asarray(tilt))
    c = [r[k, 0] * d[0] + r[k, 1] * d[1] + r[k, 2] * d[2] for k in range(3)]  # R d, per row
    assert np.all(c[2] > 0), "target behind the camera"
    exact = np.stack([c[0] / c[2], c[1] / c[2]], -1)
    approx = np.stack([math.cos(tilt) * np.tan(delta_p), -np.tan(delta_t)], -1)
    return exact - approx


def _saccade_fp(tilt: float, delta_p: float, delta_t: float) -> float:
    """Residual after the decoupled command Θ + (atan x, -atan y), first principles."""
    d = _direction(np.asarray(delta_p), np.asarray(tilt + delta_t))
    x = _project(np.asarray(0.0), np.asarray(tilt), d)
    pan_c, tilt_c = math.atan(x[0]), tilt - math.atan(x[1])
    return float(np.linalg.norm(_project(np.asarray(pan_c), np.asarray(tilt_c), d)))


# ------------------------------------------------------------------------ fixtures


def _read(path: Path) -> tuple[list[str], Array]:
    with path.open(newline="") as fh:
        rows = list(csv.reader(fh))
    return rows[0], np.array(rows[1:], dtype=float)


@pytest.fixture(scope="module")
def cli_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, str]:
    """Run ``foveate figures --out DIR`` once at full size."""
    out = tmp_path_factory.mktemp("figures")
    stdout = io.StringIO()
    with contextlib.redirect_stdout(stdout):
        status = main(["figures", "--out", str(out)])
    assert status == 0
    return out, stdout.getvalue()


def _table(cli_run: tuple[Path, str], stem: str) -> dict[str, Array]:
    header, data = _read(cli_run[0] / f"{stem}.csv")
    return {name: data[:, i] for i, name in enumerate(header)}


def _close(actual: Array, desired: Array | float) -> None:
    np.testing.assert_allclose(actual, desired, rtol=1e-9, atol=1e-12)


def _cube(table: dict[str, Array], column: str, tilts: list[float], deltas: Array) -> Array:
    """Pivot a fig11/fig12 column into [tilt index, delta_p index, delta_t index]."""
    out = np.full((len(tilts), deltas.size, deltas.size), np.nan)
    ti = np.array([tilts.index(t) for t in table["tilt_deg"]])
    pi = np.searchsorted(deltas, table["delta_p_deg"])
    di = np.searchsorted(deltas, table["delta_t_deg"])
    out[ti, pi, di] = table[column]
    assert not np.isnan(out).any(), "grid incomplete"
    return out


# -------------------------------------------------------------------- files, CLI


def test_every_file_has_the_exact_columns_and_rows(cli_run: tuple[Path, str]) -> None:
    out, stdout = cli_run
    for stem, columns in EXPECTED_COLUMNS.items():
        header, data = _read(out / f"{stem}.csv")
        assert header == columns, stem
        assert data.shape == (EXPECTED_ROWS[stem], len(columns)), stem
        assert np.all(np.isfinite(data)), stem
        assert f"{stem}.csv: {EXPECTED_ROWS[stem]} rows" in stdout
        png = out / f"{stem}.png"
        if HAVE_MATPLOTLIB:
            assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", stem
        else:
            assert not png.exists()
    # One summary line per file written.
    assert len(stdout.strip().splitlines()) == (8 if HAVE_MATPLOTLIB else 4)
    f13 = figures.read_csv(out / "fig13.csv")
    assert list(f13) == EXPECTED_COLUMNS["fig13"]
    np.testing.assert_allclose(f13["sigma_x"], figures.fig13_data()["sigma_x"], rtol=1e-11)


def test_grids_cover_the_specified_ranges(cli_run: tuple[Path, str]) -> None:
    f11 = _table(cli_run, "fig11")
    assert sorted(set(f11["tilt_deg"])) == [-23.0, 0.0, 23.0]
    assert sorted(set(f11["delta_p_deg"])) == [float(d) for d in range(-60, 61)]
    assert sorted(set(f11["delta_t_deg"])) == [float(d) for d in range(-60, 61)]
    f12 = _table(cli_run, "fig12")
    assert sorted(set(f12["delta_p_deg"])) == [-46.0, -23.0, 0.0, 23.0, 46.0]
    f13 = _table(cli_run, "fig13")
    np.testing.assert_array_equal(f13["tilt_deg"], np.arange(-45.0, 46.0))
    f14 = _table(cli_run, "fig14")
    half = math.tan(math.radians(43.0))
    assert np.max(np.abs(f14["x"])) == pytest.approx(half)
    assert np.max(np.abs(f14["y"])) == pytest.approx(half)
    assert sorted(set(f14["case"])) == [1.0, 2.0, 3.0]
    assert sorted(set(f14["tilt_deg"])) == [-23.0, 0.0, 23.0]


def test_without_matplotlib_writes_csvs_and_warns(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # makes ``import matplotlib`` fail
    with caplog.at_level(logging.WARNING), contextlib.redirect_stdout(io.StringIO()):
        assert main(["figures", "--out", str(tmp_path)]) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        f"{stem}.csv" for stem in EXPECTED_COLUMNS
    ]
    assert any("foveate[plots]" in r.getMessage() for r in caplog.records)


def test_unwritable_out_dir_fails_with_status_1(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    blocker = tmp_path / "not-a-dir"
    blocker.write_text("")
    with caplog.at_level(logging.ERROR):
        assert main(["figures", "--out", str(blocker / "sub")]) == 1
    assert any("cannot write figures" in r.getMessage() for r in caplog.records)


def test_default_out_dir_is_figures() -> None:
    import argparse

    from foveate.daemon.cli import figures as figures_cli

    parser = argparse.ArgumentParser()
    figures_cli.add_parser(parser.add_subparsers())
    args = parser.parse_args(["figures"])
    assert args.out == "figures"
    assert callable(args.func)


def test_fig11_computation_is_fast() -> None:
    best_s = min(_timed(figures.fig11_data) for _ in range(3))
    assert best_s < 1.0


def _timed(fn: object) -> float:
    assert callable(fn)
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


# ---------------------------------------------------------------------- Fig. 11


def test_fig11_exact_command_centres_the_target(cli_run: tuple[Path, str]) -> None:
    f11 = _table(cli_run, "fig11")
    assert np.max(f11["residual_exact"]) < 1e-9


def test_fig11_approx_residual_matches_first_principles(cli_run: tuple[Path, str]) -> None:
    f11 = _table(cli_run, "fig11")
    rng = np.random.default_rng(11)
    for i in rng.choice(f11["tilt_deg"].size, size=60, replace=False):
        expected = _saccade_fp(
            math.radians(f11["tilt_deg"][i]),
            math.radians(f11["delta_p_deg"][i]),
            math.radians(f11["delta_t_deg"][i]),
        )
        assert f11["residual_approx"][i] == pytest.approx(expected, rel=1e-9, abs=1e-12)


def test_fig11_approx_residual_shape(cli_run: tuple[Path, str]) -> None:
    f11 = _table(cli_run, "fig11")
    tilts = [23.0, 0.0, -23.0]
    deltas = np.arange(-60.0, 61.0)
    r = _cube(f11, "residual_approx", tilts, deltas)
    centre = 60
    # Zero at Δ = 0.
    assert np.max(np.abs(r[:, centre, centre])) < 1e-12
    # Mirror symmetry about the vertical plane: residual(α, δp, δt) = residual(α, -δp, δt).
    np.testing.assert_allclose(r, r[:, ::-1, :], rtol=1e-9, atol=1e-12)
    # Up-down mirror: residual(α, δp, δt) = residual(-α, δp, -δt).
    np.testing.assert_allclose(r[0], r[2][:, ::-1], rtol=1e-9, atol=1e-12)
    # Growing with |Δ|: the maximum and the mean over the square ring max(|δp|, |δt|) = s
    # grow with s (single rays can cross the zero-residual valleys, so the envelope is used).
    p, t = np.meshgrid(deltas, deltas, indexing="ij")
    ring = np.maximum(np.abs(p), np.abs(t)).astype(int)
    for k in range(3):
        ring_max = np.array([r[k][ring <= s].max() for s in range(61)])
        ring_mean = np.array([r[k][ring == s].mean() for s in range(1, 61)])
        assert np.all(np.diff(ring_max) >= 0)
        assert np.all(np.diff(ring_mean) > 0)
        # Along the pan axis (δt = 0) the residual does not decrease either.
        assert np.all(np.diff(r[k, centre:, centre]) >= -1e-12)
    # At tilt 0 the pure pan and pure tilt saccades are exact; at tilt ±23 pure pan is not.
    assert np.max(np.abs(r[1, :, centre])) < 1e-9
    assert np.max(np.abs(r[1, centre, :])) < 1e-9
    assert r[0, -1, centre] > 0.1
    # Larger at tilt ±23 deg than at 0 deg for the same Δ, on average.
    assert r[0].mean() > r[1].mean()
    assert r[2].mean() > r[1].mean()


@settings(max_examples=200, deadline=None)
@given(
    tilt_deg=st.floats(-45.0, 45.0),
    dp_deg=st.floats(-60.0, 60.0),
    dt_deg=st.floats(-40.0, 40.0),
)
def test_saccade_residuals_property(tilt_deg: float, dp_deg: float, dt_deg: float) -> None:
    delta = np.radians([dp_deg, dt_deg])
    approx, exact = figures.saccade_residuals(np.asarray(math.radians(tilt_deg)), delta)
    assert float(exact) < 1e-9
    expected = _saccade_fp(math.radians(tilt_deg), delta[0], delta[1])
    assert float(approx) == pytest.approx(expected, rel=1e-9, abs=1e-12)
    mirrored, _ = figures.saccade_residuals(np.asarray(math.radians(tilt_deg)), delta * [-1, 1])
    assert float(mirrored) == pytest.approx(float(approx), rel=1e-9, abs=1e-12)


# ---------------------------------------------------------------------- Fig. 12


def test_fig12_points_match_first_principles(cli_run: tuple[Path, str]) -> None:
    f12 = _table(cli_run, "fig12")
    tilt = np.radians(f12["tilt_deg"])
    dp, dt = np.radians(f12["delta_p_deg"]), np.radians(f12["delta_t_deg"])
    exact = _project(np.zeros_like(tilt), tilt, _direction(dp, tilt + dt))
    np.testing.assert_allclose(f12["x_exact"], exact[:, 0], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(f12["y_exact"], exact[:, 1], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(f12["x_approx"], np.cos(tilt) * np.tan(dp), rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(f12["y_approx"], -np.tan(dt), rtol=1e-9, atol=1e-12)


def test_fig12_error_properties_listed_in_the_paper(cli_run: tuple[Path, str]) -> None:
    f12 = _table(cli_run, "fig12")
    tilts = [23.0, 0.0, -23.0]
    deltas = np.array([-46.0, -23.0, 0.0, 23.0, 46.0])
    ex = _cube(f12, "x_exact", tilts, deltas) - _cube(f12, "x_approx", tilts, deltas)
    ey = _cube(f12, "y_exact", tilts, deltas) - _cube(f12, "y_approx", tilts, deltas)
    # E_x(0, ., .) = 0; E_x odd in δp; E_x(α, δp, δt) = E_x(-α, δp, -δt).
    _close(ex[1], 0.0)
    _close(ex, -ex[:, ::-1, :])
    _close(ex[0], ex[2][:, ::-1])
    # E_y(α, 0, δt) = 0; E_y(α, δp, -α) = 0; even in δp; E_y(α,Δ) = -E_y(-α,-Δ).
    _close(ey[:, 2, :], 0.0)
    _close(ey[0, :, 1], 0.0)  # α = 23, δt = -23
    _close(ey[2, :, 3], 0.0)  # α = -23, δt = 23
    _close(ey, ey[:, ::-1, :])
    _close(ey[0], -ey[2][::-1, ::-1])
    # And the approximation is not trivially exact.
    assert np.max(np.abs(ex[0])) > 0.1
    assert np.max(np.abs(ey[1])) > 0.1


# ---------------------------------------------------------------------- Fig. 13


def test_fig13_symmetries_and_growth(cli_run: tuple[Path, str]) -> None:
    f13 = _table(cli_run, "fig13")
    tilt = f13["tilt_deg"]
    assert np.max(np.abs(f13["mu_x"])) < 1e-12
    assert np.max(np.abs(f13["cov_xy"])) < 1e-12
    np.testing.assert_allclose(f13["mu_y"], -f13["mu_y"][::-1], atol=1e-12)
    assert abs(f13["mu_y"][tilt == 0.0][0]) < 1e-12
    assert np.all(f13["mu_y"][tilt > 0] < 0)
    for name in ("sigma_x", "sigma_y"):
        np.testing.assert_allclose(f13[name], f13[name][::-1], rtol=1e-9, atol=1e-12)
    pos = tilt >= 0
    # σ_x grows with |tilt| over the whole range (and is 0 at tilt 0: E_x(0, .) = 0).
    assert np.all(np.diff(f13["sigma_x"][pos]) > 0)
    assert f13["sigma_x"][tilt == 0.0][0] < 1e-12
    # σ_y grows with |tilt| up to 40 deg, and is larger at 45 deg than at 0 deg.
    assert np.all(np.diff(f13["sigma_y"][pos & (tilt <= 40)]) > 0)
    assert f13["sigma_y"][-1] > 2 * f13["sigma_y"][tilt == 0.0][0]


def test_fig13_quadrature_is_converged() -> None:
    tilts = [-45.0, -9.0, 0.0, 17.0, 45.0]
    base = figures.fig13_data(tilts_deg=tilts, nodes=figures.FIG13_NODES)
    doubled = figures.fig13_data(tilts_deg=tilts, nodes=2 * figures.FIG13_NODES)
    for name in ("mu_x", "mu_y", "sigma_x", "sigma_y", "cov_xy"):
        np.testing.assert_allclose(base[name], doubled[name], rtol=0, atol=1e-6)


@pytest.mark.parametrize("tilt_deg", [-30.0, 10.0, 45.0])
def test_fig13_matches_monte_carlo(cli_run: tuple[Path, str], tilt_deg: float) -> None:
    f13 = _table(cli_run, "fig13")
    row = {k: float(v[f13["tilt_deg"] == tilt_deg][0]) for k, v in f13.items()}
    n = 1_000_000
    rng = np.random.default_rng(int(tilt_deg) + 1300)
    dp = rng.normal(0.0, math.radians(12.0), n)
    dt = rng.normal(0.0, math.radians(8.0), n)
    e = _error_fp(dp, dt, math.radians(tilt_deg))
    mu = e.mean(axis=0)
    dev = e - mu
    var = (dev**2).mean(axis=0)
    sigma = np.sqrt(var)
    prod = dev[:, 0] * dev[:, 1]
    se_mu = np.sqrt(var / n)
    se_sigma = np.sqrt((dev**2).var(axis=0) / n) / (2 * sigma)
    se_cov = math.sqrt(prod.var() / n)
    checks = [
        ("mu_x", mu[0], se_mu[0]),
        ("mu_y", mu[1], se_mu[1]),
        ("sigma_x", sigma[0], se_sigma[0]),
        ("sigma_y", sigma[1], se_sigma[1]),
        ("cov_xy", prod.mean(), se_cov),
    ]
    for name, mc, se in checks:
        assert abs(row[name] - mc) <= 4 * se + 1e-12, (name, row[name], mc, se)


# ---------------------------------------------------------------------- Fig. 14


def test_fig14_centre_velocities(cli_run: tuple[Path, str]) -> None:
    f14 = _table(cli_run, "fig14")
    centre = (f14["x"] == 0.0) & (f14["y"] == 0.0)
    for tilt_deg in (-23.0, 0.0, 23.0):
        at = centre & (f14["tilt_deg"] == tilt_deg)
        c1 = at & (f14["case"] == 1.0)
        c2 = at & (f14["case"] == 2.0)
        c3 = at & (f14["case"] == 3.0)
        assert c1.sum() == c2.sum() == c3.sum() == 1
        # Eq. 56 as corrected: x_dot_ego = (-cos α_t α̇_p, α̇_t) at the image centre.
        assert f14["x_dot"][c1][0] == pytest.approx(-math.cos(math.radians(tilt_deg)), abs=1e-12)
        assert f14["y_dot"][c1][0] == pytest.approx(0.0, abs=1e-12)
        assert f14["x_dot"][c2][0] == pytest.approx(0.0, abs=1e-12)
        assert f14["y_dot"][c2][0] == pytest.approx(1.0, abs=1e-12)
        # Tilting with the target: compensated exactly at the centre, not elsewhere.
        assert f14["x_dot"][c3][0] == pytest.approx(0.0, abs=1e-12)
        assert f14["y_dot"][c3][0] == pytest.approx(0.0, abs=1e-12)
    far = (f14["case"] == 3.0) & (np.abs(f14["x"]) > 0.9) & (np.abs(f14["y"]) > 0.9)
    assert np.min(np.hypot(f14["x_dot"][far], f14["y_dot"][far])) > 0.05


def _moving_image(
    t: float, phi: Array, psi: Array, tilt: Array, theta_dot: Array, omega_dot: Array
) -> Array:
    """Image of a target at world angles Ω + Ω̇ t seen from pose (0, tilt) + Θ̇ t."""
    d = _direction(phi + omega_dot[0] * t, psi + omega_dot[1] * t)
    return _project(theta_dot[0] * t + np.zeros_like(tilt), tilt + theta_dot[1] * t, d)


def test_fig14_field_matches_finite_differences(cli_run: tuple[Path, str]) -> None:
    f14 = _table(cli_run, "fig14")
    h = 1e-6
    for case, theta_dot_t, omega_dot_t in figures.FIG14_CASES:
        theta_dot, omega_dot = np.array(theta_dot_t), np.array(omega_dot_t)
        sel = f14["case"] == float(case)
        tilt = np.radians(f14["tilt_deg"][sel])
        ray = np.stack([f14["x"][sel], f14["y"][sel], np.ones(sel.sum())], -1)
        world = np.einsum("...ji,...j->...i", _rotation(np.zeros_like(tilt), tilt), ray)  # Rᵀ ray
        phi, psi = _world_angles(world)
        args = (phi, psi, tilt, theta_dot, omega_dot)
        np.testing.assert_allclose(_moving_image(0.0, *args)[:, 0], f14["x"][sel], atol=1e-12)
        fd = (_moving_image(h, *args) - _moving_image(-h, *args)) / (2 * h)
        np.testing.assert_allclose(f14["x_dot"][sel], fd[:, 0], atol=1e-6)
        np.testing.assert_allclose(f14["y_dot"][sel], fd[:, 1], atol=1e-6)


def test_pan_only_target_motion_is_compensated_by_pan_everywhere(
    cli_run: tuple[Path, str],
) -> None:
    # Sec. 3.5.3: "if ψ̇ = 0 then perfect tracking is achieved for Θ̇_c = (φ̇, 0)": the first
    # columns of J_F^Ω and J_F^Θ cancel at every image point, not only at the centre.
    f14 = _table(cli_run, "fig14")
    pts = np.stack([f14["x"], f14["y"]], -1)
    theta = np.stack([np.zeros_like(f14["tilt_deg"]), np.radians(f14["tilt_deg"])], -1)
    one_pan = np.broadcast_to([1.0, 0.0], pts.shape)
    x_dot = pan_tilt.image_velocity(pts, theta, one_pan, one_pan)
    assert np.max(np.abs(x_dot)) < 1e-12
