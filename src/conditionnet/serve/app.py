"""The monitoring service's HTTP API (FastAPI): condition probabilities, monitoring streams, health.

    app = create_app(Predictor.from_run("runs/full"))      # conditionnet serve does this, then uvicorn
    GET  /healthz                       liveness, load and limits
    POST /v1/conditions                 {"images": [IMG, ...], "actions": [str, ...]} -> probabilities
    POST /v1/streams                    {"actions": [str, ...], "window": 8} -> {"stream": ID, ...}
    GET  /v1/streams/{id}               the stream's state (done, blocked, anomalies, feasible actions)
    POST /v1/streams/{id}/frames        {"image": IMG, "action": str, "phase": "pre"|"core"|"post", "frame": N}
                                        -> {"status": "evaluated", "event": ...} or {"status": "dropped", ...}
    DELETE /v1/streams/{id}
    GET  /docs, /openapi.json           the OpenAPI description

IMG is a base64 PNG/JPEG (or raw rgb8 pixels, `serve/images.py`). One inference runs at a time
(`serve/gate.py`): a stream's frame that is overtaken by a newer one of the same stream while waiting is
answered `dropped`; single requests wait in a few slots and are answered 429 beyond. Every malformed request
is answered 4xx with a `detail` naming the field: 413 for what exceeds a limit, 404 for an unknown stream,
422 for JSON that does not fit the schema, 400 for the rest. Nothing heavy is imported here: the model
(a `conditionnet.prediction.Predictor`, or anything with `.predict(images, actions) -> (N, A, 3)`) is passed in.
"""

from __future__ import annotations

import time
from contextlib import asynccontextmanager
from typing import Literal

import numpy as np
from fastapi import FastAPI, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import JSONResponse
from pydantic import BaseModel, ConfigDict, Field

from conditionnet.datasets.format import CONDITION_CLASSES

from .errors import RequestError
from .gate import BUSY, DROPPED, NewestFrameGate
from .images import decode_image
from .limits import ServeLimits
from .streams import StreamRegistry, clean_actions


class RawImage(BaseModel):
    """Raw pixels, row-major (a ROS sensor_msgs/Image: encoding, width, height, data)."""

    model_config = ConfigDict(extra="forbid", strict=True)
    encoding: Literal["rgb8", "bgr8", "mono8"] = "rgb8"
    width: int
    height: int
    data: str = Field(description="the pixel bytes, base64")


Image = str | RawImage


class ConditionsRequest(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True)
    images: list[Image] = Field(min_length=1, description="base64 PNG/JPEG files or raw pixel objects")
    actions: list[str] = Field(min_length=1, description="action sentences, e.g. 'open the drawer'")


class StreamRequest(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True)
    actions: list[str] = Field(min_length=1, description="the task's actions in priority order")
    window: int | None = Field(None, ge=1, le=1000, description="consecutive mismatching frames for an anomaly")
    predecessors: dict[str, list[str]] | None = Field(
        None, description="action -> the actions whose effect is its precondition (default: the previous one)"
    )
    min_confidence: float | None = Field(
        None,
        ge=0,
        le=1,
        description="an answer whose most probable class is below this is `uncertain`, neither a match nor a "
        "mismatch (default 0.5; 0: never)",
    )


class FrameRequest(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True)
    image: Image
    action: str | None = Field(None, description="the action being executed; null: none (ends the running skill)")
    phase: Literal["pre", "core", "post"] | None = Field(None, description="its phase")
    frame: int | None = Field(None, ge=0, description="frame index, increasing; default: the next one")


def _probs_table(probs: np.ndarray, actions: list[str]) -> list[dict]:
    return [
        {
            "image": i,
            "probs": {a: dict(zip(CONDITION_CLASSES, map(float, probs[i, j]))) for j, a in enumerate(actions)},
            "predicted": {a: CONDITION_CLASSES[int(probs[i, j].argmax())] for j, a in enumerate(actions)},
        }
        for i in range(probs.shape[0])
    ]


def predict_grouped(model, images: list[np.ndarray], actions: list[str]) -> np.ndarray:
    """(N, A, 3): one model call per distinct frame size (a batch must share one size)."""
    out = np.zeros((len(images), len(actions), len(CONDITION_CLASSES)), np.float32)
    by_shape: dict[tuple, list[int]] = {}
    for i, im in enumerate(images):
        by_shape.setdefault(im.shape, []).append(i)
    for idx in by_shape.values():
        out[idx] = np.asarray(model.predict(np.stack([images[i] for i in idx]), actions), np.float32)
    return out


