"""The gyrofuse module against the command line on the same data (to the bit), against a numpy
reference for the Allan deviation, and on shapes, dtypes and errors (docs/python.md)."""
import json

import numpy as np
import pytest

import gyrofuse
from conftest import SOURCE, cli


def load_csv(path):
    """t_s and the samples (n, N, 3) of a generic CSV t_s,g1_x,g1_y,g1_z,..."""
    data = np.loadtxt(path, delimiter=",", skiprows=1)
    return data[:, 0], data[:, 1:].reshape(len(data), -1, 3)


def oadev_numpy(y, tau0, m):
    """Overlapping ADEV as allantools.oadev computes it: phase by cumulative sum, then the second
    differences of the phase at each averaging factor m."""
    x = np.concatenate(([0.0], np.cumsum(y - y.mean()))) * tau0
    d = x[2 * m:] - 2 * x[m:-m] + x[:-2 * m]
    return np.sqrt(np.sum(d * d) / (2.0 * (m * tau0) ** 2 * len(d)))


def test_allan_equals_the_command_to_the_bit(simulated):
    out = simulated["dir"] / "allan.json"
    code, msg = cli("allan", simulated["csv"], "--json", out)
    assert code == 0, msg
    doc = json.loads(out.read_text())
    _, samples = load_csv(simulated["csv"])
    for ch in doc["channels"]:
        gyro, axis = int(ch["name"][1:].split("_")[0]) - 1, "xyz".index(ch["name"][-1])
        r = gyrofuse.allan(samples[:, gyro, axis], tau0_s=doc["tau0_s"])
        assert np.array_equal(r.taus_s, ch["taus_s"])
        assert np.array_equal(r.adev, ch["adev"])
        assert np.array_equal(r.ci_lo, ch["ci_lo"]) and np.array_equal(r.ci_hi, ch["ci_hi"])
        arw = r.readings.arw_deg_per_sqrt_h
        assert (arw.value if arw else None) == ch["arw_deg_per_sqrt_h"]


@pytest.mark.parametrize("kind", ["white", "random walk"])
def test_allan_matches_a_numpy_reference(kind):
    rng = np.random.default_rng(3)
    y = rng.normal(size=200_000)
    if kind == "random walk":
        y = np.cumsum(y) * 1e-3
    r = gyrofuse.allan(y, 100.0)
    for tau, adev in zip(r.taus_s, r.adev):
        m = int(round(tau * 100.0))
        assert adev == pytest.approx(oadev_numpy(y, 0.01, m), rel=1e-9)


def test_allan_of_several_channels_has_one_column_each():
    rng = np.random.default_rng(4)
    x = rng.normal(size=(50_000, 3)) * np.array([1.0, 2.0, 4.0])
    r = gyrofuse.allan(x, 100.0, mdev=True)
    assert r.adev.shape == (len(r.taus_s), 3)
    assert np.allclose(r.adev[0] / r.adev[0, 0], [1.0, 2.0, 4.0], rtol=0.02)
    assert len(r.readings) == 3 and r.mdev.dev.shape[1] == 3
    single = gyrofuse.allan(x[:, 1], 100.0)
    assert np.array_equal(single.adev, r.adev[:, 1])


@pytest.mark.parametrize("method", ["blue", "kf-sequential", "kf-dynamic", "smoother"])
def test_fuse_equals_the_command_to_the_bit(simulated, method):
    out = simulated["dir"] / f"fused_{method}.csv"
    code, msg = cli("fuse", simulated["csv"], "--method", method, "--model", simulated["model"], "--out", out)
    assert code == 0, msg
    expected = np.loadtxt(out, delimiter=",", skiprows=1)
    t_s, samples = load_csv(simulated["csv"])
    r = gyrofuse.fuse(samples, gyrofuse.read_model(str(simulated["model"])), method, t_s=t_s)
    assert np.array_equal(r.t_s, expected[:, 0])
    assert np.array_equal(r.rate_dps, expected[:, 1:4])
    assert np.array_equal(r.sigma_dps, expected[:, 4:7])


