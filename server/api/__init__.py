"""The REST API and dashboard server (FastAPI): ``create_app(settings, live=...)``."""

from server.api.app import create_app

__all__ = ["create_app"]