class BodyLimit:
    """Refuse a body over `max_bytes` (413) before the app reads it, whatever Content-Length claims."""

    def __init__(self, app, max_bytes: int):
        self.app, self.max_bytes = app, int(max_bytes)

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        declared = dict(scope.get("headers") or []).get(b"content-length")
        if declared is not None and (not declared.isdigit() or int(declared) > self.max_bytes):
            return await self._refuse(send, f"request body of {declared.decode(errors='replace')} bytes")
        body, more = bytearray(), True
        while more:
            message = await receive()
            if message["type"] == "http.disconnect":
                return
            body += message.get("body", b"")
            if len(body) > self.max_bytes:
                return await self._refuse(send, "request body")
            more = message.get("more_body", False)
        sent = False

        async def replay():
            nonlocal sent
            if not sent:
                sent = True
                return {"type": "http.request", "body": bytes(body), "more_body": False}
            return await receive()

        return await self.app(scope, replay, send)

    async def _refuse(self, send, what: str):
        response = JSONResponse(
            {"detail": f"{what} exceeds the limit of {self.max_bytes} bytes; send smaller or fewer images"}, 413
        )
        await response({"type": "http"}, None, send)


def create_app(model, limits: ServeLimits | None = None, name: str = "model") -> FastAPI:
    """The service around `model`; `name` is reported by /healthz (e.g. the run directory)."""
    limits = limits or ServeLimits()
    gate = NewestFrameGate(limits.max_waiting)
    registry = StreamRegistry(model, limits)

    @asynccontextmanager
    async def lifespan(app):
        yield
        gate.close()

    app = FastAPI(
        lifespan=lifespan,
        title="conditionnet monitoring service",
        description="Condition probabilities and execution monitoring for robot camera frames (ConditionNET).",
        version="1",
    )
    app.state.gate, app.state.streams, app.state.limits = gate, registry, limits
    app.add_middleware(BodyLimit, max_bytes=limits.max_body_bytes)
    app.add_exception_handler(RequestError, _request_error)
    started = time.time()

    async def decode(payload, where: str) -> np.ndarray:
        return await run_in_threadpool(decode_image, payload, where, limits)

    @app.get("/healthz", summary="liveness, load and limits")
    async def healthz() -> dict:
        return {
            "status": "ok",
            "model": name,
            "uptime_s": round(time.time() - started, 1),
            "busy": gate.busy,
            "waiting": gate.waiting,
            "completed": gate.completed,
            "dropped": gate.dropped,
            "refused": gate.refused,
            "streams": len(registry.streams),
            "classes": list(CONDITION_CLASSES),
            "limits": limits.to_dict(),
        }

    @app.post("/v1/conditions", summary="condition probabilities of images for action sentences")
    async def conditions(req: ConditionsRequest) -> dict:
        if len(req.images) > limits.max_images:
            raise RequestError(f"images: {len(req.images)} exceed the limit of {limits.max_images} per request", 413)
        actions = clean_actions(req.actions, limits)
        images = [await decode(p, f"images[{i}]") for i, p in enumerate(req.images)]
        t0 = time.perf_counter()
        probs = await gate.run(lambda: predict_grouped(model, images, actions))
        if probs is BUSY:
            raise RequestError("the model is busy with other requests; retry shortly", 429)
        ms = round((time.perf_counter() - t0) * 1e3, 3)
        return {
            "classes": list(CONDITION_CLASSES),
            "actions": actions,
            "results": _probs_table(probs, actions),
            "ms": ms,
        }

    @app.post("/v1/streams", status_code=201, summary="open a monitoring stream for a task")
    async def open_stream(req: StreamRequest) -> dict:
        return registry.create(req.actions, req.window, req.predecessors, req.min_confidence).state()

    @app.get("/v1/streams/{stream_id}", summary="a stream's state")
    async def stream_state(stream_id: str) -> dict:
        return registry.get(stream_id).state()

    @app.delete("/v1/streams/{stream_id}", status_code=204, summary="close a stream")
    async def close_stream(stream_id: str) -> None:
        registry.delete(stream_id)

    @app.post("/v1/streams/{stream_id}/frames", summary="judge one frame of a stream (newest-frame rule)")
    async def frame(stream_id: str, req: FrameRequest) -> dict:
        stream = registry.get(stream_id)
        action = stream.check_action(req.action, req.phase)
        image = await decode(req.image, "image")
        index = stream.arrive(req.frame)
        if index is None:
            return {"status": "dropped", "frame": req.frame, "reason": f"late: frame {stream.newest} arrived before it"}
        result = await gate.run(lambda: stream.judge(image, action, req.phase, index), key=stream.id)
        if result is DROPPED:
            stream.dropped += 1
            return {"status": "dropped", "frame": index, "reason": "superseded by a newer frame of this stream"}
        return result

    return app


async def _request_error(request: Request, exc: RequestError) -> JSONResponse:
    return JSONResponse({"detail": exc.detail}, status_code=exc.status)
