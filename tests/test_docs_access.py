"""The API's documentation (/docs, /redoc, /openapi.json) is the presenter's on a guarded
server, open on a loopback server without a token (README, "Who may do what")."""

import pytest
from fastapi.testclient import TestClient

from server.access import JOIN_COOKIE, TOKEN_COOKIE
from server.api import create_app
from server.settings import Settings

TOKEN = "presenter-secret"
JOIN_CODE = "K7QX2M"
DOCUMENTATION = ["/docs", "/redoc", "/openapi.json", "/docs/oauth2-redirect"]


@pytest.fixture
def exposed(tmp_path):
    """A client of a server exposed to the network, its audience admitted by the join code."""
    settings = Settings(
        db_path=tmp_path / "runs.sqlite3",
        workers=1,
        host="0.0.0.0",
        api_token=TOKEN,
        audience="code",
        join_code=JOIN_CODE,
    )
    with TestClient(create_app(settings)) as client:
        yield client


@pytest.mark.parametrize("path", DOCUMENTATION)
def test_the_documentation_is_open_on_loopback_without_a_token(tmp_path, path):
    with TestClient(create_app(Settings(db_path=tmp_path / "runs.sqlite3", workers=1))) as c:
        assert c.get(path).status_code == 200


@pytest.mark.parametrize("path", DOCUMENTATION)
def test_the_documentation_needs_the_presenters_credential_when_exposed(exposed, path):
    nobody = exposed.get(path)
    assert nobody.status_code == 401 and nobody.headers["www-authenticate"] == "Bearer"
    wrong = exposed.get(path, headers={"Authorization": "Bearer nope"})
    assert wrong.status_code == 403 and wrong.json()["detail"] == "wrong token"
    exposed.cookies.set(JOIN_COOKIE, JOIN_CODE)
    audience = exposed.get(path)
    assert audience.status_code == 403 and "needs the token" in audience.json()["detail"]
    exposed.cookies.clear()
    assert exposed.get(path, headers={"Authorization": f"Bearer {TOKEN}"}).status_code == 200
    exposed.cookies.set(TOKEN_COOKIE, TOKEN)
    assert exposed.get(path).status_code == 200


def test_the_documentation_link_with_the_token_sets_the_cookie(exposed):
    traded = exposed.get(f"/docs?token={TOKEN}", follow_redirects=False)
    assert traded.status_code == 303 and traded.headers["location"] == "/docs"
    assert exposed.get("/docs").status_code == 200  # the cookie it set
    assert exposed.get("/openapi.json").json()["info"]["title"] == "SwarmLab API"


def test_the_health_check_and_the_dashboard_stay_open_when_exposed(exposed):
    assert exposed.get("/api/health").status_code == 200
    assert exposed.get("/").status_code == 200
