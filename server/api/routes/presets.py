"""``/api/presets``: the shipped scenarios."""

from __future__ import annotations

from functools import cache
from typing import Annotated, Any

from fastapi import APIRouter, HTTPException, Path

from server.api.errors import error_response
from server.api.schemas import PresetName, PresetPublic, PresetSummary
from sim.config import load_config, preset_names, read_preset

router = APIRouter(prefix="/api/presets", tags=["presets"])


@cache
def _preset(name: str) -> dict[str, Any]:
    config = load_config(name)
    return {
        "name": name,
        "title": config.title,
        "description": config.description,
        "algorithm": config.swarm.algorithm,
        "nb_agents": config.swarm.nb_agents,
        "end_time": config.sim.end_time,
        "data": read_preset(name),
        "config": config.model_dump(mode="json"),
    }


@router.get("", response_model=list[PresetSummary])
def list_presets() -> list[dict[str, Any]]:
    """Every shipped preset with its title, algorithm, swarm size and duration."""
    return [_preset(name) for name in preset_names()]


@router.get(
    "/{name}",
    response_model=PresetPublic,
    responses={404: error_response("No shipped preset of this name")},
)
def get_preset(
    name: Annotated[PresetName, Path(description="One of GET /api/presets")],
) -> dict[str, Any]:
    """A preset's file content and the full configuration it resolves to."""
    if name not in preset_names():
        raise HTTPException(404, f"no preset {name!r}; known: {', '.join(preset_names())}")
    return _preset(name)
