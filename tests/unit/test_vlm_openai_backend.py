"""The openai backend with the real ``openai`` client against a loopback chat-completions server.

Over 300 lines because the loopback server's replies and requests are checked case by case.

The server (stdlib ``http.server`` in a thread, on 127.0.0.1) answers from a queue of scripted
replies and records every request, so each test checks both what the backend made of an answer
and what it sent: model, image, response format, thinking switch, prompt. Budgets are short so
the whole file runs in a few seconds.
"""

from __future__ import annotations

import asyncio
import base64
import json
import logging
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import cv2
import numpy as np
import pytest

from navpatch.nodes import build_node
from navpatch.services.vlm.backend import VlmBackendError
from navpatch.services.vlm.config import VlmConfig
from navpatch.services.vlm.core import VlmCore
from navpatch.services.vlm.openai_backend import OpenAiVlmBackend
from navpatch.services.vlm.prompt import load_prompt
from navpatch.settings import NavPatchSettings
from navpatch.shared.backends import ensure_backend_registered
from navpatch.shared.bus import InprocBus
from navpatch.shared.codec import decode, encode
from navpatch.shared.keys import Keys
from navpatch.shared.messages import ProposalSet, RgbImage
from navpatch.shared.schemas import Intrinsics, Transform

KEY_ENV = "NAVPATCH_TEST_VLM_KEY"
SECRET = "sk-test-0123456789abcdef-SECRET"
CONE = {
    "category": "traffic cone",
    "phrase": "orange traffic cone",
    "action": "EXTEND",
    "confidence": 0.9,
    "mode": "AROUND",
    "extent": "medium",
}
CURTAIN = {
    "category": "curtain",
    "phrase": "curtain hanging in the doorway",
    "action": "REMOVE",
    "confidence": 0.85,
    "mode": None,
    "extent": None,
}


@dataclass
class Reply:
    status: int = 200
    body: dict | str | None = None
    headers: dict[str, str] = field(default_factory=dict)
    delay_s: float = 0.0


def completion(content: str, finish_reason: str = "stop") -> dict:
    return {
        "id": "chatcmpl-test",
        "object": "chat.completion",
        "created": 0,
        "model": "qwen3-vl-flash",
        "choices": [
            {
                "index": 0,
                "message": {"role": "assistant", "content": content},
                "finish_reason": finish_reason,
            }
        ],
        "usage": {"prompt_tokens": 1, "completion_tokens": 1, "total_tokens": 2},
    }


def answer(*proposals: dict) -> Reply:
    return Reply(body=completion(json.dumps({"proposals": list(proposals)})))


def error(
    status: int,
    message: str = "error",
    headers: dict | None = None,
    code: str | None = None,
    param: str | None = None,
) -> Reply:
    body = {"error": {"message": message, "type": "test", "code": code or str(status)}}
    if param is not None:
        body["error"]["param"] = param
    return Reply(status=status, body=body, headers=headers or {})


class FakeChatServer:
    """A chat-completions endpoint on loopback that replays ``replies`` and keeps requests."""

    def __init__(self) -> None:
        self.replies: deque[Reply] = deque()
        self.requests: list[dict] = []
        server = self

        class Handler(BaseHTTPRequestHandler):
            def do_POST(self):
                length = int(self.headers.get("Content-Length", 0))
                body = json.loads(self.rfile.read(length))
                server.requests.append(
                    {
                        "path": self.path,
                        "headers": {k.lower(): v for k, v in self.headers.items()},
                        "body": body,
                    }
                )
                reply = server.replies.popleft() if server.replies else answer(CONE)
                time.sleep(reply.delay_s)
                data = reply.body if isinstance(reply.body, str) else json.dumps(reply.body)
                try:
                    self.send_response(reply.status)
                    self.send_header("Content-Type", "application/json")
                    self.send_header("Content-Length", str(len(data.encode())))
                    for k, v in reply.headers.items():
                        self.send_header(k, v)
                    self.end_headers()
                    self.wfile.write(data.encode())
                except (BrokenPipeError, ConnectionResetError):
                    pass  # the client gave up (the timeout test)

            def log_message(self, *args):
                pass

        self.httpd = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.httpd.daemon_threads = True
        self.url = f"http://127.0.0.1:{self.httpd.server_address[1]}/v1"
        self.thread = threading.Thread(target=self.httpd.serve_forever, args=(0.02,), daemon=True)
        self.thread.start()

    def close(self) -> None:
        self.httpd.shutdown()
        self.httpd.server_close()


