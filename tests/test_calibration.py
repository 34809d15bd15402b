"""Rotor calibration from bench data: the fits recover a known truth, their intervals have the stated
coverage, the calibrated vehicle file carries the fit, and bad data is refused in one line."""

import math
from pathlib import Path

import numpy as np
import pytest

from quadopt import propulsion
from quadopt.calibration import BenchData, calibrate, read_bench_csv, write_bench_csv, write_calibrated_vehicle
from quadopt.calibration.synthetic import generate, load_spec
from quadopt.cli import main
from quadopt.errors import VehicleError
from quadopt.vehicle import load_vehicle

BENCH = Path(__file__).resolve().parent.parent / "models" / "bench"
SPEC = load_spec(BENCH / "fpv250-synthetic.toml")
VEHICLE = load_vehicle("fpv250")
RPM_PER_RAD_S = 60 / (2 * math.pi)


def _truth(spec):
    """Generating coefficients, from the spec's numbers and eq. 2.38 as the seed prints it."""
    d, pitch = VEHICLE.propeller_diameter_in, VEHICLE.propeller_pitch_in
    k_rpm = 4.392399e-8 * d**3.5 / math.sqrt(pitch) * 4.23333e-4 * pitch  # T = k rpm^2 at zero airspeed
    c = k_rpm * RPM_PER_RAD_S**2
    kappa = spec.torque["torque_to_thrust_m"]
    # rpm = s (p - e) + k2 (p - e)^2 with rpm(stop) = rpm_at_pwm_max; rewritten in powers of (p - 1000).
    e, k2, top = (spec.rpm_map[k] for k in ("dead_band_edge_us", "curvature_rpm_per_us2", "rpm_at_pwm_max"))
    span = spec.pwm["stop_us"] - e
    s = top / span - k2 * span
    delta = e - VEHICLE.pwm_min_us
    return {"c": c, "a": kappa * c, "torque_to_thrust_m": kappa, "rpm_at_pwm_ref": -s * delta + k2 * delta**2,
            "rpm_per_us": s - 2 * k2 * delta, "rpm_per_us2": k2, "edge": e}


def test_sample_data_says_it_is_synthetic_and_regenerates_from_its_seed():
    bench = read_bench_csv(BENCH / "fpv250-synthetic.csv")
    assert "SYNTHETIC" in bench.comments[0] and "NOT measurements" in bench.comments[0]
    assert "synthetic" in (BENCH / "README.md").read_text().lower()
    again = generate(SPEC)
    for name in ("pwm_us", "rpm", "thrust_N", "torque_N_m"):
        assert np.allclose(bench.column(name), again[name], rtol=1e-5, atol=1e-9), name


def test_fit_recovers_the_generating_coefficients_within_their_intervals():
    cal = calibrate(read_bench_csv(BENCH / "fpv250-synthetic.csv"), VEHICLE)
    truth = _truth(SPEC)
    coefficients = cal.report()["coefficients"]
    assert cal.rpm_map.kind == "quadratic"  # the curvature is far outside the noise
    for name in ("c", "a", "torque_to_thrust_m", "rpm_at_pwm_ref", "rpm_per_us", "rpm_per_us2"):
        c = coefficients[name]
        assert c["ci_low"] <= truth[name] <= c["ci_high"], (name, c, truth[name])
        assert c["ci_high"] - c["ci_low"] < 0.1 * abs(truth[name])  # and the interval is informative
    assert cal.rpm_map.dead_band_edge_us == pytest.approx(truth["edge"], abs=3.0)
    assert cal.report()["eq238"]["ci_covers_eq238"]  # the data was made from eq. 2.38
    assert cal.rpm_map.fit.residual_std == pytest.approx(SPEC.noise["rpm"], rel=0.2)


def test_intervals_cover_the_truth_at_their_stated_rate():
    """Over many noise draws, a 95 % interval covers the truth in about 95 % of them (binomial:
    300 draws give 285 +- 3.8; the bounds are beyond 3 sd)."""
    truth = _truth(SPEC)
    names = ("c", "a", "rpm_per_us2")
    hits = {n: 0 for n in names}
    draws = 300
    for seed in range(draws):
        spec = SPEC.__class__(**{**SPEC.__dict__, "seed": 10_000 + seed})
        data = generate(spec)
        bench = BenchData("draw", **data)
        report = calibrate(bench, VEHICLE, rpm_map="quadratic").report()["coefficients"]
        for n in names:
            hits[n] += report[n]["ci_low"] <= truth[n] <= report[n]["ci_high"]
    for n in names:
        assert 0.90 <= hits[n] / draws <= 0.99, (n, hits[n])


