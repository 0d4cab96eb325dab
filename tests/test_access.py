"""The access model (server.access) and the API's side of it: roles, hosts, origins, forms."""

import argparse

import pytest
from fastapi.testclient import TestClient

from server.access import AccessPolicy, Credentials, host_name, is_loopback
from server.api import create_app
from server.serve import access_banner, settings_from_args
from server.settings import Settings

TOKEN = "presenter-secret"
CODE = "ABC234"


def test_loopback_with_no_token_makes_everyone_the_presenter():
    policy = AccessPolicy.open_local()
    assert policy.decide(Credentials()).role == "presenter"


@pytest.mark.parametrize(
    ("audience", "credentials", "role", "status"),
    [
        ("anyone", Credentials(), "audience", 200),
        ("anyone", Credentials(token=TOKEN), "presenter", 200),
        ("anyone", Credentials(token="guess"), None, 403),
        ("code", Credentials(), None, 401),
        ("code", Credentials(join=CODE), "audience", 200),
        ("code", Credentials(join=CODE.lower()), "audience", 200),
        ("code", Credentials(join="ZZZZZZ"), None, 403),
        ("nobody", Credentials(join=CODE), None, 401),
        ("nobody", Credentials(token=TOKEN), "presenter", 200),
    ],
)
def test_roles_follow_the_token_and_the_join_code(audience, credentials, role, status):
    policy = AccessPolicy(token=TOKEN, audience=audience, join_code=CODE)
    decision = policy.decide(credentials)
    assert (decision.role, decision.status) == (role, status)


def test_credentials_come_from_bearer_cookie_or_query():
    assert Credentials.from_request({"authorization": "Bearer abc"}, {}).token == "abc"
    cookies = {"cookie": "other=1; swarmlab_token=t0k; swarmlab_join=J01N"}
    assert Credentials.from_request(cookies, {}) == Credentials(token="t0k", join="J01N")
    assert Credentials.from_request({}, {"token": "q", "join": "c"}) == Credentials("q", "c")
    assert Credentials.from_request({"cookie": "bad\x00cookie"}, {}) == Credentials()
    assert Credentials.from_request({}, {"join": " k7qx2m "}).join == "k7qx2m"  # typed, spaced


def test_hosts_accept_loopback_ip_literals_and_listed_names_only():
    policy = AccessPolicy(token=TOKEN, hosts=frozenset({"teacher.local"}))
    for host in ("127.0.0.1:8000", "localhost:8080", "[::1]:8000", "192.168.1.20:8080"):
        assert policy.host_allowed(host), host
    assert policy.host_allowed("Teacher.local:8080")
    assert not policy.host_allowed("evil.example:8000")  # DNS rebinding
    assert host_name("[::1]:80") == "::1"


def test_origin_must_be_the_server_itself():
    policy = AccessPolicy.open_local()
    assert policy.origin_allowed(None, "127.0.0.1:8000")
    assert policy.origin_allowed("http://127.0.0.1:8000", "127.0.0.1:8000")
    assert not policy.origin_allowed("http://evil.example", "127.0.0.1:8000")
    assert not policy.origin_allowed("http://127.0.0.1:9999", "127.0.0.1:8000")
    assert policy.origin_allowed("http://x:3000", "127.0.0.1:8000", ["http://x:3000"])


def test_an_exposed_server_is_never_open(tmp_path):
    exposed = Settings(host="0.0.0.0", db_path=tmp_path / "runs.sqlite3")
    with pytest.raises(ValueError, match="needs a token"):
        AccessPolicy.from_settings(exposed)
    with pytest.raises(ValueError, match="needs a token"):
        create_app(exposed)
    assert is_loopback("127.0.0.2") and not is_loopback("0.0.0.0")


def serve_args(**given):
    base = {"host": None, "viewer_port": None, "api_port": None, "token": None}
    return argparse.Namespace(**{**base, "audience": None, "join_code": None, **given})


