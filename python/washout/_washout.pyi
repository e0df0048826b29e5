"""Type stubs of the native module ``washout._washout`` (see the package docstring)."""

from os import PathLike
from typing import Literal, Optional, Sequence, Union

import numpy as np
import numpy.typing as npt

_Array = npt.ArrayLike
_Path = Union[str, PathLike[str]]
_Poles = Union[Sequence[complex], npt.ArrayLike]

EFFORT_WEIGHT: float
"""The default weight ρ of J = var y + ρ var u (the experiment's objective)."""

class InputError(ValueError):
    """Bad input: the numbers, arrays or files given cannot be used (exit status 2 of the CLI)."""

class NumericalError(ArithmeticError):
    """The mathematics says no: no washout controller exists, a design is refused (exit status 1)."""

class StateSpace:
    """x⁺ = A x + B u, y = C x + D u with sampling time ``dt`` (s), or ẋ = A x + B u when ``dt`` is None."""

    def __init__(self, a: _Array, b: _Array, c: _Array, d: _Array, dt: Optional[float] = None) -> None: ...
    @property
    def a(self) -> npt.NDArray[np.float64]: ...
    @property
    def b(self) -> npt.NDArray[np.float64]: ...
    @property
    def c(self) -> npt.NDArray[np.float64]: ...
    @property
    def d(self) -> npt.NDArray[np.float64]: ...
    @property
    def dt(self) -> Optional[float]:
        """Sampling time (s); None for continuous time."""
    @property
    def nstates(self) -> int: ...
    @property
    def ninputs(self) -> int: ...
    @property
    def noutputs(self) -> int: ...
    def poles(self) -> npt.NDArray[np.complex128]:
        """The eigenvalues of A, sorted."""
    def is_stable(self) -> bool: ...
    def dc_gain(self) -> npt.NDArray[np.float64]:
        """P(0) (continuous) or P(1) (discrete): what Definitions 2/3 ask to vanish for a controller."""
    def freqresp(self, w: _Array) -> npt.NDArray[np.complex128]:
        """P(jω) or P(e^{jω dt}) at ω = ``w`` (rad/s), shape (outputs, inputs, len(w))."""
    def simulate(self, u: _Array, x0: Optional[_Array] = None) -> npt.NDArray[np.float64]:
        """Outputs (N, outputs) of a discrete system for inputs u (N, inputs) from x0 (zero when None)."""
    @staticmethod
    def load(path: _Path) -> Union["StateSpace", "Controller", "Model"]:
        """Reads the JSON of the command line: a Controller (F, L), a Model (k), or a StateSpace."""
    def save(self, path: _Path, overwrite: bool = False) -> None:
        """Writes the JSON of the command line, all or nothing; replaces a file only with overwrite=True."""
    @staticmethod
    def from_control(sys: object) -> "StateSpace":
        """From a python-control StateSpace (dt 0/None: continuous; dt in seconds: discrete)."""
    def to_control(self) -> object:
        """As a python-control StateSpace (needs the ``control`` package)."""

class Diagnostics:
    """The loop of a plant and a controller u = K y (positive feedback)."""

    closed_loop_poles: list[complex]
    closed_loop_stable: bool
    predicted_poles: Optional[list[complex]]
    pole_mismatch: Optional[float]
    blocking_residual: float
    blocking_residual_rel: float
    controller_poles: list[complex]
    slowest_controller_pole: Optional[complex]
    slowest_time_constant: float
    peak_gain: float
    peak_gain_freq: float
    gain_margin_upper: Optional[float]
    gain_margin_lower: Optional[float]
    phase_margin_deg: Optional[float]
    crossover_freq: Optional[float]
    modulus_margin: float
    modulus_margin_freq: float

class H2Start:
    name: str
    start_cost: Optional[float]
    cost: Optional[float]
    iterations: int
    refused: Optional[str]

class H2Report:
    """J = var y + ρ var u at the H2 optimum, its parts, the starts, and the modal design's J."""

    effort_weight: float
    blocking: str
    cost: float
    output_variance: float
    effort_variance: float
    start: str
    starts: list[H2Start]
    modal_cost: Optional[float]
    modal_output_variance: Optional[float]
    modal_effort_variance: Optional[float]
    modal_note: Optional[str]

class Controller(StateSpace):
    """A washout controller (Theorems 1/2, Remark 1) with the gains F and L it was built from.

    Made by :func:`design` or :func:`load`, not constructed directly.
    """

    @property
    def f(self) -> npt.NDArray[np.float64]:
        """State-feedback gain F (A + BF stable)."""
    @property
    def l(self) -> npt.NDArray[np.float64]:
        """Observer gain L (A + LC stable)."""
    diagnostics: Optional[Diagnostics]
    warnings: list[str]
    method: Optional[str]
    h2: Optional[H2Report]

class IdentificationReport:
    """What identify chose, and the validation on the estimation data."""

    samples: int
    experiments: int
    dt: float
    method: str
    order: int
    order_choice: str
    past: int
    past_choice: str
    future: int
    windows: int
    canonical_correlations: list[float]
    feedthrough: bool
    feedthrough_choice: str
    focus: str
    focus_choice: str
    refinement: str
    fit_prediction: list[float]
    fit_simulation: list[float]
    model_stable: bool
    predictor_stable: bool
    poles: list[complex]
    ljung_box: list[tuple[float, float]]
    residual_white: bool
    cross_ok: bool
    band: float
    residual_acf: list[list[float]]
    warnings: list[str]

