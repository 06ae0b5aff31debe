"""The monitoring service over real HTTP: a uvicorn server on 127.0.0.1 (free port) and an httpx client."""

from __future__ import annotations

import base64
import io
import json
import struct
import threading
import time
import zlib
from concurrent.futures import ThreadPoolExecutor

import httpx
import numpy as np
import pytest
from PIL import Image

from conditionnet.datasets.format import PRECONDITION, UNSATISFIED
from conditionnet.serve import ServeLimits, create_app

TASK = ["pick up bottle", "pour juice into cup"]


def png_b64(img: np.ndarray) -> str:
    buf = io.BytesIO()
    Image.fromarray(img).save(buf, format="PNG")
    return base64.b64encode(buf.getvalue()).decode()


def grey(level: int, h: int = 16, w: int = 16) -> np.ndarray:
    return np.full((h, w, 3), level, np.uint8)


class ColourModel:
    """Dark frames: every action unsatisfied; bright frames: precondition. `delay` makes it slow."""

    def __init__(self, delay: float = 0.0):
        self.delay, self.calls = delay, 0

    def predict(self, images, actions):
        self.calls += 1
        time.sleep(self.delay)
        out = np.full((len(images), len(actions), 3), 0.05, np.float32)
        for i, im in enumerate(images):
            out[i, :, PRECONDITION if np.asarray(im).mean() >= 128 else UNSATISFIED] = 0.9
        return out


class Server:
    """uvicorn in a thread on 127.0.0.1, port chosen by the OS."""

    def __init__(self, app):
        import uvicorn

        self.server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=0, log_level="warning"))
        self.thread = threading.Thread(target=self.server.run, daemon=True)

    def __enter__(self) -> str:
        self.thread.start()
        deadline = time.monotonic() + 20
        while not self.server.started:
            assert time.monotonic() < deadline and self.thread.is_alive(), "server did not start"
            time.sleep(0.02)
        host, port = self.server.servers[0].sockets[0].getsockname()[:2]
        assert host == "127.0.0.1"
        return f"http://{host}:{port}"

    def __exit__(self, *exc) -> None:
        self.server.should_exit = True
        self.thread.join(10)


LIMITS = ServeLimits(max_body_bytes=256 * 1024, max_pixels=512 * 512, max_images=4, max_streams=4, max_waiting=1)


@pytest.fixture(scope="module")
def colour_server():
    with Server(create_app(ColourModel(), LIMITS, name="colour")) as url:
        yield url


@pytest.fixture(scope="module")
def tiny_predictor(tmp_path_factory):
    import torch

    from conditionnet.prediction import Predictor
    from conditionnet.runs.config import load_config
    from conditionnet.testing import TINY_MODEL, HashTextEncoder, PatchColorEncoder, write_toy_dataset
    from conditionnet.training.loop import train

    torch.set_num_threads(1)
    root = tmp_path_factory.mktemp("serve")
    data = write_toy_dataset(root / "toy", episodes=4)
    overrides = [
        *TINY_MODEL,
        "progress=false",
        "num_threads=1",
        "optim.epochs=1",
    ]
    train(load_config(None, overrides), data, root / "run")
    pred = Predictor.from_run(root / "run", HashTextEncoder(32), PatchColorEncoder(32, grid=4), amp="fp32")
    return root / "run", pred


def test_healthz_and_openapi(colour_server):
    h = httpx.get(f"{colour_server}/healthz").json()
    assert h["status"] == "ok" and h["model"] == "colour" and h["limits"]["max_images"] == 4
    spec = httpx.get(f"{colour_server}/openapi.json").json()
    assert {"/v1/conditions", "/v1/streams", "/v1/streams/{stream_id}/frames", "/healthz"} <= set(spec["paths"])
    assert httpx.get(f"{colour_server}/docs").status_code == 200


