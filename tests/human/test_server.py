from __future__ import annotations

import numpy as np
import pytest
from fastapi.testclient import TestClient

from pbrl_gym.human import LabelQueue
from pbrl_gym.human.server import create_app
from pbrl_gym.human.video import encode_mp4

TOKEN = "test-token-0123456789"


@pytest.fixture
def setup(tmp_path):
    queue = LabelQueue(tmp_path / "q.sqlite")
    keys = queue.add_pairs(1, [b"x", b"y"], [{"steps": 4, "fps": 20}] * 2)
    for k in keys:
        for side in (0, 1):
            encode_mp4(np.full((4, 16, 16, 3), 80 * side, np.uint8), tmp_path / f"{k}_{side}.mp4")
        queue.set_ready(k)
    client = TestClient(create_app(queue, tmp_path, TOKEN, max_body=512))
    client.headers["X-Token"] = TOKEN
    yield client, queue, keys
    queue.close()


def _label(client, key, choice="left", annotator="ana", nonce="nonce-0001", **extra):
    body = {"pair": key, "choice": choice, "annotator": annotator, "nonce": nonce} | extra
    return client.post("/api/label", json=body)


def test_page_needs_the_token_and_sets_a_cookie(setup):
    client, _, _ = setup
    anonymous = TestClient(client.app)
    assert anonymous.get("/").status_code == 403
    assert anonymous.get("/?token=wrong").status_code == 403
    r = anonymous.get(f"/?token={TOKEN}")
    assert r.status_code == 200 and "Which clip is better?" in r.text
    # The cookie now authorises the API and a reload without the token.
    assert anonymous.get("/api/progress").status_code == 200
    assert anonymous.get("/").status_code == 200
    r = TestClient(client.app).get("/api/next", params={"annotator": "ana"})
    assert r.status_code == 401 and "missing or wrong token" in r.json()["error"]


def test_label_flow_commits_before_answering(setup):
    client, queue, keys = setup
    r = client.get("/api/next", params={"annotator": "ana"}).json()
    assert r["pair"]["key"] == keys[0]
    assert r["pair"]["videos"] == [f"/clips/{keys[0]}/0", f"/clips/{keys[0]}/1"]
    clip = client.get(r["pair"]["videos"][1])
    assert clip.status_code == 200 and clip.headers["content-type"] == "video/mp4"
    r = _label(client, keys[0], "right")
    assert r.status_code == 200 and r.json()["saved"]["label"] == 1.0
    assert queue.answered() == {keys[0]: (1.0, "ana", "right")}
    assert r.json()["progress"]["mine"] == 1
    r = client.post("/api/undo", json={"annotator": "ana", "nonce": "nonce-0002"})
    assert r.status_code == 200 and queue.answers() == []


@pytest.mark.parametrize(
    ("body", "status", "message"),
    [
        ({"choice": "better"}, 422, "choice: Input should be 'left', 'right', 'equal' or 'skip'"),
        ({"pair": "0" * 32}, 404, "no pair '0+' is waiting"),
        ({"pair": "../../etc/passwd"}, 422, "pair: String should match pattern"),
        ({"annotator": "<script>"}, 422, "annotator: String should match pattern"),
        ({"nonce": "x"}, 422, "nonce: String should match pattern"),
        ({"admin": True}, 422, "admin: Extra inputs are not permitted"),
        ({"note": "x" * 600}, 413, "at most 512 allowed"),
    ],
)
def test_bad_requests_get_4xx_and_change_nothing(setup, body, status, message):
    client, queue, keys = setup
    client.get("/api/next", params={"annotator": "ana"})
    payload = {"pair": keys[0], "choice": "left", "annotator": "ana", "nonce": "nonce-0001"}
    r = client.post("/api/label", json=payload | body)
    assert r.status_code == status
    assert message.split("+")[0] in r.json()["error"]
    assert queue.answers() == []


