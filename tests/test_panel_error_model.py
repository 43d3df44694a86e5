"""The panel error model: fitted in the simulated sand pit, used by the graph (paper Sec. 4.2)."""

import math

import numpy as np
import pytest

from platoon_slam.config import GraphConfig, MappingConfig, validate, validate_mapping
from platoon_slam.geometry import se2
from platoon_slam.platoon import error_model


def test_fit_recovers_a_known_polynomial_and_never_extrapolates():
    rho, theta = np.meshgrid(np.linspace(0.8, 3.2, 7), np.linspace(0.0, 0.8, 7))
    rho, theta = rho.ravel(), theta.ravel()
    position = 0.004 + 0.002 * rho**2 + 0.01 * theta * rho  # m
    heading = 0.1 + 0.3 * theta + 0.05 * rho**3  # deg
    model = error_model.fit(rho, theta, position, heading)
    sigma_xy, sigma_heading = error_model.sigmas(model, se2.from_xytheta(2.0, 0.0, 0.4))
    assert sigma_xy * math.sqrt(2) == pytest.approx(0.004 + 0.008 + 0.008, rel=1e-6)
    assert math.degrees(sigma_heading) == pytest.approx(0.1 + 0.12 + 0.4, rel=1e-6)
    # Beyond the calibrated separations the edge value holds.
    far = error_model.sigmas(model, se2.from_xytheta(9.0, 0.0, 0.4))
    edge = error_model.sigmas(model, se2.from_xytheta(3.2, 0.0, 0.4))
    assert far == pytest.approx(edge)


def test_sand_pit_calibration_matches_its_own_measurements():
    from platoon_slam.simulation.calibration import fit_panel_error, sand_pit_errors

    rows = sand_pit_errors(validate({"world": {"type": "sandpit"}}), placements=4, seed=1)
    assert np.isfinite(rows[:, 2]).mean() > 0.95
    model = fit_panel_error(rows)
    predicted = np.array(
        [error_model.sigmas(model, se2.from_xytheta(r, 0.0, th))[0] * math.sqrt(2) for r, th, *_ in rows]
    )
    ok = np.isfinite(rows[:, 2])
    # The model's RMS agrees with the measured RMS over the grid, and it grows with separation.
    assert np.sqrt(np.mean(rows[ok, 2] ** 2)) == pytest.approx(np.sqrt(np.mean(predicted[ok] ** 2)), rel=0.3)
    near, far = rows[:, 0] < 1.2, rows[:, 0] > 2.8
    assert predicted[far].mean() > predicted[near].mean()


def test_the_default_model_is_the_shipped_calibration_and_can_be_switched_off():
    assert MappingConfig().graph.panel.error_model is not None
    plain = validate_mapping({"graph": {"panel": {"error_model": None}}}).graph.panel
    assert error_model.panel_sigmas(plain, se2.from_xytheta(2.0, 0.0, 0.1)) == (
        plain.sigma_m,
        math.radians(plain.sigma_deg),
    )


def test_calibrate_command_writes_a_mapping_configuration(tmp_path):
    from typer.testing import CliRunner

    from platoon_slam.cli import app
    from platoon_slam.config import read_yaml

    out = tmp_path / "model.yaml"
    res = CliRunner().invoke(app, ["calibrate", "--placements", "2", "--out", str(out)])
    assert res.exit_code == 0, res.stdout
    cfg = validate_mapping(read_yaml(out))
    assert isinstance(cfg.graph, GraphConfig) and len(cfg.graph.panel.error_model.position) == 15


def test_the_shipped_default_model_is_what_calibrate_fits_today(tmp_path):
    # One source of truth: data/panel_error_default.yaml must be `platoon-slam calibrate
    # --placements 10 --seed 0` with today's simulator and detector, not a stale copy.
    from platoon_slam.config import _shipped_panel_error_model
    from platoon_slam.simulation.calibration import fit_panel_error, sand_pit_errors

    fitted = fit_panel_error(sand_pit_errors(validate({"world": {"type": "sandpit"}}), placements=10, seed=0))
    shipped = _shipped_panel_error_model()
    np.testing.assert_allclose(fitted.position, shipped.position, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(fitted.heading_deg, shipped.heading_deg, rtol=1e-9, atol=1e-12)
    assert (fitted.floor_m, fitted.floor_deg) == pytest.approx((shipped.floor_m, shipped.floor_deg))


def test_propagated_error_growth_matches_monte_carlo():
    # A platoon chain of 30 cycles around a gentle curve; each measurement perturbed by the
    # model's sigmas: the sample covariance of the lead's end pose against the propagation.
    cfg = GraphConfig()
    rng = np.random.default_rng(4)
    steps = [(se2.from_xytheta(1.6, 0.2, 0.15), se2.from_xytheta(1.2, -0.1, 0.05)) for _ in range(30)]
    predicted = error_model.propagate(cfg, steps)[-1]
    covariances = [error_model.measurement_covariance(cfg, m) for m in steps[0]]
    noise = [rng.multivariate_normal(np.zeros(3), c, size=(2000, len(steps))) for c in covariances]
    ends = []
    for run in range(2000):
        T = np.eye(3)
        for k, (m1, m2) in enumerate(steps):
            lead = T @ m1 @ se2.from_xytheta(*noise[0][run, k])
            T = lead @ se2.inverse(m2 @ se2.from_xytheta(*noise[1][run, k]))
        ends.append(se2.to_xytheta(lead))
    sample = np.cov(np.array(ends).T)
    assert np.sqrt(np.trace(sample[:2, :2])) == pytest.approx(np.sqrt(np.trace(predicted[:2, :2])), rel=0.1)
    assert np.sqrt(sample[2, 2]) == pytest.approx(np.sqrt(predicted[2, 2]), rel=0.1)