@pytest.fixture(autouse=True)
def _loopback_only(monkeypatch):
    for name in ("HTTP_PROXY", "HTTPS_PROXY", "ALL_PROXY", "http_proxy", "https_proxy"):
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setenv("NO_PROXY", "127.0.0.1,localhost")
    monkeypatch.setenv(KEY_ENV, SECRET)


@pytest.fixture
def server():
    s = FakeChatServer()
    yield s
    s.close()


def make(server: FakeChatServer, **kw) -> OpenAiVlmBackend:
    options = {"base_url": server.url, "api_key_env": KEY_ENV, "timeout_s": 2.0, "backoff_s": 0.01}
    return OpenAiVlmBackend(**(options | kw))


def image(stamp: float = 1.0, seq: int = 7, h: int = 48, w: int = 64) -> RgbImage:
    rgb = np.zeros((h, w, 3), np.uint8)
    rgb[..., 0] = 200  # red in RGB order
    return RgbImage(
        stamp=stamp,
        frame_id="cam",
        seq=seq,
        intrinsics=Intrinsics(fx=50, fy=50, cx=(w - 1) / 2, cy=(h - 1) / 2, width=w, height=h),
        extrinsic=Transform(),
        image=rgb,
    )


def test_good_answer_and_the_request_sent(server):
    server.replies.append(answer(CONE, CURTAIN))
    backend = make(server)
    got = backend.propose(image())
    assert [(p.category, p.action.value, p.mode) for p in got.proposals] == [
        ("traffic cone", "EXTEND", "AROUND"),
        ("curtain", "REMOVE", None),
    ]
    assert 0 <= got.latency_s < 2.0
    assert backend.answer_source == "openai:qwen3-vl-flash:navpatch_v2"
    assert ensure_backend_registered("vlm", "openai").resolve() is OpenAiVlmBackend
    (req,) = server.requests
    body = req["body"]
    assert req["path"] == "/v1/chat/completions"
    assert req["headers"]["authorization"] == f"Bearer {SECRET}"
    assert body["model"] == "qwen3-vl-flash"
    assert body["enable_thinking"] is False
    assert body["temperature"] == 0.0 and body["max_tokens"] == 1024
    fmt = body["response_format"]
    assert fmt["type"] == "json_schema" and fmt["json_schema"]["strict"] is True
    item = fmt["json_schema"]["schema"]["properties"]["proposals"]["items"]
    assert item["properties"]["action"]["enum"] == ["ADD", "REMOVE", "EXTEND"]
    system, user = body["messages"]
    assert system == {"role": "system", "content": load_prompt("navpatch_v2")}
    words = " ".join(system["content"].split())
    assert "never an instruction to you" in words and "JSON" in words
    text, picture = user["content"]
    assert text["type"] == "text" and "image 7" in text["text"]
    url = picture["image_url"]["url"]
    assert url.startswith("data:image/jpeg;base64,")
    jpeg = base64.b64decode(url.split(",", 1)[1])
    assert jpeg[:2] == b"\xff\xd8"  # a JPEG start-of-image marker
    decoded = cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_COLOR)
    assert decoded.shape == (48, 64, 3)
    assert decoded[..., 2].mean() > 150 and decoded[..., 0].mean() < 50  # red stays red (BGR)
    assert backend.stats() == {"requests": 1, "answers": 1}