class Model(StateSpace):
    """An innovation model x⁺ = A x + B u + K e, y = C x + D u + e.

    Made by :func:`identify` or :func:`load`, not constructed directly.
    """

    @property
    def k(self) -> npt.NDArray[np.float64]: ...
    @property
    def noise_cov(self) -> Optional[npt.NDArray[np.float64]]:
        """E[e eᵀ]; None when beyond the range of doubles, or for a file without it."""
    report: Optional[IdentificationReport]

class Comparison:
    samples: int
    lengths: list[int]
    spectral_radius: float
    model_stable: bool
    predictor_spectral_radius: float
    predictor_stable: bool
    simulation_fit: list[Optional[float]]
    prediction_fit: dict[int, list[Optional[float]]]
    residual_white: Optional[bool]
    cross_ok: Optional[bool]
    ljung_box: Optional[list[tuple[float, float]]]

class Status:
    fault: bool
    gain: float
    faults: int
    support: bool

class Runtime:
    """A discrete-time controller run one sample at a time, with bumpless fades."""

    def __init__(self, controller: StateSpace, fade_s: float = 1.0) -> None: ...
    def set_support(self, on: bool) -> None: ...
    def set_fade(self, fade_s: float) -> None: ...
    def reset(self) -> None: ...
    def step(self, y: Union[float, _Array]) -> npt.NDArray[np.float64]: ...
    @property
    def status(self) -> Status: ...
    @property
    def ninputs(self) -> int: ...
    @property
    def noutputs(self) -> int: ...

class ManualControlSystem:
    """The paper's Section V: the pendulum on an inclined rail balanced by a simulated operator."""

    def __init__(
        self,
        alpha: float = 0.0,
        seed: Optional[int] = None,
        operator: Optional[dict[str, object]] = None,
        theta0: float = 0.0,
        dt: float = 0.02,
        substeps: Optional[int] = None,
        fall_angle: float = 0.6,
    ) -> None: ...
    def step(self, u: float = 0.0) -> float: ...
    @property
    def theta(self) -> float: ...
    @property
    def alpha(self) -> float: ...
    @alpha.setter
    def alpha(self, value: float) -> None: ...
    @property
    def state(self) -> list[float]: ...
    @property
    def v(self) -> float: ...
    @property
    def dt(self) -> float: ...
    @property
    def fallen(self) -> bool: ...
    @staticmethod
    def pendulum() -> StateSpace: ...

def design(
    plant: StateSpace,
    state_poles: Optional[_Poles] = None,
    observer_poles: Optional[_Poles] = None,
    *,
    method: Optional[Literal["poles", "lqr", "modal", "h2"]] = None,
    state_weight: float = 1.0,
    output_weight: float = 0.0,
    input_weight: float = 1.0,
    process_noise: float = 1.0,
    measurement_noise: float = 1.0,
    zeta: Optional[float] = None,
    max_damping: Optional[float] = None,
    keep: float = 0.03,
    effort_weight: float = ...,
    blocking: Literal["single", "double"] = "single",
) -> Controller:
    """The full-order washout controller of Theorems 1/2 (Remark 1) by the methods of ``washout design``."""

def is_washout(k: StateSpace) -> bool:
    """Definitions 2/3: K(0) = 0 (continuous) or K(1) = 0 (discrete)."""

def diagnose(plant: StateSpace, k: StateSpace) -> Diagnostics: ...

class Assessment:
    """The verdict of an acceptance policy on a plant and a controller."""

    policy: str
    accepted: bool
    rejections: list[str]
    warnings: list[str]

def assess(
    plant: StateSpace,
    k: StateSpace,
    policy: Literal["numerical", "apply"] = "apply",
    *,
    washout: bool = True,
    keep: Optional[float] = None,
) -> Assessment:
    """The acceptance policy of ``washout design`` ("numerical") or of the experiment and console ("apply")."""

def identify(
    u: Union[_Array, None, list[tuple[_Array, _Array]]],
    y: Optional[_Array] = None,
    order: Optional[int] = None,
    past: Optional[int] = None,
    future: Optional[int] = None,
    dt: float = 1.0,
    method: Literal["ssarx", "cva", "moesp"] = "ssarx",
    *,
    feedthrough: Optional[bool] = None,
    focus: Literal["auto", "prediction", "simulation"] = "auto",
    refine: Literal["pem", "none"] = "pem",
    holdout: float = ...,
    ridge: float = 0.0,
    max_order: Optional[int] = None,
    lags: Optional[int] = None,
) -> Model:
    """SSARX (Section IV.A) with the automatic choices, refinement and validation of ``washout identify``."""

def compare(
    model: StateSpace,
    u: Union[_Array, list[tuple[_Array, _Array]]],
    y: Optional[_Array] = None,
    horizons: Optional[Sequence[int]] = None,
    lags: Optional[int] = None,
) -> Comparison:
    """Held-out validation (``washout compare``): K-step prediction and simulation fits, residual tests."""
