"""The real VLM backend: Qwen3-VL (or any vision chat model) over an OpenAI-compatible API.

One backend serves DashScope's compatible mode (the default: ``qwen3-vl-flash``), vLLM, Ollama
and llama.cpp servers: they differ only in ``base_url``, ``model``, whether ``json_schema``
response formats are understood and how thinking is switched off (``extra_body``). The image goes
as a base64 JPEG data URL, the prompt is a versioned file (``prompt.py``), the answer is parsed
and validated by ``answer.py``.

Failures are ours to handle, so the client's own retries are off (``max_retries=0``). Every
answer has a total budget of ``timeout_s`` wall seconds (ours: 4 s, inside SPEC's 5 s period);
an invalid answer, a timeout, a 5xx, a 408, a 429 (waiting as long as Retry-After says, when that
fits the budget) or a lost connection is retried ``max_retries`` times within the budget, then
raised as ``VlmBackendError(reason)``, which the node counts as ``rejected.backend_<reason>``. A
server that refuses ``json_schema`` with an HTTP 400 about the response format (the error's
message, code or param names it: ``FORMAT_WORDS``) is asked again, and from then on, with
``json_object``; any other 400 (a moderation refusal, an image it cannot read, a bad parameter)
is that request's failure, not the server's verdict on ``json_schema``, and changes nothing.

The API key comes from ``api_key_file`` or the environment variable ``api_key_env``; only their
names are configuration, the key itself lives in the client and is never logged.
"""

from __future__ import annotations

import logging
import os
import threading
import time
from collections import Counter
from typing import Any

import openai

from navpatch.shared.messages import Proposal, RgbImage

from .answer import parse_answer, retry_after_s
from .backend import VlmAnswer, VlmBackend, VlmBackendError, register_vlm_backend
from .openai_options import OpenAiVlmOptions, parse_options
from .prompt import build_messages, jpeg_data_url, load_prompt, response_format

log = logging.getLogger(__name__)

FORMAT_WORDS = ("response_format", "response format", "json_schema", "json schema", "structured")
"""Words an HTTP 400 about the response format carries (OpenAI's param ``response_format``;
DashScope, vLLM and llama.cpp name ``response_format`` or ``json_schema`` in the message)."""


def resolve_api_key(options: OpenAiVlmOptions) -> str:
    """The API key from the file or the environment; ``"EMPTY"`` for servers without keys."""
    if options.api_key_file is not None:
        try:
            key = options.api_key_file.read_text(encoding="utf-8").strip()
        except OSError as err:
            raise ValueError(f"cannot read api_key_file {options.api_key_file}: {err}") from None
        if not key:
            raise ValueError(f"api_key_file {options.api_key_file} is empty")
        return key
    if options.api_key_env is None:
        return "EMPTY"
    key = os.environ.get(options.api_key_env, "").strip()
    if not key:
        raise ValueError(
            f"the VLM API key: environment variable {options.api_key_env} is not set "
            "(or give api_key_file, or api_key_env: null for a server without keys)"
        )
    return key


def about_response_format(err: openai.APIStatusError) -> bool:
    """Whether an HTTP error is about the requested response format, not about the request's
    content (moderation, an unreadable image) or another parameter."""
    text = " ".join(str(v) for v in (err.message, err.code, err.param) if v).lower()
    return any(word in text for word in FORMAT_WORDS)


class _Failure(Exception):
    """One failed attempt: counter tag, detail, wait before a retry (None: do not retry)."""

    def __init__(self, reason: str, detail: str, wait_s: float | None, free: bool = False):
        super().__init__(reason)
        self.reason, self.detail, self.wait_s, self.free = reason, detail, wait_s, free


