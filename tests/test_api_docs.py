"""The API documentation and the dashboard work offline: every asset comes from this server."""

import re

import pytest
from fastapi.testclient import TestClient

from server.api import create_app
from server.settings import Settings


@pytest.fixture
def client(tmp_path):
    with TestClient(create_app(Settings(db_path=tmp_path / "runs.sqlite3", workers=1))) as c:
        yield c


@pytest.mark.parametrize("page", ["/docs", "/redoc", "/"])
def test_every_asset_of_a_page_is_served_locally(client, page):
    html = client.get(page)
    assert html.status_code == 200
    assets = re.findall(r"""(?:src|href)\s*[=:]\s*["']([^"'#]+)["']""", html.text)
    assert assets, page
    for url in assets:
        assert not re.match(r"(https?:)?//", url), f"{page} loads {url} from elsewhere"
        path = url if url.startswith("/") else f"/{url}"
        assert client.get(path).status_code == 200, url


def test_the_dashboard_has_a_favicon(client):
    icon = client.get("/favicon.svg")
    assert icon.status_code == 200 and icon.text.lstrip().startswith("<svg")