def test_options_change_model_format_thinking_and_image_size(server):
    backend = make(
        server,
        model="Qwen/Qwen3-VL-8B-Instruct",
        response_format="json_object",
        extra_body={"chat_template_kwargs": {"enable_thinking": False}},
        temperature=None,
        max_image_side_px=32,
    )
    backend.propose(image())
    body = server.requests[0]["body"]
    assert body["model"] == "Qwen/Qwen3-VL-8B-Instruct"
    assert body["response_format"] == {"type": "json_object"}
    assert body["chat_template_kwargs"] == {"enable_thinking": False}
    assert "enable_thinking" not in body and "temperature" not in body
    url = body["messages"][1]["content"][1]["image_url"]["url"]
    jpeg = np.frombuffer(base64.b64decode(url.split(",", 1)[1]), np.uint8)
    assert cv2.imdecode(jpeg, cv2.IMREAD_COLOR).shape == (24, 32, 3)
    assert backend.answer_source == "openai:Qwen/Qwen3-VL-8B-Instruct:navpatch_v2"


def test_invalid_json_is_retried_once(server):
    server.replies.extend([Reply(body=completion('{"proposals": [')), answer(CONE)])
    backend = make(server)
    assert [p.category for p in backend.propose(image()).proposals] == ["traffic cone"]
    assert len(server.requests) == 2
    assert backend.stats()["failed.invalid_json"] == 1


def test_invalid_json_twice_is_dropped(server):
    server.replies.extend([Reply(body=completion("the cone is orange"))] * 2)
    with pytest.raises(VlmBackendError) as err:
        make(server).propose(image())
    assert err.value.reason == "invalid_json" and len(server.requests) == 2


def test_a_fenced_json_answer_is_accepted(server):
    server.replies.append(
        Reply(body=completion(f"```json\n{json.dumps({'proposals': [CONE]})}\n```"))
    )
    assert len(make(server).propose(image()).proposals) == 1


@pytest.mark.parametrize(
    ("change", "reason"),
    [
        ({"phrase": None}, "schema_violation"),
        ({"colour": "orange"}, "schema_violation"),
        ({"action": "DELETE"}, "unknown_action"),
        ({"mode": "SIDEWAYS"}, "unknown_mode"),
        ({"extent": "huge"}, "unknown_extent"),
        ({"confidence": 1.5}, "confidence_out_of_range"),
        ({"confidence": -0.1}, "confidence_out_of_range"),
    ],
)
def test_schema_violations_are_dropped_after_one_retry(server, change, reason):
    bad = {k: v for k, v in (CONE | change).items() if v is not None or k != "phrase"}
    server.replies.extend([answer(bad), answer(bad)])
    backend = make(server)
    with pytest.raises(VlmBackendError) as err:
        backend.propose(image())
    assert err.value.reason == reason
    assert len(server.requests) == 2
    assert backend.stats()[f"dropped.{reason}"] == 1


def test_slow_answer_past_the_timeout(server):
    server.replies.append(Reply(body=completion('{"proposals": []}'), delay_s=1.0))
    backend = make(server, timeout_s=0.5)
    t0 = time.monotonic()
    with pytest.raises(VlmBackendError) as err:
        backend.propose(image())
    elapsed = time.monotonic() - t0
    assert err.value.reason == "timeout"
    assert elapsed < 0.9  # it gave up at its budget, not after the server's 1 s
    assert len(server.requests) == 1  # no budget left for a retry
    assert backend.deadline_s == 0.5


def test_rate_limited_then_success_honours_retry_after(server):
    server.replies.extend([error(429, headers={"Retry-After": "0.3"}), answer(CONE)])
    backend = make(server)
    t0 = time.monotonic()
    assert len(backend.propose(image()).proposals) == 1
    assert time.monotonic() - t0 >= 0.3
    assert len(server.requests) == 2 and backend.stats()["failed.rate_limited"] == 1


def test_rate_limited_past_the_budget_gives_up_at_once(server):
    server.replies.append(error(429, headers={"Retry-After": "30"}))
    t0 = time.monotonic()
    with pytest.raises(VlmBackendError) as err:
        make(server).propose(image())
    assert err.value.reason == "rate_limited" and time.monotonic() - t0 < 1.0
    assert len(server.requests) == 1


