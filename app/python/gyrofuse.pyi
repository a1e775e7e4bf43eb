# Type stubs of the gyrofuse extension module (docs/python.md). Rates in deg/s, times in s.
from typing import Any, Optional, Union

import numpy as np
import numpy.typing as npt

__version__: str

ArrayLike = npt.ArrayLike

class Reading:
    """One IEEE 952 reading: a line of fixed slope fitted on the log-log Allan curve."""
    value: float
    tau_lo_s: float
    tau_hi_s: float
    points: int
    rel_uncertainty_1sigma: float
    upper_bound: bool
    from_total_deviation: bool

class Readings:
    """IEEE Std 952-1997 Annex C noise terms of one channel; None where not read."""
    arw_deg_per_sqrt_h: Optional[Reading]
    bias_instability_deg_per_h: Optional[Reading]
    rrw_deg_per_h_per_sqrt_h: Optional[Reading]
    quantization_deg: Optional[Reading]
    bias_instability_tau_s: float
    bias_instability_note: str

class Deviation:
    """A modified Allan or Hadamard deviation on its own taus (deg/s)."""
    taus_s: np.ndarray
    dev: np.ndarray
    ci_lo: np.ndarray
    ci_hi: np.ndarray
    edf: np.ndarray

class AllanResult:
    """Overlapping Allan deviation per tau: (T,) for one channel, (T, C) for C channels."""
    tau0_s: float
    confidence: float
    taus_s: np.ndarray
    adev: np.ndarray
    ci_lo: np.ndarray
    ci_hi: np.ndarray
    edf: np.ndarray
    alpha: np.ndarray
    n_windows: np.ndarray
    totdev: np.ndarray
    totdev_ci_lo: np.ndarray
    totdev_ci_hi: np.ndarray
    readings: Union[Readings, list[Readings]]
    mdev: Optional[Deviation]
    hdev: Optional[Deviation]

def allan(x: ArrayLike, rate_hz: Optional[float] = None, taus: Union[str, ArrayLike] = "octave", mdev: bool = False, hdev: bool = False, *,
          tau0_s: Optional[float] = None) -> AllanResult:
    """Overlapping Allan deviation of a rate series (deg/s) at rate_hz (or every tau0_s s); 1-D or one channel per column."""

class AxisModel:
    """One board axis's array model (model.json's per-axis keys)."""
    dt_s: float
    sigma_dps: list[float]
    q_bias_dps2: list[float]
    rho_white: float
    rho_bias: float
    rate_ar_coeff: float
    q_rate_dps2: float
    p0_rate_dps2: float
    p0_bias_dps2: list[float]
    @property
    def gyro_count(self) -> int: ...

class Model:
    """model.json: an array model per board axis, each gyro's mounting and the thermal model."""
    x: AxisModel
    y: AxisModel
    z: AxisModel
    mounting: list[np.ndarray]
    @property
    def dt_s(self) -> float: ...
    @property
    def gyro_count(self) -> int: ...
    @property
    def mounting_names(self) -> list[str]: ...
    @property
    def has_thermal(self) -> bool: ...
    def validate(self) -> str: ...

def read_model(path: str) -> Model: ...
def write_model(model: Model, path: str, source: str = "python") -> None: ...

class Identification:
    model: Model
    static_s: float
    segments: int
    mounting_detected: list[str]

def identify(samples: ArrayLike, rate_hz: float, t_s: Optional[ArrayLike] = None, detect_mounting: bool = False,
             q_rate_dps2: float = 1e-10) -> Identification:
    """The array model from the rests of samples shaped (n, N) or (n, N, 3), deg/s."""

class FuseResult:
    t_s: np.ndarray
    rate_dps: np.ndarray
    sigma_dps: np.ndarray
    gap_slots: int

def fuse(samples: ArrayLike, model: Model, method: str = "blue", t_s: Optional[ArrayLike] = None,
         temp_c: Optional[ArrayLike] = None, steady_state: bool = False, arith: str = "double") -> FuseResult:
    """mean, blue, kf-sequential, kf-batch, kf-dynamic, smoother or smoother-fixed; the command's values to the bit."""

class Capture:
    t_s: np.ndarray
    samples_dps: np.ndarray
    onboard_dps: Optional[np.ndarray]
    temp_c: Optional[np.ndarray]
    stats: dict[str, int]
    board: dict[str, Any]
    events: list[dict[str, Any]]

def read_capture(path: str) -> Capture: ...

class Simulation:
    t_s: np.ndarray
    samples_dps: np.ndarray
    truth_dps: np.ndarray
    temp_c: Optional[np.ndarray]
    model: Model

def simulate(preset: str = "l3g4200d-array", duration_s: Optional[float] = None, seed: Optional[int] = None,
             rate_hz: Optional[float] = None, thermal: Optional[str] = None) -> Simulation:
    """The simulator of a preset or a spec file (docs/simulator.md); thermal as --thermal takes it."""