def test_identify_equals_the_command(tmp_path):
    csv, out = tmp_path / "static.csv", tmp_path / "identified.json"
    assert cli("simulate", "--preset", "l3g4200d-array", "--duration", "120", "--seed", "9", "--out", csv)[0] == 0
    code, msg = cli("identify", csv, "--out", out)
    assert code == 0, msg
    expected = gyrofuse.read_model(str(out))
    t_s, samples = load_csv(csv)
    got = gyrofuse.identify(samples, 100.0, t_s=t_s).model
    for axis in "xyz":
        assert getattr(got, axis).sigma_dps == getattr(expected, axis).sigma_dps
        assert getattr(got, axis).q_bias_dps2 == getattr(expected, axis).q_bias_dps2


def test_the_gyro_and_axis_layout_is_not_transposed():
    model = gyrofuse.simulate("l3g4200d-array", duration_s=1, seed=1).model
    n, gyros = 100, model.gyro_count
    gyro, axis = np.meshgrid(np.arange(gyros), np.arange(3), indexing="ij")
    samples = np.broadcast_to(100.0 * gyro + axis, (n, gyros, 3))  # gyro i, axis a reads 100 i + a
    r = gyrofuse.fuse(samples, model, "mean")
    assert np.array_equal(r.rate_dps[-1], 100.0 * (gyros - 1) / 2 + np.arange(3))


def test_dtypes_and_strides_are_converted(simulated):
    t_s, samples = load_csv(simulated["csv"])
    model = gyrofuse.read_model(str(simulated["model"]))
    f32 = samples.astype(np.float32)
    assert np.array_equal(gyrofuse.fuse(f32, model).rate_dps, gyrofuse.fuse(f32.astype(np.float64), model).rate_dps)
    wide = np.zeros(samples.shape[:2] + (6,))
    wide[:, :, ::2] = samples
    strided = wide[:, :, ::2]  # the same values, every other double
    assert not strided.flags["C_CONTIGUOUS"]
    assert np.array_equal(gyrofuse.fuse(strided, model, t_s=t_s).rate_dps, gyrofuse.fuse(samples, model, t_s=t_s).rate_dps)


def test_bad_input_raises_value_error_with_the_message(simulated):
    model = gyrofuse.read_model(str(simulated["model"]))
    with pytest.raises(ValueError, match="no samples"):
        gyrofuse.fuse(np.zeros((0, model.gyro_count, 3)), model)
    with pytest.raises(ValueError, match="3 gyros, but the model describes 6"):
        gyrofuse.fuse(np.zeros((10, 3, 3)), model)
    with pytest.raises(ValueError, match=r"\(n, N\) or \(n, N, 3\)"):
        gyrofuse.fuse(np.zeros((10, 6, 2)), model)
    with pytest.raises(ValueError, match="unknown method"):
        gyrofuse.fuse(np.zeros((10, 6, 3)), model, "magic")
    with pytest.raises(ValueError, match="at least 3 samples|fewer than 3"):
        gyrofuse.allan(np.zeros(2), 100.0)
    with pytest.raises(ValueError, match="model.json"):
        gyrofuse.read_model(str(simulated["dir"] / "missing" / "model.json"))
    with pytest.raises(OSError, match="/proc"):
        gyrofuse.write_model(model, "/proc/gyrofuse/model.json")


def test_a_model_round_trips(simulated, tmp_path):
    model = gyrofuse.read_model(str(simulated["model"]))
    x = model.x
    x.sigma_dps = [s * 2 for s in x.sigma_dps]
    model.x = x
    model.mounting = [np.eye(3)] * model.gyro_count
    gyrofuse.write_model(model, str(tmp_path / "m.json"))
    back = gyrofuse.read_model(str(tmp_path / "m.json"))
    assert back.x.sigma_dps == model.x.sigma_dps and back.y.sigma_dps == model.y.sigma_dps
    assert back.dt_s == model.dt_s and back.mounting_names == ["+x+y+z"] * model.gyro_count


