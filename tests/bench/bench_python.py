"""Benchmarks of the gyrofuse Python module against numpy references in the same process
(issue 31, docs/benchmarks.md): the overlapping ADEV as allantools.oadev computes it, and a
textbook Kalman filter as FilterPy's KalmanFilter runs it (dim_x = N + 1, dim_z = N, the full
innovation covariance inverted with numpy.linalg.inv). Neither library is a Debian package, so
the references are written here. Run:

    PYTHONPATH=build/app/python /usr/bin/python3 tests/bench/bench_python.py
"""
import subprocess
import sys
import time

import numpy as np

import gyrofuse


def best_of(runs, fn):
    best = float("inf")
    for _ in range(runs):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def oadev_numpy(y, tau0, taus):
    x = np.concatenate(([0.0], np.cumsum(y - y.mean()))) * tau0
    out = []
    for tau in taus:
        m = int(round(tau / tau0))
        d = x[2 * m:] - 2 * x[m:-m] + x[:-2 * m]
        out.append(np.sqrt(np.sum(d * d) / (2.0 * (m * tau0) ** 2 * len(d))))
    return np.array(out)


def bench_allan():
    y = np.random.default_rng(1).normal(size=8_640_000)
    t_engine, r = best_of(3, lambda: gyrofuse.allan(y, 100.0))
    t_numpy, ref = best_of(3, lambda: oadev_numpy(y, 0.01, r.taus_s))
    worst = np.max(np.abs(r.adev / ref - 1.0))
    print(f"allan, 8.64 M samples, octave taus: gyrofuse {t_engine:.3f} s, numpy {t_numpy:.3f} s, "
          f"ratio {t_numpy / t_engine:.1f}x (target >= 5x), largest relative difference {worst:.1e} (target 1e-9)")


def numpy_kalman_step_s(z, sigma, q_rate, q_bias, steps):
    """FilterPy's predict/update with dim_x = N + 1 (rate and N biases), dim_z = N."""
    n = z.shape[1]
    F, H = np.eye(n + 1), np.hstack([np.ones((n, 1)), np.eye(n)])
    Q = np.diag([q_rate] + [q_bias] * n)
    R = np.diag(sigma ** 2)
    x, P = np.zeros(n + 1), np.eye(n + 1)
    t0 = time.perf_counter()
    for k in range(steps):
        x = F @ x
        P = F @ P @ F.T + Q
        S = H @ P @ H.T + R
        K = P @ H.T @ np.linalg.inv(S)
        x = x + K @ (z[k] - H @ x)
        P = (np.eye(n + 1) - K @ H) @ P
    return (time.perf_counter() - t0) / steps


def bench_fuse():
    sim = gyrofuse.simulate("l3g4200d-array", duration_s=60, seed=5)
    reps = 2_000_000 // len(sim.t_s) + 1
    samples = np.tile(sim.samples_dps[:, :, 0], (reps, 1))[:2_000_000]  # one axis, 2 M rows of 6 gyros
    t_engine, _ = best_of(3, lambda: gyrofuse.fuse(samples, sim.model, "kf-sequential"))
    m = sim.model.x
    numpy_step = numpy_kalman_step_s(samples, np.array(m.sigma_dps), m.q_rate_dps2, m.q_bias_dps2[0], 20_000)
    engine_step = t_engine / len(samples)
    print(f"fuse kf-sequential, 2 M rows of 6 gyros: gyrofuse {engine_step * 1e9:.0f} ns/step, numpy Kalman filter "
          f"{numpy_step * 1e9:.0f} ns/step, ratio {numpy_step / engine_step:.0f}x (target >= 100x)")


def bench_import():
    code = ("import numpy, time; t0 = time.perf_counter(); import gyrofuse; "
            "gyrofuse.allan(numpy.random.default_rng(0).normal(size=1000), 100.0); print(time.perf_counter() - t0)")
    runs = [float(subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout) for _ in range(5)]
    print(f"import gyrofuse and a first allan on 1,000 samples (numpy's import excluded): median {sorted(runs)[2] * 1e3:.1f} ms "
          f"(target < 200 ms)")


if __name__ == "__main__":
    bench_import()
    bench_allan()
    bench_fuse()
