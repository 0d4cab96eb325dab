"""Scenario files (TOML) found by name: ``swarmlab run paper_vasarhelyi``."""