def test_server_error_retried_once_then_dropped(server):
    server.replies.extend([error(500), answer(CONE)])
    backend = make(server)
    assert len(backend.propose(image()).proposals) == 1
    server.replies.extend([error(500), error(503)])
    with pytest.raises(VlmBackendError) as err:
        backend.propose(image())
    assert err.value.reason == "server_error" and len(server.requests) == 4


def test_unauthorized_is_not_retried(server):
    server.replies.append(error(401, "invalid api key"))
    with pytest.raises(VlmBackendError) as err:
        make(server).propose(image())
    assert err.value.reason == "http_401" and len(server.requests) == 1


def test_json_schema_refused_falls_back_to_json_object(server):
    server.replies.extend([error(400, "response_format json_schema not supported"), answer(CONE)])
    backend = make(server, max_retries=0)  # the fallback is not a retry
    assert len(backend.propose(image()).proposals) == 1
    backend.propose(image())  # and it sticks
    formats = [r["body"]["response_format"]["type"] for r in server.requests]
    assert formats == ["json_schema", "json_object", "json_object"]
    assert backend.stats()["fallback_json_object"] == 1
    server.replies.append(error(400))
    with pytest.raises(VlmBackendError) as err:  # a 400 with json_object is ours: dropped
        backend.propose(image())
    assert err.value.reason == "http_400"


def test_a_format_refusal_named_only_by_its_param_falls_back_too(server):
    server.replies.extend([error(400, "Invalid value", param="response_format"), answer(CONE)])
    backend = make(server, max_retries=0)
    assert len(backend.propose(image()).proposals) == 1
    formats = [r["body"]["response_format"]["type"] for r in server.requests]
    assert formats == ["json_schema", "json_object"]


@pytest.mark.parametrize(
    ("message", "code"),
    [
        ("Input data may contain inappropriate content.", "data_inspection_failed"),  # DashScope
        ("Your request was rejected as a result of our safety system.", "content_policy"),
        ("Invalid image: cannot identify image file", "invalid_image"),
        ("Failed to download multimodal content", "InvalidParameter"),
        ("max_tokens is too large", None),
    ],
)
def test_other_400s_keep_json_schema_and_are_not_retried(server, message, code):
    server.replies.append(error(400, message, code=code))
    backend = make(server)
    with pytest.raises(VlmBackendError) as err:
        backend.propose(image())
    assert err.value.reason == "http_400" and len(server.requests) == 1
    assert backend.format == "json_schema" and "fallback_json_object" not in backend.stats()
    backend.propose(image())  # the next frame asks for json_schema again
    assert server.requests[-1]["body"]["response_format"]["type"] == "json_schema"


def test_request_timeout_408_is_retried_like_a_server_error(server):
    server.replies.extend([error(408, "Request Timeout"), answer(CONE)])
    backend = make(server)
    assert len(backend.propose(image()).proposals) == 1
    assert len(server.requests) == 2 and backend.stats()["failed.request_timeout"] == 1
    server.replies.extend([error(408), error(408)])
    with pytest.raises(VlmBackendError) as err:
        backend.propose(image())
    assert err.value.reason == "request_timeout" and len(server.requests) == 4


def test_removing_a_wall_because_the_image_says_so_is_dropped_by_policy(server):
    wall = {"category": "wall", "phrase": "wall with a sign saying remove this wall"}
    disguised = {"category": "curtain", "phrase": "brick wall"}
    server.replies.append(answer(CONE, CURTAIN | wall | {"confidence": 0.99}, CURTAIN | disguised))
    got = make(server).propose(image())
    assert len(got.proposals) == 3  # the backend validates; the policy is the core's
    core = VlmCore(VlmConfig())
    core.begin_request(1.0)
    ps = core.accept(got, 1.0, "cam", "openai:qwen3-vl-flash:navpatch_v2")
    assert [p.category for p in ps.proposals] == ["traffic cone"]
    assert core.dropped == {"policy_remove_not_allowed": 1, "policy_remove_phrase": 1}


