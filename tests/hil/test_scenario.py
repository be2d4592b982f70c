"""Fault scenarios: parsing and validation of the TOML files, mapping onto windows, clears and bursts."""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import can
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hil.faults import Window
from hil.protocol import ENCODER_ID, PWM_ID, family_ids
from hil.scenario import (
    BURST_DEFAULT,
    KEYS,
    KINDS,
    Event,
    Scenario,
    burst_frames,
    load_scenario,
    parse_scenario,
)

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = sorted((ROOT / "examples" / "scenarios").glob("*.toml"))
_chan = itertools.count()

ENCODER_IDS, PWM_IDS = family_ids("ENCODER"), family_ids("PWM")  # ENCODER, ENCODER2, ...; PWM, PWM2, ...


def _one(**event: object) -> Scenario:
    return parse_scenario({"event": [event]}, source="s.toml")


def _write(tmp_path: Path, text: str, name: str = "s.toml") -> Path:
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


# ---------------------------------------------------------------------------------------------- examples


def test_examples_exist() -> None:
    names = {p.name for p in EXAMPLES}
    assert {"encoder_loss.toml", "plant_stop.toml", "burst.toml"} <= names


@pytest.mark.parametrize("path", EXAMPLES, ids=lambda p: p.name)
def test_every_example_parses_and_names_its_command(path: Path) -> None:
    sc = load_scenario(path)
    assert sc.events and sc.source == str(path)
    assert len(sc.describe()) == len(sc.events)
    assert sc.check(4.0) == []  # every event starts within the documented 4 s run
    text = path.read_text(encoding="utf-8")
    rel = path.relative_to(ROOT).as_posix()
    assert f"dsptwin hil --seconds 4 --scenario {rel}" in text
    assert text.lstrip().startswith("# Rehearses:")


def test_encoder_loss_example_mapping() -> None:
    sc = load_scenario(ROOT / "examples" / "scenarios" / "encoder_loss.toml")
    assert sc.windows(4.0) == {"firmware": [], "plant": [Window(1.0, 1.5, ENCODER_IDS)]}
    assert sc.clear_times() == [2.0]
    assert sc.burst_count(1.2) == 0


def test_burst_example_counts() -> None:
    sc = load_scenario(ROOT / "examples" / "scenarios" / "burst.toml")
    assert sc.has_burst
    assert sc.windows(4.0) == {"firmware": [], "plant": []} and sc.clear_times() == []
    assert [sc.burst_count(t) for t in (0.999, 1.0, 1.499, 1.5, 2.0, 2.199, 2.2)] == [0, 4, 4, 0, 16, 16, 0]


# ---------------------------------------------------------------------------------------------- mapping

CUTS = [
    ("encoder_loss", "plant", ENCODER_IDS),
    ("pwm_loss", "firmware", PWM_IDS),
    ("plant_stop", "plant", None),
    ("firmware_stop", "firmware", None),
]


@pytest.mark.parametrize(("kind", "node", "ids"), CUTS)
def test_each_cut_maps_to_its_node_and_ids(kind: str, node: str, ids: frozenset[int] | None) -> None:
    sc = _one(at_s=1.0, kind=kind, duration_s=0.5)
    other = "plant" if node == "firmware" else "firmware"
    w = sc.windows(4.0)
    assert w[node] == [Window(1.0, 1.5, ids)] and w[other] == []
    assert sc.clear_times() == [] and sc.burst_count(1.2) == 0 and not sc.has_burst


def test_stops_cut_every_frame_of_the_node() -> None:
    (w,) = _one(at_s=0.0, kind="firmware_stop").windows(1.0)["firmware"]
    assert all(w.covers(0.5, fid) for fid in (PWM_ID, 0x700, 0x123))
    (w,) = _one(at_s=0.0, kind="encoder_loss").windows(1.0)["plant"]
    assert w.covers(0.5, ENCODER_ID) and not w.covers(0.5, PWM_ID)
    # an arm of more joints: the loss cuts every frame of the family (ENCODER2 at 0x101 ...), no PWM frame
    assert w.covers(0.5, 0x101) and not w.covers(0.5, 0x111) and not w.covers(0.5, 0x700)
    (w,) = _one(at_s=0.0, kind="pwm_loss").windows(1.0)["firmware"]
    assert w.covers(0.5, 0x111) and not w.covers(0.5, 0x101) and not w.covers(0.5, 0x700)


