"""Turning a chat-completions answer into proposals, or into the reason it is refused.

Pure functions: the model's text is untrusted input, parsed as JSON and validated with the
``Proposal`` schema; anything else raises ``VlmBackendError`` with a short counter tag
(``invalid_json``, ``schema_violation``, ``unknown_action``, ``unknown_mode``, ``unknown_extent``,
``confidence_out_of_range``, ``oversized``, ``truncated``, ``empty_answer``). The details in the
error name the field, never echo the whole answer (it may be large or hostile).
"""

from __future__ import annotations

import email.utils
import json
import re
from collections.abc import Mapping

from pydantic import Field, ValidationError

from navpatch.shared.messages import Proposal
from navpatch.shared.schemas import Model

from .backend import VlmBackendError

FENCE = re.compile(r"^```(?:json)?\s*(.*?)\s*```$", re.DOTALL | re.IGNORECASE)
FIELD_REASONS = {
    "action": "unknown_action",
    "mode": "unknown_mode",
    "extent": "unknown_extent",
    "confidence": "confidence_out_of_range",
}


class VlmReply(Model):
    """The answer object the prompt asks for."""

    proposals: list[Proposal] = Field(default_factory=list)


def _reason(err: ValidationError) -> tuple[str, str]:
    """The counter tag and a short detail for the first validation error."""
    first = err.errors()[0]
    loc = [str(p) for p in first["loc"]]
    reason = FIELD_REASONS.get(loc[-1], "schema_violation") if loc else "schema_violation"
    return reason, f"{'.'.join(loc) or 'answer'}: {first['msg']}"


def parse_answer(
    content: str | None,
    finish_reason: str | None = "stop",
    max_bytes: int = 16384,
    max_proposals: int = 32,
) -> list[Proposal]:
    """The proposals of one answer's message text; ``VlmBackendError`` when it must be dropped."""
    if content is None or not content.strip():
        raise VlmBackendError("empty_answer", f"no content (finish_reason {finish_reason})")
    size = len(content.encode("utf-8"))
    if size > max_bytes:
        raise VlmBackendError("oversized", f"{size} bytes > {max_bytes}")
    if finish_reason == "length":
        raise VlmBackendError("truncated", "the answer hit the token limit")
    text = content.strip()
    fenced = FENCE.match(text)
    if fenced:  # some servers wrap JSON in a code fence despite the prompt
        text = fenced.group(1)
    try:
        data = json.loads(text)
    except (json.JSONDecodeError, RecursionError) as err:
        raise VlmBackendError("invalid_json", f"{type(err).__name__} at {size} bytes") from None
    if not isinstance(data, Mapping):
        raise VlmBackendError("schema_violation", f"expected an object, got {type(data).__name__}")
    raw = data.get("proposals")
    if isinstance(raw, list) and len(raw) > max_proposals:
        raise VlmBackendError("oversized", f"{len(raw)} proposals > {max_proposals}")
    try:
        return VlmReply.model_validate(data).proposals
    except ValidationError as err:
        raise VlmBackendError(*_reason(err)) from None


def retry_after_s(headers: Mapping[str, str], now: float) -> float | None:
    """Seconds to wait from ``Retry-After`` / ``retry-after-ms`` (``now``: Unix time), if any."""
    lower = {k.lower(): v for k, v in headers.items()}
    for name, divisor in (("retry-after-ms", 1000.0), ("retry-after", 1.0)):
        try:
            return max(0.0, float(lower[name]) / divisor)
        except (KeyError, ValueError):
            continue
    value = lower.get("retry-after")
    parsed = email.utils.parsedate_tz(value) if value else None
    if parsed is None:
        return None
    return max(0.0, email.utils.mktime_tz(parsed) - now)