def test_a_coloured_model_round_trips_and_states_the_per_sample_level(simulated, tmp_path):
    model = gyrofuse.read_model(str(simulated["model"]))
    white_sigma = gyrofuse.fuse(np.zeros((50, model.gyro_count, 3)), model, "blue").sigma_dps[0, 0]
    for axis in ("x", "y", "z"):
        a = getattr(model, axis)
        a.ar_sigma_dps = [2.0 * s for s in a.sigma_dps]
        a.ar_coeff = [0.5] * model.gyro_count
        setattr(model, axis, a)
    gyrofuse.write_model(model, str(tmp_path / "m.json"))
    back = gyrofuse.read_model(str(tmp_path / "m.json"))
    assert back.x.ar_sigma_dps == model.x.ar_sigma_dps and back.z.ar_coeff == [0.5] * model.gyro_count
    # Per sample, white plus coloured: sqrt(1 + 2^2) times the white BLUE's 1 sigma (equal shares).
    sigma = gyrofuse.fuse(np.zeros((50, model.gyro_count, 3)), back, "blue").sigma_dps[0, 0]
    assert sigma == pytest.approx(white_sigma * np.sqrt(5.0), rel=1e-9)


def test_a_capture_reads_with_the_sample_count_decode_gives(tmp_path):
    capture = SOURCE / "tests" / "golden" / "capture"
    out = tmp_path / "decoded.csv"
    code, msg = cli("decode", capture, "--csv", out)
    assert code == 0, msg
    rows = np.genfromtxt(out, delimiter=",", skip_header=1)  # the on-board columns are empty between outputs
    c = gyrofuse.read_capture(str(capture))
    assert c.samples_dps.shape == (len(rows), 6, 3)
    assert np.array_equal(c.t_s, rows[:, 0])
    assert np.array_equal(c.samples_dps.reshape(len(rows), -1), rows[:, 1:19])
    assert c.stats["frames_science"] > 0 and c.board["serial"]
    with pytest.raises(ValueError, match="raw.gfa|archive"):
        gyrofuse.read_capture(str(tmp_path))


def test_simulate_gives_samples_truth_and_model():
    s = gyrofuse.simulate("two-sided-array", duration_s=10, seed=2)
    assert s.samples_dps.shape == (625, 8, 3) and s.truth_dps.shape == (625, 3)
    assert s.model.mounting_names[4] == "-y-x-z"


def test_simulate_equals_the_command_to_the_bit(tmp_path):
    csv, truth = tmp_path / "sim.csv", tmp_path / "truth.csv"
    code, msg = cli("simulate", "--preset", "mpu3300-array", "--duration", "20", "--seed", "11", "--out", csv, "--truth", truth)
    assert code == 0, msg
    t_s, samples = load_csv(csv)
    s = gyrofuse.simulate("mpu3300-array", duration_s=20, seed=11)
    assert np.array_equal(s.t_s, t_s) and np.array_equal(s.samples_dps, samples)
    assert np.array_equal(s.truth_dps, np.loadtxt(truth, delimiter=",", skiprows=1)[:, 1:])


def test_allan_at_given_taus_equals_the_grid_at_the_same_taus():
    y = np.random.default_rng(8).normal(size=100_000)
    grid = gyrofuse.allan(y, 100.0, hdev=True)
    given = gyrofuse.allan(y, 100.0, taus=grid.taus_s[[1, 3, 5]], hdev=True)
    assert np.array_equal(given.taus_s, grid.taus_s[[1, 3, 5]])
    assert np.array_equal(given.adev, grid.adev[[1, 3, 5]])
    assert np.array_equal(given.hdev.dev, grid.hdev.dev[[1, 3, 5]])
    with pytest.raises(ValueError, match="whole multiple"):
        gyrofuse.allan(y, 100.0, taus=[0.015])


def test_simulate_with_a_thermal_profile_gives_temperatures():
    s = gyrofuse.simulate("l3g4200d-array", duration_s=5, seed=3, thermal="ramp:10:40:60")
    assert s.temp_c.shape == (500, 6)
    assert s.temp_c[-1].mean() > s.temp_c[0].mean()
    with pytest.raises(ValueError, match="thermal profile"):
        gyrofuse.simulate("l3g4200d-array", duration_s=5, thermal="boil:100")