def test_no_duration_runs_to_the_end_and_windows_are_clipped() -> None:
    sc = parse_scenario({"event": [
        {"at_s": 0.2, "kind": "encoder_loss"},
        {"at_s": 0.5, "kind": "pwm_loss", "duration_s": 10.0},
        {"at_s": 1.0, "kind": "plant_stop", "duration_s": 0.1},  # exactly at the end: left out
        {"at_s": 3, "kind": "firmware_stop"},
    ]}, source="s.toml")
    w = sc.windows(1.0)
    assert w["plant"] == [Window(0.2, 1.0, ENCODER_IDS)]
    assert w["firmware"] == [Window(0.5, 1.0, PWM_IDS)]
    assert sc.windows(5.0)["firmware"][1] == Window(3.0, 5.0, None)
    warn = sc.check(1.0)
    assert len(warn) == 2 and "event 3" in warn[0] and "event 4" in warn[1] and "s.toml" in warn[0]
    assert sc.check(5.0) == []


def test_clear_fault_times_sorted_and_clipped() -> None:
    sc = parse_scenario({"event": [{"at_s": 2.5, "kind": "clear_fault"}, {"at_s": 1, "kind": "clear_fault"},
                                   {"at_s": 0.5, "kind": "encoder_loss", "duration_s": 0.1}]})
    assert sc.clear_times() == [1.0, 2.5]
    assert sc.clear_times(2.0) == [1.0]
    assert sc.windows(2.0)["plant"] == [Window(0.5, 0.6, ENCODER_IDS)]
    assert all(isinstance(t, float) for t in sc.clear_times())


def test_burst_defaults_and_overlaps_add() -> None:
    sc = parse_scenario({"event": [
        {"at_s": 1.0, "kind": "burst"},
        {"at_s": 1.5, "kind": "burst", "duration_s": 0.5, "frames_per_period": 7},
    ]})
    assert sc.events[0].frames_per_period == BURST_DEFAULT and sc.events[0].duration_s is None
    assert [sc.burst_count(t) for t in (0.5, 1.0, 1.5, 1.99, 2.0, 100.0)] == [0, 4, 11, 11, 4, 4]
    assert sc.windows(3.0) == {"firmware": [], "plant": []}


def test_describe_one_line_per_event() -> None:
    sc = parse_scenario({"event": [{"at_s": 1.0, "kind": k} for k in KINDS]})
    lines = sc.describe()
    assert len(lines) == len(KINDS)
    for i, (line, kind) in enumerate(zip(lines, KINDS, strict=True), 1):
        assert "\n" not in line and kind in line and line.lstrip().startswith(f"{i}.")
    assert "0x100" in lines[0] and "CLEAR_FAULT" in lines[-1] and "4 junk" in lines[KINDS.index("burst")]


def test_event_values_are_normalised() -> None:
    e = Event(at_s=1, kind="pwm_loss", duration_s=2)
    assert isinstance(e.at_s, float) and isinstance(e.duration_s, float) and e.end_s == 3.0
    assert Event(0.0, "clear_fault").end_s == 0.0 and not Event(0.0, "clear_fault").active(0.0)
    assert Event(0.0, "pwm_loss").end_s == math.inf
    with pytest.raises(AttributeError):
        e.at_s = 2.0  # type: ignore[misc]


# ---------------------------------------------------------------------------------------------- validation

EVENT_ERRORS = [
    ({"at_s": 1.0, "kind": "encoder_lost"}, ["kind = 'encoder_lost'", "did you mean 'encoder_loss'",
                                             "allowed: encoder_loss, pwm_loss"]),
    ({"at_s": 1.0, "kind": 3}, ["kind = 3", "string"]),
    ({"at_s": 1.0, "kind": "burst", "durration_s": 1.0}, ["unknown key 'durration_s'", "'duration_s'"]),
    ({"at": 1.0, "kind": "burst"}, ["unknown key 'at'", "'at_s'"]),
    ({"kind": "burst"}, ["missing key 'at_s'"]),
    ({"at_s": 1.0}, ["missing key 'kind'"]),
    ({"at_s": -0.1, "kind": "burst"}, ["at_s = -0.1", ">= 0"]),
    ({"at_s": math.inf, "kind": "burst"}, ["at_s = inf", "finite"]),
    ({"at_s": math.nan, "kind": "burst"}, ["at_s = nan", "finite"]),
    ({"at_s": True, "kind": "burst"}, ["at_s = True", "number"]),
    ({"at_s": "1.0", "kind": "burst"}, ["at_s = '1.0'", "number"]),
    ({"at_s": 1.0, "kind": "burst", "duration_s": 0}, ["duration_s = 0", "> 0"]),
    ({"at_s": 1.0, "kind": "burst", "duration_s": -1.0}, ["duration_s = -1.0", "> 0"]),
    ({"at_s": 1.0, "kind": "burst", "duration_s": math.inf}, ["duration_s = inf", "finite"]),
    ({"at_s": 1.0, "kind": "pwm_loss", "duration_s": False}, ["duration_s = False", "number"]),
    ({"at_s": 1.0, "kind": "clear_fault", "duration_s": 0.5}, ["duration_s = 0.5", "clear_fault", "instant"]),
    ({"at_s": 1.0, "kind": "burst", "frames_per_period": 0}, ["frames_per_period = 0", "1..50"]),
    ({"at_s": 1.0, "kind": "burst", "frames_per_period": 51}, ["frames_per_period = 51", "1..50"]),
    ({"at_s": 1.0, "kind": "burst", "frames_per_period": 4.0}, ["frames_per_period = 4.0", "integer"]),
    ({"at_s": 1.0, "kind": "burst", "frames_per_period": True}, ["frames_per_period = True", "integer"]),
    ({"at_s": 1.0, "kind": "pwm_loss", "frames_per_period": 4},
     ["frames_per_period = 4", "only for kind 'burst'"]),
]


