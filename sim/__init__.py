"""A numpy re-creation of SwarmLab, the drone swarm simulator (Soria, Schiano, Floreano)."""

__version__ = "0.1.0"