def test_conditions_with_the_tiny_model_match_the_predictor(tiny_predictor):
    _, pred = tiny_predictor
    rng = np.random.default_rng(0)
    a, b = rng.integers(0, 256, (40, 56, 3), dtype=np.uint8), rng.integers(0, 256, (32, 32, 3), dtype=np.uint8)
    raw = {"encoding": "rgb8", "width": 32, "height": 32, "data": base64.b64encode(b.tobytes()).decode()}
    with Server(create_app(pred, name="tiny")) as url:
        r = httpx.post(f"{url}/v1/conditions", json={"images": [png_b64(a), raw], "actions": TASK})
        assert r.status_code == 200, r.text
        body = r.json()
        # a stream on the real model: every action gets probabilities, the event names the running action
        sid = httpx.post(f"{url}/v1/streams", json={"actions": TASK}).json()["stream"]
        f = httpx.post(f"{url}/v1/streams/{sid}/frames", json={"image": png_b64(a), "action": TASK[0], "phase": "pre"})
    assert body["classes"] == ["precondition", "effect", "unsatisfied"]
    for i, img in enumerate((a, b)):
        want = pred.predict(img, TASK)[0]
        got = np.array([[body["results"][i]["probs"][act][c] for c in body["classes"]] for act in TASK])
        np.testing.assert_allclose(got, want, atol=1e-5)
    event = f.json()["event"]
    assert f.json()["status"] == "evaluated" and event["action"] == TASK[0] and set(event["probs"]) == set(TASK)


def test_stream_applies_the_streak_rule_server_side(colour_server):
    r = httpx.post(f"{colour_server}/v1/streams", json={"actions": TASK, "window": 3})
    assert r.status_code == 201
    sid = r.json()["stream"]
    frames = [httpx.post(f"{colour_server}/v1/streams/{sid}/frames", json={"image": png_b64(grey(230))}).json()]
    assert frames[0]["event"]["feasible"] == TASK  # nothing runs, both preconditions seen
    for _ in range(3):  # the bottle is gone while approaching it
        body = {"image": png_b64(grey(10)), "action": TASK[0], "phase": "pre"}
        frames.append(httpx.post(f"{colour_server}/v1/streams/{sid}/frames", json=body).json())
    assert [len(f["event"]["anomalies"]) for f in frames] == [0, 0, 0, 1]
    anomaly = frames[-1]["event"]["anomalies"][0]
    assert anomaly["kind"] == "precondition violated" and anomaly["frame"] == 3 and anomaly["action"] == TASK[0]
    state = httpx.get(f"{colour_server}/v1/streams/{sid}").json()
    assert state["blocked"] == [TASK[0]] and state["frames_judged"] == 4
    assert httpx.delete(f"{colour_server}/v1/streams/{sid}").status_code == 204
    assert httpx.get(f"{colour_server}/v1/streams/{sid}").status_code == 404


class GatedModel(ColourModel):
    """Each inference waits for `gate`: a test holds the model busy for exactly as long as it needs."""

    def __init__(self):
        super().__init__()
        self.gate = threading.Event()

    def predict(self, images, actions):
        assert self.gate.wait(20), "the test never opened the gate"
        return super().predict(images, actions)


def wait_until(url: str, condition, what: str, timeout: float = 20.0) -> dict:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        health = httpx.get(f"{url}/healthz").json()
        if condition(health):
            return health
        time.sleep(0.01)
    raise AssertionError(f"timed out waiting until {what}: {health}")


