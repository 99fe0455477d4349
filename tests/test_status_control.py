"""The status server: reading is open on loopback, the one control (POST /stop) needs a token."""

from __future__ import annotations

import aiohttp

from rtvla.status.server import StatusServer


async def _serve(token: str | None):
    stops: list[str] = []
    server = StatusServer(lambda: {"health": "ok"}, "127.0.0.1", 0, stops.append, token)
    url = await server.start()
    return server, url, stops


async def test_stop_needs_the_configured_bearer_token():
    server, url, stops = await _serve("s3cret")
    try:
        async with aiohttp.ClientSession() as http:
            async with http.get(url + "/status") as r:
                assert r.status == 200 and (await r.json())["health"] == "ok"
            async with http.post(url + "/stop") as r:
                assert r.status == 401
            async with http.post(url + "/stop", headers={"Authorization": "Bearer nope"}) as r:
                assert r.status == 401
            assert stops == []
            async with http.post(url + "/stop", headers={"Authorization": "Bearer s3cret"}) as r:
                assert r.status == 200
        assert stops == ["http_stop"]
    finally:
        await server.stop()


async def test_without_a_token_there_is_no_http_control():
    server, url, stops = await _serve(None)
    try:
        headers = {"Authorization": "Bearer x"}
        async with (
            aiohttp.ClientSession() as http,
            http.post(url + "/stop", headers=headers) as r,
        ):
            assert r.status == 403 and "status.token" in (await r.json())["error"]
        assert stops == []
        assert url.startswith("http://127.0.0.1:")  # loopback by default
    finally:
        await server.stop()


def test_a_run_stops_over_http_with_its_reason(tmp_path):
    """A real-clock run with the status server on: POST /stop ends it with reason http_stop."""
    import threading
    import time
    import urllib.request

    from rtvla.runtime.agent import Agent
    from tests.helpers import make_config

    config = make_config(
        duration_s=30.0,
        clock={"kind": "real", "start_delay_s": 0.05},
        status={"enabled": True, "port": 0, "token": "t0k"},
    )
    agent = Agent(config, run_dir=tmp_path)
    results = []
    thread = threading.Thread(target=lambda: results.append(agent.run()))
    thread.start()
    deadline = time.monotonic() + 20
    while agent.status_url is None and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(0.5)
    req = urllib.request.Request(
        agent.status_url + "/stop", method="POST", headers={"Authorization": "Bearer t0k"}
    )
    assert urllib.request.urlopen(req, timeout=5).status == 200
    thread.join(timeout=20)
    assert results and results[0].stop_reason == "http_stop"
    assert results[0].summary["clock_time_s"] < 15
