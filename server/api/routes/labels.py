"""``/api/labels``: the configuration in words, as the viewer shows it (public)."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter
from pydantic import BaseModel, Field

from server.labels import OPTION_WORDS, key_labels

router = APIRouter(prefix="/api", tags=["health"])


class KeyLabel(BaseModel):
    """A config key for a person."""

    title: str = Field(description="What the key sets, in words: 'Reference speed'")
    unit: str = Field(description="Its unit, '' for none: 'm/s'")


class Labels(BaseModel):
    """The words the dashboard shows for the configuration."""

    keys: dict[str, KeyLabel] = Field(description="Every dotted config key's title and unit")
    words: dict[str, str] = Field(
        description="Choice values in words ('olfati_saber': 'Olfati-Saber'); a value not "
        "listed is humanised (underscores as spaces, first letter capital)"
    )


@router.get("/labels", response_model=Labels)
def labels() -> dict[str, Any]:
    """Each dotted config key's title and unit, and choice values in words: the words of the
    viewer's panels, for the dashboard (no credential needed)."""
    keys = {key: {"title": label.title, "unit": label.unit} for key, label in key_labels().items()}
    return {"keys": keys, "words": OPTION_WORDS}