def test_newest_frame_rule_drops_overtaken_and_late_frames():
    model = GatedModel()
    with Server(create_app(model, LIMITS)) as url, ThreadPoolExecutor(3) as pool:
        sid = httpx.post(f"{url}/v1/streams", json={"actions": TASK}).json()["stream"]

        def send(i: int):
            body = {"image": png_b64(grey(200)), "action": TASK[0], "phase": "pre", "frame": i}
            return httpx.post(f"{url}/v1/streams/{sid}/frames", json=body, timeout=30).json()

        first = pool.submit(send, 0)
        wait_until(url, lambda h: h["busy"], "frame 0 is being evaluated")
        second = pool.submit(send, 1)
        wait_until(url, lambda h: h["waiting"] == 1, "frame 1 waits")
        third = pool.submit(send, 2)
        wait_until(url, lambda h: h["dropped"] == 1, "frame 2 overtook frame 1")
        model.gate.set()
        answers = [first.result(), second.result(), third.result()]
        late = httpx.post(f"{url}/v1/streams/{sid}/frames", json={"image": png_b64(grey(200)), "frame": 1}).json()

        model.gate.clear()

        def ask():
            return httpx.post(f"{url}/v1/conditions", json={"images": [png_b64(grey(9))], "actions": TASK}, timeout=30)

        running = pool.submit(ask)
        wait_until(url, lambda h: h["busy"], "a request is being evaluated")
        queued = pool.submit(ask)
        wait_until(url, lambda h: h["waiting"] == 1, "a second request waits")
        refused = ask()  # one running, one waiting (max_waiting=1): no slot left
        model.gate.set()
        codes = [running.result().status_code, queued.result().status_code, refused.status_code]
        health = httpx.get(f"{url}/healthz").json()
    assert [a["status"] for a in answers] == ["evaluated", "dropped", "evaluated"]
    assert "superseded" in answers[1]["reason"] and late["status"] == "dropped" and "late" in late["reason"]
    assert codes == [200, 200, 429]
    assert health["dropped"] >= 1 and health["refused"] == 1 and model.calls == 4


def _png_claiming(width: int, height: int) -> str:
    """A valid tiny PNG whose header says width x height (a decompression bomb's shape)."""
    buf = io.BytesIO()
    Image.fromarray(grey(1, 2, 2)).save(buf, format="PNG")
    data = bytearray(buf.getvalue())
    ihdr = struct.pack(">II", width, height) + bytes(data[24:29])
    data[16:29] = ihdr
    data[29:33] = struct.pack(">I", zlib.crc32(b"IHDR" + ihdr) & 0xFFFFFFFF)
    return base64.b64encode(bytes(data)).decode()


