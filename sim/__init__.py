"""A numpy re-creation of SwarmLab, the drone swarm simulator (Soria, Schiano, Floreano)."""

__version__ = "0.1.0"

from sim.config import Config, ConfigError, load_config
from sim.record import RunRecord
from sim.simulation import Simulation, SimulationDiverged, run_config

__all__ = [
    "Config",
    "ConfigError",
    "RunRecord",
    "Simulation",
    "SimulationDiverged",
    "__version__",
    "load_config",
    "run_config",
]
