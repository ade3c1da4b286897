"""orbit-env: a Gymnasium benchmark for thrust-bounded planar orbital maneuvers.

Built on Lee & Cochran, "Orbital Maneuvers via Feedback Linearization and Bang-Bang Control",
J. Guidance, Control, and Dynamics 20(1), 1997. Units in the physics: km, s, rad, km/s, km/s^2.

Importing the package registers the Gymnasium ids (``gym.make("orbit_env/PaperLEO-v0")``):

* ``orbit_env/OrbitTransfer-v0``: takes ``scenario=`` (an id of ``SCENARIOS``, a Scenario or a
  ScenarioFamily), default ``"paper-leo"``;
* one id per registered scenario: ``orbit_env/PaperLEO-v0``, ``orbit_env/PaperGEO-v0``,
  ``orbit_env/RandomLEO-v0``, ``orbit_env/RandomLEOLower-v0``, ``orbit_env/RandomMEO-v0`` (the
  families: a new draw at every reset).
"""

from gymnasium.envs.registration import register, registry

from orbit_env.constants import G0, MU_EARTH, R_EARTH
from orbit_env.dynamics import (
    control_matrix,
    equations_of_motion,
    feedback_linearizing_thrust,
    gravity_terms,
    propagate,
    state_derivative,
)
from orbit_env.errors import OrbitEnvInputError, ResetNeeded
from orbit_env.env import (
    OBSERVATION_NAMES,
    DecodedObservation,
    ObservationScale,
    OrbitTransferEnv,
    decode_observation,
    encode_observation,
)
from orbit_env.kepler import (
    OrbitalElements,
    cartesian_to_polar,
    circular_state,
    elements_from_polar,
    kepler_propagate,
    polar_from_elements,
    polar_to_cartesian,
)
from orbit_env.lambert import LambertBatchSolution, LambertError, LambertSolution, lambert, lambert_batch
from orbit_env.reference import ReferenceTrajectory, reference_for_scenario
from orbit_env.perturbations import PerturbationConfig, PerturbedOrbitTransferEnv
from orbit_env.scenarios import SCENARIOS, Scenario, ScenarioFamily, TerminalError, get_scenario
from orbit_env.vector import BatchedOrbitTransferEnv

__version__ = "0.1.0"

#: Gymnasium id of each registered scenario.
ENV_IDS: dict[str, str] = {
    "paper-leo": "orbit_env/PaperLEO-v0",
    "paper-geo": "orbit_env/PaperGEO-v0",
    "random-leo": "orbit_env/RandomLEO-v0",
    "random-leo-lower": "orbit_env/RandomLEOLower-v0",
    "random-meo": "orbit_env/RandomMEO-v0",
}

_ENTRY_POINT = "orbit_env.perturbations:orbit_transfer_env"
#: ``gym.make_vec(id, num_envs=N, vectorization_mode="vector_entry_point")`` builds the batched env.
_VECTOR_ENTRY_POINT = "orbit_env.vector:make_vector_env"
if "orbit_env/OrbitTransfer-v0" not in registry:
    register(id="orbit_env/OrbitTransfer-v0", entry_point=_ENTRY_POINT, vector_entry_point=_VECTOR_ENTRY_POINT)
    for _scenario_id, _env_id in ENV_IDS.items():
        register(id=_env_id, entry_point=_ENTRY_POINT, vector_entry_point=_VECTOR_ENTRY_POINT,
                 kwargs={"scenario": _scenario_id})

__all__ = [
    "ENV_IDS", "G0", "MU_EARTH", "R_EARTH", "SCENARIOS", "OBSERVATION_NAMES",
    "BatchedOrbitTransferEnv", "DecodedObservation", "LambertBatchSolution", "LambertError", "LambertSolution", "ObservationScale", "OrbitTransferEnv",
    "OrbitEnvInputError", "OrbitalElements", "PerturbationConfig", "PerturbedOrbitTransferEnv", "ReferenceTrajectory", "ResetNeeded", "Scenario", "ScenarioFamily",
    "TerminalError",
    "cartesian_to_polar", "circular_state", "control_matrix", "decode_observation",
    "elements_from_polar", "encode_observation", "equations_of_motion", "feedback_linearizing_thrust", "get_scenario", "gravity_terms",
    "kepler_propagate", "lambert", "lambert_batch", "polar_from_elements", "polar_to_cartesian", "propagate", "reference_for_scenario",
    "state_derivative",
]