def test_serve_generates_a_token_and_a_join_code_when_exposed(monkeypatch):
    monkeypatch.delenv("SWARMLAB_API_TOKEN", raising=False)
    settings = settings_from_args(serve_args(host="0.0.0.0"))
    policy = AccessPolicy.from_settings(settings)
    assert policy.token and len(policy.token) >= 24
    assert policy.audience == "code" and len(policy.join_code) == 6
    banner = access_banner(settings, policy, 8080)
    assert f"/?token={policy.token}" in banner
    assert f":8000/docs?token={policy.token}" in banner  # the docs are the presenter's too
    assert f"/?join={policy.join_code}" in banner
    assert f"Join code: {policy.join_code}" in banner
    local = settings_from_args(serve_args())
    assert local.api_token is None and AccessPolicy.from_settings(local).open
    given = settings_from_args(serve_args(host="0.0.0.0", token="mine", audience="anyone"))
    assert given.api_token.get_secret_value() == "mine" and given.join_code is None


@pytest.fixture
def protected(tmp_path):
    """A client of an API with a token in force, an audience by join code."""
    settings = Settings(
        db_path=tmp_path / "runs.sqlite3",
        api_token=TOKEN,
        audience="code",
        join_code=CODE,
        workers=1,
    )
    with TestClient(create_app(settings)) as client:
        yield client


PRESENTER = {"Authorization": f"Bearer {TOKEN}"}
AUDIENCE = {"Cookie": f"swarmlab_join={CODE}"}


def test_reads_need_a_credential_when_a_token_is_in_force(protected):
    assert protected.get("/api/health").status_code == 200
    assert protected.get("/").status_code == 200  # the dashboard's static files
    assert protected.get("/api/runs").status_code == 401
    assert protected.get("/api/runs", headers={"Cookie": "swarmlab_join=WRONG1"}).status_code == 403
    assert protected.get("/api/runs", headers=AUDIENCE).status_code == 200
    assert protected.get("/api/runs", headers=PRESENTER).status_code == 200


def test_the_audience_reads_published_runs_and_writes_nothing(protected):
    body = {"preset": "swarmlab_default", "overrides": {"sim.end_time": 0.5}}
    assert protected.post("/api/runs", json=body, headers=AUDIENCE).status_code == 403
    created = protected.post("/api/runs", json=body, headers=PRESENTER)
    assert created.status_code == 202
    run = created.json()["id"]
    assert protected.get(f"/api/runs/{run}", headers=AUDIENCE).status_code == 200
    assert protected.get("/api/presets", headers=AUDIENCE).status_code == 403
    assert protected.get(f"/api/runs/{run}/trajectory", headers=AUDIENCE).status_code == 403
    assert protected.delete(f"/api/runs/{run}", headers=AUDIENCE).status_code == 403


def test_a_page_url_token_becomes_a_cookie(protected):
    answer = protected.get("/?token=" + TOKEN + "&x=1", follow_redirects=False)
    assert answer.status_code == 303
    assert answer.headers["location"] == "/?x=1"
    assert "HttpOnly" in answer.headers["set-cookie"]
    assert protected.get("/api/presets").status_code == 200  # the client kept the cookie
    assert protected.get("/?token=guess", follow_redirects=False).status_code == 403


@pytest.fixture
def local(tmp_path):
    """A client of a loopback API with no token (the single local user is the presenter)."""
    settings = Settings(db_path=tmp_path / "runs.sqlite3", workers=1)
    with TestClient(create_app(settings)) as client:
        yield client


def test_cross_site_writes_are_refused_even_without_a_token(local):
    form = {"Content-Type": "application/x-www-form-urlencoded"}
    assert local.post("/api/runs", content=b"preset=classroom", headers=form).status_code == 415
    text = {"Content-Type": "text/plain"}
    assert local.post("/api/runs", content=b"{}", headers=text).status_code == 415
    evil = {"Origin": "http://evil.example"}
    body = {"preset": "swarmlab_default"}
    assert local.post("/api/runs", json=body, headers=evil).status_code == 403
    assert local.get("/api/health", headers={"Host": "evil.example"}).status_code == 400
    own = {"Origin": "http://testserver"}
    assert local.post("/api/runs", json=body, headers=own).status_code == 202


def test_the_caller_learns_its_role(protected, local):
    assert protected.get("/api/access").json() == {
        "role": None,
        "audience": "code",
        "open": False,
        "reason": "a join code is needed: open the link the presenter shows",
    }
    assert protected.get("/api/access", headers=AUDIENCE).json()["role"] == "audience"
    assert protected.get("/api/access", headers=PRESENTER).json()["role"] == "presenter"
    assert local.get("/api/access").json()["role"] == "presenter"
