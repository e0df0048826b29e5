"""washout: washout controllers for operator-support control.

Feedback controllers with a steady-state blocking zero, K(0) = 0 in continuous time and
K(1) = 0 in discrete time (Definitions 2 and 3 of Takimoto and Yamamoto, "Washout Control for
Manual Operations", IEEE TCST 2008), so that the support input vanishes at steady state and
the operator never fights a bias (eq. 7); their design from a state-feedback gain F and an
observer gain L (Theorems 1 and 2, Remark 1); closed-loop subspace identification (SSARX,
Section IV.A) of the manual control system; the real-time runtime; and the paper's Section V
inverted pendulum with a simulated operator.

The same core as the ``washout`` command line: the same model files, design methods,
acceptance policy and messages. Bad input raises :class:`InputError` (a ``ValueError``), a
refusal of the mathematics :class:`NumericalError` (an ``ArithmeticError``).
"""

import os

from ._washout import (
    EFFORT_WEIGHT,
    Assessment,
    Comparison,
    Controller,
    Diagnostics,
    H2Report,
    H2Start,
    IdentificationReport,
    InputError,
    ManualControlSystem,
    Model,
    NumericalError,
    Runtime,
    StateSpace,
    Status,
    assess,
    compare,
    design,
    diagnose,
    identify,
    is_washout,
)

__all__ = [
    "EFFORT_WEIGHT",
    "Assessment",
    "Comparison",
    "Controller",
    "Diagnostics",
    "H2Report",
    "H2Start",
    "IdentificationReport",
    "InputError",
    "ManualControlSystem",
    "Model",
    "NumericalError",
    "Runtime",
    "StateSpace",
    "Status",
    "assess",
    "compare",
    "design",
    "diagnose",
    "identify",
    "is_washout",
    "load",
]

try:
    from importlib.metadata import version as _version

    __version__ = _version("washout")
except Exception:  # not installed as a distribution (e.g. a source tree on sys.path)
    __version__ = "unknown"


def load(path: "str | os.PathLike[str]") -> "StateSpace":
    """Reads a model or controller file (the JSON the command line writes).

    Returns a :class:`Controller` when the file holds F and L, a :class:`Model` when it holds
    the innovation gain ``k``, else a :class:`StateSpace`.
    """
    return StateSpace.load(path)