@pytest.mark.parametrize(("event", "words"), EVENT_ERRORS)
def test_event_errors_name_file_event_field_and_value(event: dict, words: list[str]) -> None:
    doc = {"event": [{"at_s": 0.0, "kind": "clear_fault"}, event]}
    with pytest.raises(ValueError) as info:
        parse_scenario(doc, source="bad.toml")
    msg = str(info.value)
    assert msg.startswith("bad.toml: event 2: ") and "\n" not in msg
    for w in words:
        assert w in msg, (w, msg)


DOC_ERRORS = [
    ({}, "no events"),
    ({"event": []}, "no events"),
    ({"event": {"at_s": 1.0, "kind": "burst"}}, "array of tables"),
    ({"event": "burst"}, "array of tables"),
    ({"event": [1.0]}, "event 1: must be a table"),
    ({"events": [{"at_s": 1.0, "kind": "burst"}]}, "unknown top-level key 'events'"),
]


@pytest.mark.parametrize(("doc", "words"), DOC_ERRORS)
def test_document_errors(doc: dict, words: str) -> None:
    with pytest.raises(ValueError, match="^bad.toml: ") as info:
        parse_scenario(doc, source="bad.toml")
    assert words in str(info.value)


def test_direct_event_errors_name_the_field() -> None:
    with pytest.raises(ValueError, match=r"^at_s = -1: must be a finite number >= 0 s$"):
        Event(-1, "burst")
    with pytest.raises(ValueError, match=r"^kind = 'nope': unknown; allowed: encoder_loss, "):
        Event(0.0, "nope")
    with pytest.raises(ValueError, match="seconds = 0"):
        _one(at_s=0.0, kind="burst").windows(0)
    with pytest.raises(ValueError, match="seconds = nan"):
        _one(at_s=0.0, kind="burst").check(math.nan)


def test_load_errors_name_the_file_and_the_line(tmp_path: Path) -> None:
    p = _write(tmp_path, '[[event]]\nat_s = 1.0\nkind = "burst\n')
    with pytest.raises(ValueError, match=r"s\.toml: not a valid TOML file: .*line 3") as info:
        load_scenario(p)
    assert "\n" not in str(info.value)
    with pytest.raises(ValueError, match="not found"):
        load_scenario(tmp_path / "missing.toml")
    with pytest.raises(ValueError, match="is a directory"):
        load_scenario(tmp_path)
    with pytest.raises(ValueError, match=r"not a TOML file \(a scenario is a \.toml file\): not UTF-8"):
        load_scenario(_bin(tmp_path))
    j = _write(tmp_path, '{"event": []}', "s.json")
    with pytest.raises(ValueError, match=r"s\.json: not a valid TOML file \(a scenario is a \.toml file\)"):
        load_scenario(j)
    with pytest.raises(ValueError, match=r"s\.toml: no events"):
        load_scenario(_write(tmp_path, "# nothing\n"))
    with pytest.raises(ValueError, match=r"s\.toml: event 2: unknown key 'kinds' \(did you mean 'kind'\?\)"):
        load_scenario(_write(tmp_path, '[[event]]\nat_s = 0\nkind = "burst"\n'
                                       '[[event]]\nat_s = 1\nkinds = "x"\n'))
    with pytest.raises(ValueError, match=r"s\.toml: event 1: at_s = nan"):
        load_scenario(_write(tmp_path, '[[event]]\nat_s = nan\nkind = "burst"\n'))


def _bin(tmp_path: Path) -> Path:
    p = tmp_path / "x.bin"
    p.write_bytes(b"\xff\xfe\x00junk")
    return p


def test_event_must_be_a_table_in_toml(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match=r"s\.toml: event 1: must be a table"):
        load_scenario(_write(tmp_path, "event = [1, 2]\n"))
    with pytest.raises(ValueError, match=r"'event' = 3: must be an array of tables"):
        load_scenario(_write(tmp_path, "event = 3\n"))


