"""``bench_steps``: one committing frame's records laid out by hand, its steps worked out by hand
(the times are seconds on one clock; the steps are their differences, in ms)."""

import math

import pytest

from navpatch.bench_steps import STEPS, frame_steps, fresh_trace_dir, load_traces, steps_ms

KEYS = {"detections": "r/det", "observations": "r/obs", "patch_events": "r/ev"}
S = 30.25  # the frame's stamp

RECORDS = [
    # geometry: Detections arrived 10.0003, handler from 10.0004, decoded by 10.0007,
    # ObservationSet put at 10.0034
    ["handle", "r/det", S, 10.0003, 10.0004, 10.0007, 10.0036],
    ["put", "r/obs", S, 10.0034, 10.0035, None],
    # patches: arrived 10.0038, handler from 10.0039, decoded by 10.0044; a REVOKE put first,
    # then two COMMITs
    ["handle", "r/obs", S, 10.0038, 10.0039, 10.0044, 10.0070],
    ["put", "r/ev", S, 10.0045, 10.0046, "REVOKE"],
    ["put", "r/ev", S, 10.0060, 10.0061, "COMMIT"],
    ["put", "r/ev", S, 10.0063, 10.0064, "COMMIT"],
    # another frame's records, which must not be taken for this one's
    ["handle", "r/det", 30.5, 11.0, 11.1, 11.15, 11.2],
    ["put", "r/ev", 30.0, 9.0, 9.1, "COMMIT"],
]
FRAME = (S, 10.0000, 10.0066)  # the bench put the Detections at 10.0 and got a COMMIT at 10.0066


def test_the_steps_of_a_frame_worked_out_by_hand():
    steps = frame_steps([FRAME], RECORDS, KEYS)
    want_ms = {"to_geometry": 0.3, "geometry_handover": 0.1, "geometry_decode": 0.3,
               "geometry_compute": 2.7, "to_patches": 0.4, "patches_handover": 0.1,
               "patches_decode": 0.5, "patches_compute": 1.6, "to_bench": 0.6,
               "total": 6.6}  # fmt: skip
    assert set(steps) == {*STEPS, "total"}
    for name, ms in want_ms.items():
        assert steps[name] == [pytest.approx(ms * 1e-3, abs=1e-9)], name
    assert math.isclose(sum(steps[s][0] for s in STEPS), steps["total"][0], abs_tol=1e-12)


def test_a_frame_missing_a_record_is_left_out_and_counted():
    no_commit = [r for r in RECORDS if r[-1] != "COMMIT" or r[2] != S]
    frames = [FRAME, (30.5, 10.9, 11.5)]  # the second has no ObservationSet put nor commit
    assert frame_steps(frames, no_commit, KEYS)["total"] == []
    result = steps_ms(frames, RECORDS, KEYS)
    assert result["frames"] == {"committing": 2, "traced": 1}
    assert result["total"]["n"] == 1 and result["total"]["median"] == pytest.approx(6.6)


def test_a_run_with_no_traced_frame_is_an_error():
    with pytest.raises(RuntimeError, match="none of 1 committing frames"):
        steps_ms([FRAME], [], KEYS)


def test_a_trace_dir_reused_keeps_no_stale_records(tmp_path):
    stale = '{"argv": [], "records": [["put", "k", 1.0, 0, 0, null]]}'
    (tmp_path / "trace-1.json").write_text(stale)
    (tmp_path / "config.json").write_text("{}")
    assert load_traces(fresh_trace_dir(tmp_path)) == []
    assert (tmp_path / "config.json").exists()
    assert fresh_trace_dir(tmp_path / "new") == tmp_path / "new"  # not there yet: nothing to do