def _malformed(sid: str) -> list[tuple[str, str, object]]:
    """(method, path, body) triples: a body that is bytes/str goes raw, anything else as JSON."""
    ok_img = png_b64(grey(100))
    frames, cond, streams = f"/v1/streams/{sid}/frames", "/v1/conditions", "/v1/streams"
    bad_json = [b"", b"{", b"not json", b"[1, 2", b'{"images": [', b"\xff\xfe\x00", b"null", b"[]", b"42", b'"x"']
    cases = [("POST", p, b) for p in (cond, streams, frames) for b in bad_json]
    wrong_types = [
        {"images": 5, "actions": TASK},
        {"images": [5], "actions": TASK},
        {"images": [ok_img], "actions": "pick up bottle"},
        {"images": [ok_img], "actions": [1, 2]},
        {"images": [ok_img]},
        {"actions": TASK},
        {"images": [], "actions": TASK},
        {"images": [ok_img], "actions": []},
        {"images": [ok_img], "actions": ["   "]},
        {"images": [ok_img], "actions": ["x" * 500]},
        {"images": [ok_img], "actions": TASK, "extra": 1},
        {"images": [ok_img] * 5, "actions": TASK},  # too many images
        {"images": [ok_img], "actions": [f"action {i}" for i in range(40)]},  # too many actions
        {"images": [{"width": 2, "height": 2}], "actions": TASK},
        {"images": [{"encoding": "rgb8", "width": "2", "height": 2, "data": ""}], "actions": TASK},
        {"images": [{"encoding": "yuv", "width": 2, "height": 2, "data": "AAAA"}], "actions": TASK},
        {"images": [{"encoding": "rgb8", "width": 2, "height": 2, "data": "AAAA"}], "actions": TASK},  # 3 != 12 bytes
        {"images": [{"encoding": "rgb8", "width": 0, "height": 2, "data": ""}], "actions": TASK},
        {"images": [{"encoding": "rgb8", "width": -4, "height": 2, "data": ""}], "actions": TASK},
        {"images": [{"encoding": "rgb8", "width": 100000, "height": 100000, "data": ""}], "actions": TASK},
        {"images": [{"encoding": "mono8", "width": 1, "height": 200, "data": "AA" * 100}], "actions": TASK},  # a strip
    ]
    cases += [("POST", cond, b) for b in wrong_types]
    undecodable = [
        "!!!not base64!!!",
        "",
        base64.b64encode(b"GIF89a not really").decode(),
        base64.b64encode(np.random.default_rng(0).bytes(300)).decode(),
        ok_img[: len(ok_img) // 2 // 4 * 4],  # a truncated PNG
        _png_claiming(100000, 100000),  # a decompression bomb's header
        _png_claiming(600, 600),  # over max_pixels
        _png_claiming(1, 5000),  # a 1-pixel strip: 224 x 1.1 M after the backbone's resize
        "data:image/png,notbase64",
        "data:image/png;base64,%%%%",
        base64.b64encode(b"\x89PNG\r\n\x1a\n" + b"\x00" * 40).decode(),
    ]
    cases += [("POST", cond, {"images": [u], "actions": TASK}) for u in undecodable]
    cases += [("POST", frames, {"image": u}) for u in undecodable]
    frame_errors = [
        {"image": ok_img, "action": TASK[0], "phase": "approach"},
        {"image": ok_img, "action": TASK[0], "phase": "PRE"},
        {"image": ok_img, "action": TASK[0], "phase": 1},
        {"image": ok_img, "action": TASK[0]},  # no phase
        {"image": ok_img, "phase": "pre"},  # no action
        {"image": ok_img, "action": "fly to the moon", "phase": "pre"},
        {"image": ok_img, "action": 7, "phase": "pre"},
        {"image": ok_img, "frame": -1},
        {"image": ok_img, "frame": 1.5},
        {"image": ok_img, "frame": "3"},
        {"image": 5},
        {"action": TASK[0], "phase": "pre"},
        {"image": ok_img, "unknown": True},
    ]
    cases += [("POST", frames, b) for b in frame_errors]
    cases += [("POST", f"/v1/streams/{x}/frames", {"image": ok_img}) for x in ("nope", "0" * 16, "..", "%00")]
    cases += [("GET", "/v1/streams/unknown", None), ("DELETE", "/v1/streams/unknown", None)]
    stream_errors = [
        {"actions": []},
        {"actions": "pick up bottle"},
        {"actions": [TASK[0], TASK[0]]},
        {"actions": TASK, "window": 0},
        {"actions": TASK, "window": "8"},
        {"actions": TASK, "predecessors": {TASK[1]: ["wipe table"]}},
        {"actions": TASK, "predecessors": [1]},
        {"window": 8},
    ]
    cases += [("POST", streams, b) for b in stream_errors]
    cases += [("GET", cond, None), ("PUT", streams, None), ("GET", "/v2/anything", None)]
    huge = json.dumps({"images": ["A" * (300 * 1024)], "actions": TASK}).encode()
    cases += [("POST", cond, huge), ("POST", frames, huge), ("POST", streams, huge)]
    return cases


def test_a_hundred_malformed_requests_are_answered_4xx_and_the_server_keeps_answering(colour_server):
    sid = httpx.post(f"{colour_server}/v1/streams", json={"actions": TASK}).json()["stream"]
    cases = _malformed(sid)
    assert len(cases) >= 100
    bad = []
    with httpx.Client(base_url=colour_server, timeout=10) as client:
        for method, path, body in cases:
            if isinstance(body, bytes):
                r = client.request(method, path, content=body, headers={"content-type": "application/json"})
            else:
                r = client.request(method, path, json=body) if body is not None else client.request(method, path)
            if not 400 <= r.status_code < 500 or "detail" not in r.json():
                bad.append((method, path, str(body)[:80], r.status_code, r.text[:200]))
        assert client.get("/healthz").json()["status"] == "ok"
        # the stream still works after all of it
        ok = client.post(f"/v1/streams/{sid}/frames", json={"image": png_b64(grey(200))})
    assert not bad, bad
    assert ok.status_code == 200 and ok.json()["status"] == "evaluated"


def test_error_messages_name_the_field(colour_server):
    r = httpx.post(f"{colour_server}/v1/conditions", json={"images": [png_b64(grey(1))] * 5, "actions": TASK})
    assert r.status_code == 413 and "images" in r.json()["detail"] and "4" in r.json()["detail"]
    r = httpx.post(f"{colour_server}/v1/conditions", json={"images": [_png_claiming(600, 600)], "actions": TASK})
    assert r.status_code == 413 and "600 x 600" in r.json()["detail"]
    r = httpx.post(f"{colour_server}/v1/conditions", json={"images": ["@@@"], "actions": TASK})
    assert r.status_code == 400 and r.json()["detail"].startswith("images[0]: not valid base64")


def test_stream_limit_is_enforced_until_one_is_closed():
    with Server(create_app(ColourModel(), LIMITS)) as url:
        ids = [httpx.post(f"{url}/v1/streams", json={"actions": TASK}).json()["stream"] for _ in range(4)]
        full = httpx.post(f"{url}/v1/streams", json={"actions": TASK})
        httpx.delete(f"{url}/v1/streams/{ids[0]}")
        again = httpx.post(f"{url}/v1/streams", json={"actions": TASK})
    assert full.status_code == 429 and "DELETE" in full.json()["detail"] and again.status_code == 201


def test_cli_serve_binds_loopback_and_answers(tiny_predictor, monkeypatch):
    from conditionnet.cli import build_parser
    from conditionnet.prediction import Predictor
    from conditionnet.scripts.serve import build_server
    from conditionnet.testing import PatchColorEncoder

    run_dir, _ = tiny_predictor
    monkeypatch.setattr(Predictor, "image_encoder", property(lambda self: PatchColorEncoder(32, grid=4)))
    args = build_parser().parse_args(["serve", "--run", str(run_dir), "--port", "0", "--threads", "1"])
    assert args.host == "127.0.0.1"
    server = build_server(args)
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    try:
        deadline = time.monotonic() + 20
        while not server.started:
            assert time.monotonic() < deadline and thread.is_alive()
            time.sleep(0.02)
        host, port = server.servers[0].sockets[0].getsockname()[:2]
        health = httpx.get(f"http://{host}:{port}/healthz").json()
    finally:
        server.should_exit = True
        thread.join(10)
    assert host == "127.0.0.1" and health["model"] == str(run_dir)
    bad = build_parser().parse_args(["serve", "--run", str(run_dir), "--port", "70000"])
    from conditionnet.cli import CLIError

    with pytest.raises(CLIError, match="--port"):
        build_server(bad)


def test_gate_one_at_a_time_newest_per_key_and_cancelled_waiters_free_their_slot():
    import asyncio

    from conditionnet.serve.gate import BUSY, DROPPED, NewestFrameGate

    async def scenario():
        gate, running, order = NewestFrameGate(max_waiting=1), [], []
        release = threading.Event()  # a0 holds the model until every other job is queued

        def job(name):
            def run():
                running.append(name)
                assert len(running) == 1, running  # never two at once
                if name == "a0":
                    assert release.wait(20)
                order.append(name)
                running.remove(name)
                return name

            return run

        first = asyncio.create_task(gate.run(job("a0"), key="a"))
        await asyncio.sleep(0.01)
        older = asyncio.create_task(gate.run(job("a1"), key="a"))
        other = asyncio.create_task(gate.run(job("b0"), key="b"))
        await asyncio.sleep(0.01)
        newer = asyncio.create_task(gate.run(job("a2"), key="a"))  # replaces a1 in a's slot
        single = asyncio.create_task(gate.run(job("c")))
        await asyncio.sleep(0.01)
        refused = await gate.run(job("d"))  # the one unkeyed slot is taken by c
        gone = asyncio.create_task(gate.run(job("e"), key="e"))
        await asyncio.sleep(0.01)
        gone.cancel()  # a client that went away while waiting
        await asyncio.sleep(0.01)
        release.set()
        results = await asyncio.gather(first, older, other, newer, single)
        after = await gate.run(job("f"), key="a")  # the gate is free again
        return results, refused, order, after, gate

    results, refused, order, after, gate = asyncio.run(scenario())
    assert results == ["a0", DROPPED, "b0", "a2", "c"] and refused == BUSY and after == "f"
    assert order == ["a0", "b0", "a2", "c", "f"] and not gate.busy and gate.waiting == 0
    assert (gate.dropped, gate.refused) == (1, 1)
    gate.close()