@settings(max_examples=60, deadline=None)
@given(events=st.lists(st.fixed_dictionaries(
    {"at_s": st.floats(0.0, 10.0), "kind": st.sampled_from(KINDS)},
    optional={"duration_s": st.floats(1e-3, 10.0)}), min_size=1, max_size=8),
    seconds=st.floats(0.01, 8.0))
def test_windows_lie_in_the_run_and_inside_their_events(events: list[dict], seconds: float) -> None:
    for e in events:
        if e["kind"] == "clear_fault":
            e.pop("duration_s", None)
    sc = parse_scenario({"event": events})
    w = sc.windows(seconds)
    assert set(w) == {"firmware", "plant"}
    cuts = [e for e in sc.events if e.kind not in ("burst", "clear_fault") and e.at_s < seconds]
    assert sum(map(len, w.values())) == len(cuts)
    for win in (*w["firmware"], *w["plant"]):
        assert 0.0 <= win.t_start < win.t_end <= seconds
    assert all(t < seconds for t in sc.clear_times(seconds))
    assert len(sc.check(seconds)) == sum(e.at_s >= seconds for e in sc.events)
    for e in sc.events:
        if e.kind == "burst":
            assert sc.burst_count(e.at_s) >= e.frames_per_period


def test_unknown_key_always_names_a_valid_key() -> None:
    for key in ("x", "frames", "dur", "AT_S", "kindness"):
        with pytest.raises(ValueError) as info:
            _one(at_s=0.0, kind="burst", **{key: 1})
        assert any(f"did you mean {k!r}" in str(info.value) for k in KEYS), str(info.value)


# ---------------------------------------------------------------------------------------------- burst frames


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(0, 60))
def test_burst_frames_are_classic_can_and_deterministic(seed: int, n: int) -> None:
    frames = burst_frames(np.random.default_rng(seed), n)
    again = burst_frames(np.random.default_rng(seed), n)
    assert len(frames) == n
    for m, m2 in zip(frames, again, strict=True):
        assert isinstance(m, can.Message)
        assert 0 <= m.arbitration_id <= 0x7FF and not m.is_extended_id
        assert not (m.is_fd or m.is_remote_frame or m.is_error_frame)
        assert 0 <= m.dlc <= 8 and len(m.data) == m.dlc
        assert m.equals(m2, timestamp_delta=None)
        can.Message(arbitration_id=m.arbitration_id, is_extended_id=False, dlc=m.dlc, data=m.data,
                    check=True)  # python-can's own validation of a classic frame


def test_burst_frames_follow_the_documented_draws() -> None:
    frames = burst_frames(np.random.default_rng(5), 300)
    rng = np.random.default_rng(5)
    ids, dlcs = rng.integers(0, 2048, 300), rng.integers(0, 9, 300)
    data = rng.integers(0, 256, (300, 8), dtype=np.uint8)
    assert [m.arbitration_id for m in frames] == ids.tolist()
    assert [m.dlc for m in frames] == dlcs.tolist()
    assert all(bytes(m.data) == bytes(data[i, :m.dlc]) for i, m in enumerate(frames))
    assert {m.dlc for m in frames} == set(range(9))  # every DLC occurs
    assert burst_frames(np.random.default_rng(5), 0) == []
    assert burst_frames(np.random.default_rng(1), 3) != burst_frames(np.random.default_rng(2), 3)


def test_burst_ids_cover_the_protocol_ids() -> None:
    ids = {m.arbitration_id for m in burst_frames(np.random.default_rng(0), 40_000)}
    assert {ENCODER_ID, PWM_ID, 0x020, 0x700} <= ids and max(ids) <= 0x7FF


@pytest.mark.parametrize("n", [-1, 2.0, True, None])
def test_burst_frames_rejects_bad_counts(n: object) -> None:
    with pytest.raises(ValueError, match=f"n = {n!r}"):
        burst_frames(np.random.default_rng(0), n)  # type: ignore[arg-type]


# ---------------------------------------------------------------------------------------------- end to end


def test_encoder_loss_scenario_latches_the_watchdog(tmp_path: Path) -> None:
    from firmware.registry import make_firmware
    from hil.canrun import run_can

    sc = load_scenario(_write(tmp_path, '[[event]]\nat_s = 0.1\nkind = "encoder_loss"\n'))
    res = run_can(make_firmware("pid", "fixed"), seconds=0.5, interface="inproc",
                  channel=f"scenario-{next(_chan)}-{id(tmp_path)}", windows=sc.windows(0.5),
                  clear_fault_at=sc.clear_times())
    wd = res.summary["watchdog"]
    assert [e["event"] for e in wd["firmware_events"]] == ["latched"]
    assert wd["firmware_events"][0]["tick"] > 100
    assert wd["encoder_periods_missed"] == 400
    assert res.summary["frames"]["faults"]["plant"]["cut"] == {f"0x{ENCODER_ID:03X}": 400}
