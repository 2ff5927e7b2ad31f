"""jaxchute: a differentiable JAX solver for the Bocquet-Errami-Lubensky model of granular
flow down an inclined plane (PRL 89, 184301, 2002).

jaxchute needs float64: call `jax.config.update("jax_enable_x64", True)` first (every entry
point raises a clear error otherwise). Call `jaxchute.enable_compilation_cache()` to keep
compiled programs on disk: a later process then loads them instead of compiling again.
Importing jaxchute starts JAX's CPU backend with one intra-op thread, faster for these
loops of small steps (`JAXCHUTE_ONE_RUNTIME_THREAD=0` leaves XLA's default; see `_runtime`).
"""

import importlib.metadata

from . import _runtime  # noqa: F401  (first: it starts JAX's backend, see `_runtime`)
from ._cache import enable_compilation_cache as enable_compilation_cache
from ._data import HstopData as HstopData
from ._data import load_hstop_csv as load_hstop_csv
from ._fit import DEFAULT_OPTIMIZER as DEFAULT_OPTIMIZER
from ._fit import FitResult as FitResult
from ._fit import fit as fit
from ._fit import levenberg_marquardt as levenberg_marquardt
from ._options import Options as Options
from ._params import Params as Params
from ._results import RESULTS as RESULTS
from ._results import messages as result_messages  # noqa: F401
from ._results import names as result_names  # noqa: F401
from ._scan import PhaseDiagram as PhaseDiagram
from ._scan import phase_diagram as phase_diagram
from ._sensitivity import Sensitivity as Sensitivity
from ._sensitivity import sensitivity as sensitivity
from ._states import FlowingStates as FlowingStates
from ._states import Profiles as Profiles
from ._states import Solution as Solution
from ._states import flowing_states as flowing_states
from ._states import profiles as profiles
from ._states import solve as solve
from ._threshold import ThickLayerLimit as ThickLayerLimit
from ._threshold import Threshold as Threshold
from ._threshold import h_stop as h_stop
from ._threshold import hstop_curve as hstop_curve
from ._threshold import theta_c as theta_c
from ._threshold import theta_inf as theta_inf
from ._threshold import theta_stop as theta_stop
from ._threshold_curve import ThresholdCurve as ThresholdCurve
from ._threshold_curve import threshold_curve as threshold_curve

try:
    __version__ = importlib.metadata.version("jaxchute")
except importlib.metadata.PackageNotFoundError:  # running from a source tree
    __version__ = "0.0.0"