def test_calibrated_vehicle_file_flies_the_fitted_rotor(tmp_path):
    out = tmp_path / "fpv250-calibrated.toml"
    assert main(["calibrate", str(BENCH / "fpv250-synthetic.csv"), "--model", "fpv250", "--out", str(out),
                 "--plots", str(tmp_path / "plots")]) == 0
    v = load_vehicle(out)
    assert v.name == "fpv250-calibrated"
    assert "quadopt calibrate fpv250-synthetic.csv" in v.provenance["motor.thrust_coeff_N_per_rpm2"]
    assert v.pwm_min_us == pytest.approx(SPEC.rpm_map["dead_band_edge_us"], abs=3.0)
    pwm = np.linspace(v.pwm_min_us + 20, v.pwm_max_us, 50)
    # Within a few noise sd of the truth: the map the vehicle now uses is the measured one.
    assert np.abs(propulsion.pwm_to_rpm(v, pwm) - SPEC.true_rpm(pwm)).max() < 40.0
    truth_thrust = _truth(SPEC)["c"] * (SPEC.true_rpm(pwm) / RPM_PER_RAD_S) ** 2
    assert np.allclose(propulsion.pwm_to_thrust(v, pwm), truth_thrust, rtol=0.02, atol=0.01)
    assert np.allclose(propulsion.rpm_to_pwm(v, propulsion.pwm_to_rpm(v, pwm)), pwm, rtol=0, atol=1e-9)
    assert v.torque_to_thrust_m == pytest.approx(SPEC.torque["torque_to_thrust_m"], rel=0.01)
    assert sorted(p.name for p in (tmp_path / "plots").iterdir()) == [
        "fig2_6_thrust_rpm.png", "fig2_7_rpm_pwm.png", "fig2_8_thrust_pwm.png", "fig2_9_torque_pwm.png"]


def test_rpm_and_thrust_alone_fit_the_thrust_coefficient(tmp_path):
    data = generate(SPEC)
    csv = write_bench_csv(tmp_path / "b.csv", {"rpm": data["rpm"], "thrust_N": data["thrust_N"]})
    cal = calibrate(read_bench_csv(csv), VEHICLE)
    assert cal.rpm_map is None and cal.torque is None
    assert cal.thrust["c"].covers(_truth(SPEC)["c"])
    v = load_vehicle(write_calibrated_vehicle(cal, tmp_path / "t.toml"))
    assert v.rpm_at_pwm_min == VEHICLE.rpm_at_pwm_min and v.torque_to_thrust_m == VEHICLE.torque_to_thrust_m


def _bad(tmp_path, capsys, columns: dict, comments=()):
    csv = write_bench_csv(tmp_path / "bad.csv", columns, list(comments))
    code = main(["calibrate", str(csv), "--model", "fpv250", "--out", str(tmp_path / "o.toml"), "--no-plots"])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "Traceback" not in err
    assert not (tmp_path / "o.toml").exists()
    return err.strip(), str(csv)


def test_bad_bench_data_is_one_line_naming_file_and_column(tmp_path, capsys):
    d = generate(SPEC)
    err, csv = _bad(tmp_path, capsys, {"pwm_us": d["pwm_us"], "thrust_N": d["thrust_N"]})
    assert err.startswith(f"error: {csv}: column 'rpm':") and "missing" in err
    err, csv = _bad(tmp_path, capsys, {k: v[[10, 30]] for k, v in d.items()})
    assert err.startswith(f"error: {csv}: column 'thrust_N': expected at least 3") and "got 2" in err
    err, csv = _bad(tmp_path, capsys, {**d, "thrust_N": -d["thrust_N"]})
    assert err.startswith(f"error: {csv}: column 'thrust_N':") and "falls as rpm rises" in err
    one_negative = d["thrust_N"].copy()
    one_negative[60] = -0.5
    err, csv = _bad(tmp_path, capsys, {**d, "thrust_N": one_negative})
    assert err.startswith(f"error: {csv}: column 'thrust_N', data row 61: expected thrust >= 0")
    stalled = d["rpm"].copy()
    stalled[45:51] = 3000.0  # the top of the first sweep: the rotor slows down as pwm rises
    err, csv = _bad(tmp_path, capsys, {**d, "rpm": stalled})
    assert err.startswith(f"error: {csv}: column 'rpm': expected rpm rising with pwm_us, but it falls")


def test_unreadable_cells_and_headers(tmp_path, capsys):
    path = tmp_path / "bad.csv"
    path.write_text("pwm_us,rpm\n1000,0\n1100,abc\n")
    assert main(["calibrate", str(path), "--model", "fpv250", "--out", str(tmp_path / "o.toml")]) == 2
    assert capsys.readouterr().err == f"error: {path}: column 'rpm', data row 2: expected a finite number, got 'abc'\n"
    path.write_text("voltage,current\n1,2\n")
    assert main(["calibrate", str(path), "--model", "fpv250", "--out", str(tmp_path / "o.toml")]) == 2
    assert capsys.readouterr().err.startswith(f"error: {path}: header: expected columns named pwm_us, rpm")


def test_a_curvature_that_makes_the_rpm_map_fall_is_refused(tmp_path):
    text = (Path(VEHICLE.path).read_text()
            .replace("[motor]", "[motor]\nrpm_pwm_curvature_rpm_per_us2 = { value = -0.05, source = \"test\" }"))
    path = tmp_path / "falling.toml"
    path.write_text(text)
    with pytest.raises(VehicleError, match="motor.rpm_pwm_curvature_rpm_per_us2': expected a curvature"):
        load_vehicle(path)
