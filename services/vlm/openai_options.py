"""The options of the ``openai`` VLM backend (``vlm.backend_options``), apart from the backend.

The configuration validates them when it loads; keeping them out of ``openai_backend`` means that
costs no import of the OpenAI client.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError

DASHSCOPE_URL = "https://dashscope-intl.aliyuncs.com/compatible-mode/v1"


class OpenAiVlmOptions(BaseModel):
    """``backend_options`` of ``backend: openai``; every field has a working default."""

    model_config = ConfigDict(extra="forbid")

    base_url: str = Field(DASHSCOPE_URL, description="the server's OpenAI-compatible /v1 URL")
    model: str = Field("qwen3-vl-flash", min_length=1)
    api_key_env: str | None = Field(
        "DASHSCOPE_API_KEY", description="environment variable holding the key; null: no key"
    )
    api_key_file: Path | None = Field(None, description="file holding the key (wins over env)")
    prompt_version: str = Field("navpatch_v2", description="prompts/<version>.md")
    response_format: Literal["json_schema", "json_object", "none"] = "json_schema"
    extra_body: dict[str, Any] = Field(
        default_factory=lambda: {"enable_thinking": False},
        description="merged into the request body; DashScope: enable_thinking; vLLM: "
        "chat_template_kwargs",
    )
    timeout_s: float = Field(4.0, gt=0, description="ours: total wall budget of one answer")
    max_retries: int = Field(1, ge=0, le=5, description="ours: retries of a failed answer")
    backoff_s: float = Field(0.25, ge=0, description="wait before retrying a 5xx or bare 429")
    min_attempt_s: float = Field(0.1, gt=0, description="no attempt starts with less budget")
    max_tokens: int = Field(1024, ge=16, description="the model's output token limit")
    temperature: float | None = Field(0.0, ge=0, le=2, description="null: the server's default")
    jpeg_quality: int = Field(85, ge=1, le=100)
    max_image_side_px: int | None = Field(1280, ge=32, description="downscale larger images")
    max_answer_bytes: int = Field(16384, ge=256, description="ours: larger answers are refused")
    max_answer_proposals: int = Field(32, ge=1, description="ours: longer lists are refused")


def parse_options(options: dict[str, Any]) -> OpenAiVlmOptions:
    """Validate ``backend_options``; the error names fields, never echoes values (a key pasted
    into the wrong field must not reach a log)."""
    try:
        return OpenAiVlmOptions.model_validate(options)
    except ValidationError as err:
        problems = "; ".join(
            f"{'.'.join(str(p) for p in e['loc']) or 'options'}: {e['msg']}" for e in err.errors()
        )
        raise ValueError(f"vlm.backend_options for backend openai: {problems}") from None