def test_replayed_request_and_someone_elses_pair_are_conflicts(setup):
    client, queue, keys = setup
    client.get("/api/next", params={"annotator": "ana"})
    assert _label(client, keys[0], nonce="nonce-0001").status_code == 200
    r = _label(client, keys[0], nonce="nonce-0001")
    assert r.status_code == 409 and "replayed request" in r.json()["error"]
    r = _label(client, keys[0], annotator="bo", nonce="nonce-0002")
    assert r.status_code == 409 and "already labelled by ana" in r.json()["error"]
    r = client.post("/api/undo", json={"annotator": "bo", "nonce": "nonce-0003"})
    assert r.status_code == 409 and "no label to undo" in r.json()["error"]
    assert len(queue.answers()) == 1


def test_paths_outside_the_served_files_are_404(setup):
    client, _, keys = setup
    for path in ("/static/../queue.py", "/static/%2e%2e/queue.py", "/static/nope.js",
                 f"/clips/{keys[0]}/2", "/clips/..%2Fq.sqlite/0", "/q.sqlite"):  # fmt: skip
        r = client.get(path)
        assert 400 <= r.status_code < 500, path
    assert client.get("/static/app.js").status_code == 200


def test_chunked_body_is_refused(setup):
    client, queue, _ = setup

    def chunks():
        yield b'{"annotator": "ana", '
        yield b'"nonce": "nonce-0001"}'

    r = client.post("/api/undo", content=chunks(), headers={"Content-Type": "application/json"})
    assert r.status_code == 411 and "Content-Length" in r.json()["error"]


def test_a_negative_content_length_is_a_bad_request(setup):
    client, queue, _ = setup
    r = client.post("/api/undo", content=b"{}", headers={"Content-Length": "-1",
                    "Content-Type": "application/json"})  # fmt: skip
    assert r.status_code == 400 and "is not a number of bytes" in r.json()["error"]


def test_an_empty_token_is_refused(tmp_path):
    from pbrl_gym.errors import ConfigError

    with pytest.raises(ConfigError, match="expected a non-empty secret token"):
        create_app(LabelQueue(tmp_path / "q.sqlite"), tmp_path, "")


def test_two_pages_on_one_host_keep_their_own_cookies(tmp_path):
    """Cookies ignore ports: a browser that opens a second labelling page must stay signed in
    on the first one."""
    import httpx

    from pbrl_gym.human.runner import LabelServer

    servers = []
    for name in "ab":
        q = LabelQueue(tmp_path / f"{name}.sqlite")
        [key] = q.add_pairs(1, [b"x"], [{}])
        q.set_ready(key)
        servers.append((LabelServer(q, tmp_path).start(), key, q))
    (a, key_a, _), (b, _, _) = servers
    try:
        with httpx.Client() as browser:  # one cookie jar, as a browser has
            assert browser.get(a.url).status_code == 200
            assert browser.get(b.url).status_code == 200
            base = f"http://127.0.0.1:{a.port}"
            body = {"pair": key_a, "choice": "left", "annotator": "ana", "nonce": "nonce-0001"}
            assert browser.get(base + "/api/next", params={"annotator": "ana"}).status_code == 200
            assert browser.post(base + "/api/label", json=body).status_code == 200
            assert browser.get(base + "/").status_code == 200  # a reload without ?token
    finally:
        for server, _, q in servers:
            server.stop()
            q.close()


@pytest.mark.parametrize(
    ("path", "content"),
    [
        ("/api/label", b"{"),  # not JSON
        ("/api/label", b'{"pair": 1, "probe": true}'),  # wrong fields
        ("/api/undo", b"x" * 600),  # over max_body
    ],
)
def test_a_request_without_the_token_gets_401_before_its_body_is_read(setup, path, content):
    client, queue, _ = setup
    anonymous = TestClient(client.app)
    r = anonymous.post(path, content=content, headers={"Content-Type": "application/json"})
    assert r.status_code == 401
    assert r.json()["error"] == (f"{path}: missing or wrong token; open the URL with "
                                 "?token=... that pbrl-gym printed")  # fmt: skip
    assert anonymous.get("/clips/" + "0" * 32 + "/0").status_code == 401
    assert queue.answers() == []


def test_invalid_json_is_named_by_its_character_position(setup):
    client, queue, _ = setup
    r = client.post("/api/label", content=b'{"pair": ', headers={"Content-Type":
                    "application/json"})  # fmt: skip
    assert r.status_code == 422
    error = r.json()["error"]
    assert error.startswith("invalid request to /api/label: body: invalid JSON at character 9")
    assert queue.answers() == []
