"""Geometry's results as bus messages: one ``InstanceObservation`` per detection (SPEC: quality,
admission), with its modalities' terms and regions.

A region's message is built once however many fields carry it (a modality's region is often
also the admitted and the candidate region: ``RegionMsg.from_region`` keeps it per region).
The observation models are validated as usual:
pydantic's compiled validation costs no more than ``model_construct`` for them (5 vs 7 us).
Their region fields are set after validation, as plain attributes: a ``RegionMsg`` handed to a
model's constructor is validated again (its ``_inside`` scan included, some 10 us), although
it is kept as it is; the model ends up the same (fields, values and fields set).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from navpatch.shared.grid import Region
from navpatch.shared.messages import (
    Detection,
    InstanceObservation,
    ModalityObservation,
    RegionMsg,
)
from navpatch.shared.schemas import Modality

from .quality import Admission, ModalityQuality


@dataclass(frozen=True)
class Support:
    """One modality's result for one detection, before it becomes a message."""

    modality: Modality
    n_cand: int
    n_clu: int
    region: Region | None
    anchor_xy: np.ndarray | None


def _region_message(region: Region | None) -> RegionMsg | None:
    return None if region is None or region.is_empty else RegionMsg.from_region(region)


def instance_message(
    index: int,
    det: Detection,
    n_int: int,
    n_tot: int,
    supports: list[Support],
    qualities: list[ModalityQuality],
    admission: Admission,
) -> InstanceObservation:
    """The observation of one detection: per-modality terms and regions, the admitted region,
    the candidate region (union of every modality's region, for association) and the anchor of
    the best modality with a region."""
    msg = _region_message
    modalities = []
    for s, q, ok in zip(supports, qualities, admission.passed, strict=True):
        m = ModalityObservation(
            modality=s.modality,
            n_tot_px=n_tot,
            n_int_px=n_int,
            n_cand=s.n_cand,
            n_clu=s.n_clu,
            q_bnd=q.q_bnd,
            q_pts=q.q_pts,
            q_clu=q.q_clu,
            q=q.q,
            passed=ok,
            region=None,
        )
        m.region = msg(s.region)  # after validation (module docstring)
        modalities.append(m)
    with_region = [
        (q.q, k)
        for k, (q, s) in enumerate(zip(qualities, supports, strict=True))
        if s.region is not None and not s.region.is_empty
    ]
    candidate: Region | None = None
    if [k for _, k in with_region] == [k for k, ok in enumerate(admission.passed) if ok]:
        candidate = admission.region  # every modality with a region passed: the same union
    else:
        for _, k in with_region:
            r = supports[k].region
            candidate = r if candidate is None else candidate.union(r)
    anchor = None
    if with_region:
        best = max(with_region, key=lambda e: (e[0], -e[1]))[1]  # best q, first on a tie
        anchor = tuple(float(v) for v in supports[best].anchor_xy)
    out = InstanceObservation(
        detection_index=index,
        category=det.category,
        phrase=det.phrase,
        action=det.action,
        mode=det.mode,
        extent=det.extent,
        score=det.score,
        modalities=modalities,
        admitted=admission.admitted,
        region=None,
        candidate_region=None,
        weight=admission.weight,
        anchor_xy=anchor,
    )
    out.region = msg(admission.region)  # after validation (module docstring)
    out.candidate_region = msg(candidate)
    return out