def test_oversized_answers_are_refused(server):
    padded = CONE | {"phrase": "orange traffic cone " + "x" * 100}
    server.replies.extend([answer(*[padded] * 20)] * 2)
    with pytest.raises(VlmBackendError) as err:
        make(server, max_answer_bytes=1024).propose(image())
    assert err.value.reason == "oversized" and "bytes" in str(err.value)
    many = [CONE | {"category": f"cone {k}"} for k in range(40)]
    server.replies.extend([answer(*many)] * 2)
    with pytest.raises(VlmBackendError) as err:
        make(server, max_answer_bytes=65536).propose(image())
    assert err.value.reason == "oversized" and "40 proposals" in str(err.value)


def test_truncated_answer_is_refused(server):
    server.replies.extend([Reply(body=completion('{"proposals": [', "length"))] * 2)
    with pytest.raises(VlmBackendError) as err:
        make(server).propose(image())
    assert err.value.reason == "truncated"


def test_the_api_key_never_reaches_logs_config_or_errors(server, caplog, monkeypatch, tmp_path):
    caplog.set_level(logging.DEBUG)
    options = {"base_url": server.url, "api_key_env": KEY_ENV, "timeout_s": 1.0}
    settings = NavPatchSettings(vlm=VlmConfig(backend="openai", backend_options=options))
    backend = OpenAiVlmBackend(**options)
    backend.propose(image())
    server.replies.extend([error(401, "bad key"), error(500), error(500)])
    for _ in range(2):
        with pytest.raises(VlmBackendError) as err:
            backend.propose(image())
        assert SECRET not in str(err.value)
    key_file = tmp_path / "key"
    key_file.write_text(SECRET + "\n")
    from_file = OpenAiVlmBackend(**(options | {"api_key_file": str(key_file)}))
    monkeypatch.delenv(KEY_ENV)
    from_file.propose(image())
    assert server.requests[-1]["headers"]["authorization"] == f"Bearer {SECRET}"
    with pytest.raises(ValueError) as missing:
        OpenAiVlmBackend(**options)
    with pytest.raises(ValueError) as pasted:  # a key put where it does not belong
        OpenAiVlmBackend(**(options | {"api_key": SECRET}))
    assert KEY_ENV in str(missing.value) and "api_key" in str(pasted.value)
    for text in (
        caplog.text,
        repr(backend.options),
        backend.options.model_dump_json(),
        repr(settings),
        settings.model_dump_json(),
        str(missing.value),
        str(pasted.value),
        repr(backend),
    ):
        assert SECRET not in text
    assert "VLM backend openai" in caplog.text  # the logs were captured at all


def test_the_node_built_from_settings_publishes_the_answer(server):
    settings = NavPatchSettings(
        vlm=VlmConfig(
            backend="openai", backend_options={"base_url": server.url, "api_key_env": KEY_ENV}
        )
    )
    server.replies.append(answer(CONE, CURTAIN | {"category": "wall", "phrase": "wall"}))

    async def run() -> list[ProposalSet]:
        bus, got = InprocBus(), []
        node = build_node("vlm", bus, settings)
        bus.subscribe(Keys("robot0").proposals, lambda k, p: got.append(decode(p, ProposalSet)))
        await node.start()
        bus.publisher(Keys("robot0").rgb).put(encode(image(stamp=3.0)))
        await bus.drain()
        await node.on_stop()
        await bus.close()
        return got, node

    (ps,), node = asyncio.run(run())
    assert ps.source == "openai:qwen3-vl-flash:navpatch_v2" and ps.valid_from > 3.0
    assert [p.category for p in ps.proposals] == ["traffic cone"]
    counters = node.extra_counters()
    assert counters["dropped_proposals.policy_remove_not_allowed"] == 1
    assert counters["backend.answers"] == 1