@register_vlm_backend("openai", OpenAiVlmOptions)
class OpenAiVlmBackend(VlmBackend):
    """Asks an OpenAI-compatible vision chat model for proposals (see the module docstring)."""

    def __init__(self, **options: Any):
        self.options = parse_options(options)
        self.prompt = load_prompt(self.options.prompt_version)
        self.deadline_s = self.options.timeout_s
        self.format = self.options.response_format
        self._counters: Counter[str] = Counter()
        self._lock = threading.Lock()
        self._client = openai.OpenAI(
            api_key=resolve_api_key(self.options),
            base_url=self.options.base_url,
            timeout=self.options.timeout_s,
            max_retries=0,
        )
        log.info(
            "VLM backend openai: model %s at %s, prompt %s, response_format %s",
            self.options.model,
            self.options.base_url,
            self.options.prompt_version,
            self.format,
        )

    @property
    def answer_source(self) -> str:
        return f"{self.name}:{self.options.model}:{self.options.prompt_version}"

    def stats(self) -> dict[str, int]:
        with self._lock:
            return dict(self._counters)

    def _count(self, key: str) -> None:
        with self._lock:
            self._counters[key] += 1

    def propose(self, image: RgbImage) -> VlmAnswer:
        start = time.monotonic()
        deadline = start + self.options.timeout_s
        url = jpeg_data_url(image.image, self.options.jpeg_quality, self.options.max_image_side_px)
        messages = build_messages(self.prompt, url, image.seq, image.stamp)
        retries = 0
        while True:
            self._count("requests")
            try:
                proposals = self._attempt(messages, deadline)
            except _Failure as f:
                self._count(f"failed.{f.reason}")
                left_s = deadline - time.monotonic()
                wait_s = f.wait_s
                if (
                    wait_s is None
                    or (retries >= self.options.max_retries and not f.free)
                    or left_s - wait_s < self.options.min_attempt_s
                ):
                    self._count(f"dropped.{f.reason}")
                    raise VlmBackendError(f.reason, f.detail) from None
                retries += 0 if f.free else 1
                log.info("VLM attempt failed (%s: %s); retrying", f.reason, f.detail)
                time.sleep(wait_s)
                continue
            self._count("answers")
            return VlmAnswer(proposals=proposals, latency_s=time.monotonic() - start)

    def _attempt(self, messages: list[dict[str, Any]], deadline: float) -> list[Proposal]:
        """One request; ``_Failure`` says why it did not give usable proposals."""
        o = self.options
        left_s = deadline - time.monotonic()
        if left_s < o.min_attempt_s:
            raise _Failure("timeout", "no budget left for another attempt", None)
        fmt = self.format
        request: dict[str, Any] = {
            "model": o.model,
            "messages": messages,
            "max_tokens": o.max_tokens,
            "timeout": left_s,
        }
        if (rf := response_format(fmt, o.max_answer_proposals)) is not None:
            request["response_format"] = rf
        if o.temperature is not None:
            request["temperature"] = o.temperature
        if o.extra_body:
            request["extra_body"] = o.extra_body
        try:
            completion = self._client.chat.completions.create(**request)
        except openai.APITimeoutError:
            raise _Failure("timeout", f"no answer within {left_s:.2f} s", 0.0) from None
        except openai.RateLimitError as err:
            wait = retry_after_s(err.response.headers, time.time())
            raise _Failure(
                "rate_limited", "HTTP 429", o.backoff_s if wait is None else wait
            ) from None
        except openai.BadRequestError as err:
            if fmt != "json_schema" or not about_response_format(err):
                raise _Failure("http_400", "the server refused the request", None) from None
            self.format = "json_object"
            self._count("fallback_json_object")
            log.warning("VLM server refused response_format json_schema; using json_object")
            raise _Failure("json_schema_refused", "HTTP 400", 0.0, free=True) from None
        except openai.APIStatusError as err:
            code = err.status_code
            if code >= 500:
                raise _Failure("server_error", f"HTTP {code}", o.backoff_s) from None
            if code == 408:  # the server's own request timeout: transient, like a 5xx
                raise _Failure("request_timeout", "HTTP 408", o.backoff_s) from None
            raise _Failure(f"http_{code}", f"HTTP {code}", None) from None
        except openai.APIConnectionError as err:
            raise _Failure("connection_error", type(err).__name__, o.backoff_s) from None
        except openai.OpenAIError as err:
            raise _Failure("bad_response", type(err).__name__, 0.0) from None
        choices = getattr(completion, "choices", None)
        if not choices:
            raise _Failure("empty_answer", "no choices in the completion", 0.0)
        choice = choices[0]
        try:
            return parse_answer(
                choice.message.content,
                choice.finish_reason,
                o.max_answer_bytes,
                o.max_answer_proposals,
            )
        except VlmBackendError as err:
            raise _Failure(err.reason, str(err), 0.0) from None

    def close(self) -> None:
        self._client.close()
