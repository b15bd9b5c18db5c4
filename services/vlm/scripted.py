"""The scripted VLM backend: answers read from a scenario file instead of a model.

A script is a list of answers, each ``{stamp, latency_s, proposals: [...]}``, with stamps in
sensor time and non-decreasing. For an image at time ``t`` the backend returns the proposals of the
last answer whose stamp is not after ``t`` (none before the first answer) with that answer's
latency, so a replay reproduces the paper's 1.8 s VLM delay on the simulated clock. The VLM core
applies the confidence threshold and the one-per-category rule afterwards, exactly as it does for a
real model, so a script may (and the synthetic one does) hold proposals the threshold must drop.

The file is YAML (or JSON, a YAML subset): either a mapping with an ``answers`` list, which is
what ``SyntheticScenario.write_vlm_script`` writes, or the bare list. Every entry is validated with
pydantic (``Proposal`` for each proposal); a malformed file fails at construction with an error
naming the entry.

This module is the mechanism only and registers nothing: backend ``scripted``, whose answers are
the synthetic scenario's when no script is given, is registered by ``navpatch.synthetic.backends``
(entry point ``vlm.scripted``), so no service imports the test world.
"""

from __future__ import annotations

import bisect
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import yaml
from pydantic import Field, ValidationError

from navpatch.shared.messages import Proposal, RgbImage
from navpatch.shared.schemas import FiniteFloat, Model

from .backend import VlmAnswer, VlmBackend


class ScriptedAnswer(Model):
    """One scripted VLM answer."""

    stamp: FiniteFloat = Field(ge=0, description="sensor time from which this answer is given")
    latency_s: FiniteFloat = Field(ge=0, description="simulated time the answer takes")
    proposals: list[Proposal] = Field(default_factory=list)


class ScriptError(ValueError):
    """A scenario file that cannot be used; the message names the file and the entry."""


def parse_script(data: Any, source: str = "<script>") -> list[ScriptedAnswer]:
    """Validate a loaded script (mapping with ``answers`` or a list) into its answers."""
    if isinstance(data, Mapping):
        if "answers" not in data:
            raise ScriptError(f"{source}: a script mapping needs an 'answers' list")
        data = data["answers"]
    if not isinstance(data, list):
        raise ScriptError(f"{source}: expected a list of answers, got {type(data).__name__}")
    answers: list[ScriptedAnswer] = []
    for k, entry in enumerate(data):
        try:
            answer = ScriptedAnswer.model_validate(entry)
        except ValidationError as err:
            stamp = entry.get("stamp", "?") if isinstance(entry, Mapping) else "?"
            problems = "; ".join(
                f"{'.'.join(str(p) for p in e['loc']) or 'entry'}: {e['msg']}" for e in err.errors()
            )
            raise ScriptError(f"{source}: answer {k} (stamp {stamp}): {problems}") from None
        if answers and answer.stamp < answers[-1].stamp:
            raise ScriptError(
                f"{source}: answer {k} (stamp {answer.stamp}) comes before the previous "
                f"answer's stamp {answers[-1].stamp}; stamps must not decrease"
            )
        answers.append(answer)
    return answers


class ScriptedVlmBackend(VlmBackend):
    """Replays a script's answers by sensor time.

    Give ``script_path`` (a YAML file) or ``script`` (the loaded content; ``source`` names it in
    errors). ``default_latency_s`` is the latency reported for the empty answer given before the
    first scripted one.
    """

    name = "scripted"

    def __init__(
        self,
        script_path: str | None = None,
        script: Any = None,
        default_latency_s: float = 0.0,
        source: str = "<script>",
    ):
        if (script_path is None) == (script is None):
            raise ValueError("give script_path or script, one of them")
        if script_path is not None:
            source = str(script_path)
            try:
                script = yaml.safe_load(Path(script_path).read_text())
            except (OSError, yaml.YAMLError) as err:
                raise ScriptError(f"{source}: cannot read the script: {err}") from None
        self.source = source
        self.answers = parse_script(script, source)
        self._stamps = [a.stamp for a in self.answers]
        self.default_latency_s = float(default_latency_s)

    def answer_at(self, stamp: float) -> ScriptedAnswer | None:
        """The last answer whose stamp is not after ``stamp`` (None before the first)."""
        i = bisect.bisect_right(self._stamps, stamp + 1e-9) - 1
        return self.answers[i] if i >= 0 else None

    def propose(self, image: RgbImage) -> VlmAnswer:
        answer = self.answer_at(image.stamp)
        if answer is None:
            return VlmAnswer(proposals=[], latency_s=self.default_latency_s)
        return VlmAnswer(
            proposals=[p.model_copy() for p in answer.proposals], latency_s=answer.latency_s
        )
