"""Tests of the MCAP event log (eaa_cli/events.py): schemas, bytes, filters, crashes, summaries."""

from __future__ import annotations

import dataclasses
import datetime
import json
import logging
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from _kill_writer import STEPS_PER_EPISODE, episode_events
from mcap.reader import make_reader
from mcap.records import Chunk
from mcap.stream_reader import StreamReader
from mcap.writer import Writer

from eaa_cli.errors import (
    ArtifactNotFoundError,
    ConfigError,
    CorruptArtifactError,
    UnknownNameError,
)
from eaa_cli.events import (
    EVENT_TYPES,
    NS_PER_CLOCK,
    TIME_EPOCH_NS,
    Advice,
    Condition,
    Episode,
    Eval,
    EventWriter,
    ExplanationEvent,
    Reject,
    Reuse,
    WriterLog,
    format_event,
    format_path,
    json_schema,
    open_log,
    read_events,
    summarize,
)

ACTIONS = ["up", "right", "down", "left", "triage", "dig"]
VICTIM = Condition(
    feature_idx=5, feature_name="room 2: victim seen", op=">", threshold=0.5, value=1.0
)
RUBBLE = Condition(
    feature_idx=9, feature_name="room 2: rubble seen", op="<=", threshold=0.5, value=0.0
)

# One event of every type, with the clock it is written at (two share clock 7).
ONE_OF_EACH = [
    (
        7,
        Advice(
            episode=1,
            step=3,
            agent="medic",
            heuristic="importance",
            importance=6.25,
            teacher_action=4,
            student_action=0,
            executed_action=4,
            budget_left=87,
            explanation_attached=True,
        ),
    ),
    (
        7,
        ExplanationEvent(
            episode=1,
            step=3,
            agent="medic",
            tree_id="3f9c2a1b7d04",
            leaf_id=11,
            conditions=[VICTIM, RUBBLE],
            leaf_action=4,
            leaf_action_name="triage",
            confidence=0.96875,
            stored=True,
        ),
    ),
    (8, Reuse(episode=1, step=4, agent="engineer", leaf_id=2, action=5, explanation_ids=[0, 3])),
    (
        9,
        Reject(
            episode=1,
            step=5,
            agent="engineer",
            reason="feature_not_applicable",
            features=["room 2: rubble seen"],
            source="advice",
        ),
    ),
    (
        9,
        Episode(
            episode=1,
            episode_return=10.0,
            length=6,
            epsilon=0.25,
            budget_left=86,
            internal_model_size=3,
            terminated=True,
            extra={"critic_loss": 0.5},
        ),
    ),
    (
        9,
        Eval(
            episode=2,
            n_episodes=2,
            mean_return=7.5,
            std_return=2.5,
            mean_length=10.0,
            mode="policy",
            returns=[5.0, 10.0],
        ),
    ),
]


def write_log(path: Path, events, *, metadata=None, flush_every: int | None = None) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    with EventWriter(path, metadata=metadata) as w:
        for i, (clock, event) in enumerate(events):
            w.write(event, clock=clock)
            if flush_every and (i + 1) % flush_every == 0:
                w.flush()
    return path


def expected_dicts(events) -> list[tuple[str, dict]]:
    """(topic, asdict + log_time) with the log times the clock rule gives."""
    out, last_clock, seq = [], None, 0
    for clock, event in events:
        seq = seq + 1 if clock == last_clock else 0
        last_clock = clock
        out.append((event.TOPIC, {**dataclasses.asdict(event), "log_time": clock * 1000 + seq}))
    return out


# --------------------------------------------------------------------------------------------------
# schemas


def test_registry_maps_topics_to_versioned_dataclasses():
    assert EVENT_TYPES.names() == [
        "/episode",
        "/eval",
        "/advice",
        "/explanation",
        "/reuse",
        "/reject",
    ]
    for topic, cls in EVENT_TYPES.items():
        assert cls.TOPIC == topic
        version = "v2" if cls is Reuse else "v1"  # Reuse.v2 added the advice-memory key
        name = cls.__name__.removesuffix("Event")  # ExplanationEvent keeps eaa.Explanation.v1
        assert cls.SCHEMA_NAME == f"eaa.{name}.{version}"
        assert cls.__dataclass_params__.frozen
        assert all(f.kw_only for f in dataclasses.fields(cls))


def test_json_schema_generated_from_fields():
    s = json_schema(Advice)
    assert s["title"] == "eaa.Advice.v1" and s["type"] == "object"
    assert s["required"] == [f.name for f in dataclasses.fields(Advice)]
    assert s["properties"]["teacher_action"]["type"] == "integer"
    assert s["properties"]["explanation_attached"]["type"] == "boolean"
    assert s["properties"]["importance"]["type"] == ["number", "null"]  # NaN -> null policy
    assert s["properties"]["no_explanation_reason"]["enum"] == [
        "low_confidence",
        "tree_disagrees",
        "network_disagrees",
        None,
    ]
    cond = json_schema(ExplanationEvent)["properties"]["conditions"]
    assert cond["type"] == "array"
    assert cond["items"]["properties"]["op"] == {
        "type": "string",
        "enum": ["<=", ">"],
        "description": "'<=' goes left in the tree, '>' goes right",
    }
    assert cond["items"]["required"] == ["feature_idx", "feature_name", "op", "threshold", "value"]
    assert json_schema(Eval)["properties"]["mode"]["enum"] == ["policy", "deployed", "legacy"]
    assert json_schema(Reject)["properties"]["source"]["enum"] == ["advice", "internal_model"]
    assert json_schema(Episode)["properties"]["extra"] == {
        "type": "object",
        "additionalProperties": {"type": ["number", "null"]},
        "description": "learner statistics such as critic_loss",
    }
    assert json_schema(Episode)["properties"]["budget_left"]["type"] == ["integer", "null"]
    assert "episode_return" in json_schema(Episode)["required"]


# --------------------------------------------------------------------------------------------------
# writer / round trip


def test_round_trip_every_event_type(tmp_path):
    path = write_log(tmp_path / "events.mcap", ONE_OF_EACH, metadata={"seed": "3"})
    assert list(read_events(path)) == expected_dicts(ONE_OF_EACH)
    # two events at clock 7 keep their order through log_time = clock * 1000 + k
    assert [e["log_time"] for _, e in read_events(path)] == [7000, 7001, 8000, 9000, 9001, 9002]


def test_file_records_schemas_channels_and_zstd_chunks(tmp_path):
    path = write_log(tmp_path / "events.mcap", ONE_OF_EACH, flush_every=2)
    with open(path, "rb") as f:
        reader = make_reader(f)
        header = reader.get_header()
        assert (header.profile, header.library) == ("eaa", "eaa")
        summary = reader.get_summary()
        schemas = {s.name: s for s in summary.schemas.values()}
        assert sorted(schemas) == sorted(cls.SCHEMA_NAME for _, cls in EVENT_TYPES.items())
        for name, s in schemas.items():
            assert s.encoding == "jsonschema"
            assert json.loads(s.data)["title"] == name
        # registered lazily, in first-use order
        assert [c.topic for c in summary.channels.values()] == [e.TOPIC for _, e in ONE_OF_EACH]
        assert {c.message_encoding for c in summary.channels.values()} == {"json"}
        assert summary.statistics.message_count == 6
        assert summary.statistics.chunk_count == 3  # flush after every 2 events
        assert {ci.compression for ci in summary.chunk_indexes} == {"zstd"}
        messages = [m for _, _, m in reader.iter_messages()]
        assert [m.sequence for m in messages] == [1, 2, 3, 4, 5, 6]
        assert all(m.publish_time == m.log_time for m in messages)
        metadata = list(reader.iter_metadata())
        assert [(m.name, m.metadata) for m in metadata] == [
            ("eaa.run", {}),
            ("eaa.time", {"epoch_ns": str(TIME_EPOCH_NS), "ns_per_log_time": "1000"}),
        ]
    with open(path, "rb") as f:  # the chunk records themselves say zstd
        chunks = [r for r in StreamReader(f, emit_chunks=True).records if isinstance(r, Chunk)]
    assert [c.compression for c in chunks] == ["zstd"] * 3


def test_file_times_are_a_timeline_from_2020_and_the_reader_gives_the_logical_clock(tmp_path):
    path = tmp_path / "events.mcap"
    with EventWriter(path) as w:
        w.write(Episode(episode=0, episode_return=0.0, length=3, terminated=True), clock=7)
        w.write(Episode(episode=1, episode_return=0.0, length=3, terminated=True), clock=7)
        w.write(Episode(episode=2, episode_return=0.0, length=3, terminated=True), clock=9)
    with open(path, "rb") as f:
        reader = make_reader(f)
        raw = [m.log_time for _, _, m in reader.iter_messages()]
        start = reader.get_summary().statistics.message_start_time
    # 2020-01-01 + 1 ms per env step + 1 µs per earlier event at the step: a viewer's timeline
    assert raw == [
        TIME_EPOCH_NS + 7 * NS_PER_CLOCK,
        TIME_EPOCH_NS + 7 * NS_PER_CLOCK + 1000,
        TIME_EPOCH_NS + 9 * NS_PER_CLOCK,
    ]
    assert start == raw[0]
    assert datetime.datetime.fromtimestamp(start / 1e9, tz=datetime.UTC).year == 2020
    assert [e["log_time"] for _, e in read_events(path)] == [7000, 7001, 9000]


def test_payload_is_compact_sorted_json(tmp_path):
    event = Reuse(episode=0, step=1, agent="medic", leaf_id=3, action=4, explanation_ids=[1, 2])
    path = write_log(tmp_path / "events.mcap", [(1, event)])
    with open(path, "rb") as f:
        [(_, _, message)] = list(make_reader(f).iter_messages())
    assert message.data == (
        b'{"action":4,"agent":"medic","episode":0,"explanation_ids":[1,2],"leaf_id":3,'
        b'"memory_key":null,"step":1}'
    )


def test_reuse_v1_logs_stay_readable(tmp_path):
    """Runs written before Reuse.v2 (no memory key) still read back, under the /reuse topic."""
    from eaa_cli.events import ReuseV1

    old = ReuseV1(episode=0, step=1, agent="medic", leaf_id=3, action=4, explanation_ids=[1])
    path = write_log(tmp_path / "events.mcap", [(1, old)])
    [(topic, event)] = list(read_events(path))
    assert topic == "/reuse" and event["leaf_id"] == 3 and "memory_key" not in event
    assert summarize(path)["counts"]["/reuse"] == 1


def test_same_events_give_byte_identical_files(tmp_path):
    meta = {"seed": "0", "config_sha256": "ab12", "env": "usar_simple_4_room"}
    a = write_log(tmp_path / "a" / "events.mcap", ONE_OF_EACH, metadata=meta, flush_every=1)
    b = write_log(
        tmp_path / "b" / "events.mcap",
        ONE_OF_EACH,
        metadata=dict(reversed(meta.items())),
        flush_every=1,
    )
    assert a.read_bytes() == b.read_bytes()
    c = write_log(tmp_path / "c.mcap", ONE_OF_EACH, metadata={"seed": "1"}, flush_every=1)
    assert a.read_bytes() != c.read_bytes()
    assert open_log(a).metadata == dict(sorted(meta.items()))


@pytest.mark.parametrize("cache", [4096, 3])
def test_write_reuse_writes_the_bytes_of_a_reuse_event(tmp_path, monkeypatch, cache):
    import eaa_cli.events.log as log_module

    monkeypatch.setattr(log_module, "_REUSE_CACHE", cache)  # 3: the cache is cleared and refilled
    rng = np.random.default_rng(0)
    calls = []
    for k in range(400):
        memory = rng.random() < 0.3
        calls.append(
            {
                "episode": int(rng.integers(0, 10**7)) if k % 7 else np.int64(k),
                "step": int(rng.integers(0, 200)),
                "agent": str(rng.choice(["medic", "engineer", 'a "quoted" agent'])),
                "leaf_id": -1 if memory else int(rng.integers(0, 6)),
                "action": np.int64(rng.integers(0, 6)) if k % 5 == 0 else int(rng.integers(0, 6)),
                "explanation_ids": [] if memory else [int(x) for x in rng.integers(0, 4, k % 3)],
                "memory_key": f"{int(rng.integers(0, 4)):012x}" if memory else None,
                "clock": 3 * k + int(rng.integers(0, 2)),
            }
        )
    events = [(c["clock"], Reuse(**{k: v for k, v in c.items() if k != "clock"})) for c in calls]
    last = Episode(episode=0, episode_return=0.0, length=3, terminated=True)
    slow = write_log(tmp_path / "slow.mcap", events, flush_every=1)
    fast_path = tmp_path / "fast.mcap"
    with EventWriter(fast_path, metadata={"seed": "0"}) as w:
        log = WriterLog(w)
        for c in calls:
            log.reuse(**c)
        log(last, clock=calls[-1]["clock"] + 1)
    with EventWriter(tmp_path / "slow2.mcap", metadata={"seed": "0"}) as w:
        for clock, event in events:
            w.write(event, clock=clock)
        w.write(last, clock=calls[-1]["clock"] + 1)
    assert fast_path.read_bytes() == (tmp_path / "slow2.mcap").read_bytes()
    assert [e for _, e in read_events(slow)] == [e for _, e in read_events(fast_path)][:-1]
    with EventWriter(tmp_path / "bad.mcap") as w, pytest.raises(TypeError, match="must be an int"):
        w.write_reuse(
            episode=0, step=0, agent="medic", leaf_id=1, action=2.0, explanation_ids=[], clock=0
        )


@pytest.mark.parametrize("cache", [4096, 2])
def test_write_reject_writes_the_bytes_of_a_reject_event(tmp_path, monkeypatch, cache):
    import eaa_cli.events.log as log_module

    monkeypatch.setattr(log_module, "_REUSE_CACHE", cache)  # 2: the cache is cleared and refilled
    rng = np.random.default_rng(1)
    names = ["room 0: rubble seen", "room 2: rubble seen", 'a "quoted" feature']
    calls = []
    for k in range(300):
        calls.append(
            {
                "episode": int(rng.integers(0, 10**7)) if k % 7 else np.int64(k),
                "step": int(rng.integers(0, 200)) if k % 4 else np.int32(k % 50),
                "agent": str(rng.choice(["medic", "engineer"])),
                "reason": str(rng.choice(["target_only", "source_only"])),
                "features": tuple(sorted(rng.choice(names, int(rng.integers(1, 3)), False))),
                "source": str(rng.choice(["advice", "internal_model"])),
                "clock": 3 * k + int(rng.integers(0, 2)),
            }
        )
    reuse = {"leaf_id": 2, "action": 1, "explanation_ids": [0], "memory_key": None}
    with EventWriter(tmp_path / "fast.mcap", metadata={"seed": "0"}) as w:
        log = WriterLog(w)
        for k, c in enumerate(calls):
            log.reject(**c)
            if k % 3 == 0:  # interleaved with /reuse, whose payloads share the cache
                log.reuse(episode=k, step=1, agent="medic", clock=c["clock"], **reuse)
    with EventWriter(tmp_path / "slow.mcap", metadata={"seed": "0"}) as w:
        for k, c in enumerate(calls):
            fields = {key: v for key, v in c.items() if key != "clock"}
            w.write(Reject(**{**fields, "features": list(c["features"])}), clock=c["clock"])
            if k % 3 == 0:
                w.write(Reuse(episode=k, step=1, agent="medic", **reuse), clock=c["clock"])
    assert (tmp_path / "fast.mcap").read_bytes() == (tmp_path / "slow.mcap").read_bytes()
    got = [e for topic, e in read_events(tmp_path / "fast.mcap") if topic == "/reject"]
    assert [(e["episode"], e["features"]) for e in got] == [
        (int(c["episode"]), list(c["features"])) for c in calls
    ]
    with EventWriter(tmp_path / "bad.mcap") as w, pytest.raises((TypeError, ValueError)):
        w.write_reject(
            episode=0, step=0, agent="medic", reason="x", features=[], source="teacher", clock=0
        )


def test_nan_and_inf_are_written_as_null_and_numpy_scalars_as_numbers(tmp_path):
    event = Episode(
        episode=np.int64(2),
        episode_return=np.float32(0.5),
        length=np.int32(15),
        epsilon=float("nan"),
        terminated=np.bool_(False),
        extra={"critic_loss": float("inf"), "actor_loss": np.float64(-1.25)},
    )
    path = write_log(tmp_path / "events.mcap", [(0, event)])
    [(topic, got)] = list(read_events(path))
    assert topic == "/episode"
    assert got == {
        "episode": 2,
        "episode_return": 0.5,
        "length": 15,
        "epsilon": None,
        "budget_left": None,
        "internal_model_size": None,
        "terminated": False,
        "extra": {"critic_loss": None, "actor_loss": -1.25},
        "log_time": 0,
    }


def test_conditions_may_be_mappings(tmp_path):
    as_dict = dataclasses.asdict(VICTIM)
    event = ExplanationEvent(
        episode=0,
        step=0,
        agent="medic",
        tree_id="t",
        leaf_id=1,
        conditions=[as_dict],
        leaf_action=4,
        leaf_action_name="triage",
        confidence=1.0,
        stored=False,
    )
    path = write_log(tmp_path / "events.mcap", [(0, event)])
    [(_, got)] = list(read_events(path))
    assert got["conditions"] == [as_dict]


def test_writer_contract_violations(tmp_path):
    reuse = Reuse(episode=0, step=0, agent="medic", leaf_id=0, action=0, explanation_ids=[])
    w = EventWriter(tmp_path / "events.mcap")
    assert not (tmp_path / "events.mcap").exists()  # the constructor does no I/O
    with pytest.raises(AssertionError, match="call open"):
        w.write(reuse, clock=0)
    with w:
        w.write(reuse, clock=5)
        with pytest.raises(AssertionError, match="clock went backwards: 4 after 5"):
            w.write(reuse, clock=4)
        with pytest.raises(TypeError, match="not an event type"):
            w.write(VICTIM, clock=5)
        bad_op = Condition(feature_idx=0, feature_name="x", op="<", threshold=0.0, value=0.0)
        bad = dataclasses.replace(ONE_OF_EACH[1][1], conditions=[bad_op])
        with pytest.raises(TypeError, match=r"eaa.Explanation.v1.conditions\[\].op must be one of"):
            w.write(bad, clock=5)
        with pytest.raises(TypeError, match=r"eaa.Reuse.v2.action must be an int; got 1.5"):
            w.write(dataclasses.replace(reuse, action=1.5), clock=5)
    w.close()  # idempotent
    with pytest.raises(Exception, match="'chunk_size' must be an int >= 1; got 0."):
        EventWriter(tmp_path / "x.mcap", chunk_size=0)


# --------------------------------------------------------------------------------------------------
# reader


def test_filter_by_topic_episode_and_agent(tmp_path):
    pairs = [dataclasses.replace(e, episode=ep) for ep in (0, 1) for _, e in ONE_OF_EACH]
    events = list(enumerate(pairs))
    path = write_log(tmp_path / "events.mcap", events)
    assert [t for t, _ in read_events(path, topics=["/advice", "reuse"])] == [
        "/advice",
        "/reuse",
    ] * 2
    assert [t for t, _ in read_events(path, topics="/episode")] == ["/episode", "/episode"]
    got = list(read_events(path, episode=1))
    assert [t for t, _ in got] == [e.TOPIC for _, e in ONE_OF_EACH]
    assert {e["episode"] for _, e in got} == {1}
    assert [t for t, _ in read_events(path, agent="engineer")] == ["/reuse", "/reject"] * 2
    assert [t for t, _ in read_events(path, agent="medic", episode=0, topics=["/explanation"])] == [
        "/explanation"
    ]
    log = open_log(path)
    assert [e["log_time"] for _, e in log.iter(topics=["/eval"], episode=1)] == [11000]
    with pytest.raises(
        UnknownNameError, match="unknown event topic '/advise'. Did you mean '/advice'"
    ):
        read_events(path, topics=["advise"])


def test_open_log_complete_metadata_counts(tmp_path):
    path = write_log(tmp_path / "events.mcap", ONE_OF_EACH * 1, metadata={"seed": "3"})
    log = open_log(path)
    assert log.complete is True
    assert log.metadata == {"seed": "3"}
    assert log.counts == {
        "/advice": 1,
        "/episode": 1,
        "/eval": 1,
        "/explanation": 1,
        "/reject": 1,
        "/reuse": 1,
    }


def _start_writer(path: Path, n_flushed: int) -> subprocess.Popen:
    script = Path(__file__).with_name("_kill_writer.py")
    return subprocess.Popen(
        [sys.executable, str(script), str(path), str(n_flushed)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )


def test_killed_writer_keeps_every_flushed_episode(tmp_path):
    path, n_flushed = tmp_path / "events.mcap", 3
    progress = Path(f"{path}.progress")
    proc = _start_writer(path, n_flushed)
    try:
        deadline = time.monotonic() + 25
        while not (progress.exists() and progress.read_text() == str(n_flushed)):
            assert proc.poll() is None, f"writer died: {proc.stderr.read().decode()}"
            assert time.monotonic() < deadline, "writer did not report its flushes in 25 s"
            time.sleep(0.02)
        time.sleep(0.1)  # let it write the unflushed episode into its open chunk
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == -signal.SIGKILL

    log = open_log(path)
    assert log.complete is False
    assert log.metadata == {"run": "crash-test"}
    flushed = [pair for ep in range(n_flushed) for pair in episode_events(ep)]
    got = list(read_events(path))
    assert got == expected_dicts(flushed)  # all flushed events, well-formed; none of episode 3
    n_steps = n_flushed * STEPS_PER_EPISODE
    assert log.counts == {"/advice": n_steps, "/episode": n_flushed, "/explanation": n_steps}
    s = summarize(path)
    assert (s["complete"], s["n_episodes"], s["last_return"]) == (False, 3, 2.0)
    assert [e["step"] for _, e in read_events(path, episode=2, topics="/advice")] == [0, 1, 2, 3, 4]


def test_truncated_and_broken_files(tmp_path, caplog):
    events = [pair for ep in range(3) for pair in episode_events(ep)]
    path = write_log(tmp_path / "events.mcap", events, flush_every=2 * STEPS_PER_EPISODE + 1)
    with open(path, "rb") as f:
        chunk_indexes = make_reader(f).get_summary().chunk_indexes
    assert len(chunk_indexes) == 3  # one chunk per episode
    data = path.read_bytes()
    third = chunk_indexes[2]
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: third.chunk_start_offset + third.chunk_length // 2])  # mid-chunk
    with caplog.at_level(logging.WARNING, logger="eaa_cli.events"):
        log = open_log(cut)
    assert log.complete is False
    assert "was not finished" in caplog.text
    assert list(log.iter()) == expected_dicts(events)[: 2 * (2 * STEPS_PER_EPISODE + 1)]
    # cut inside the summary: every message is still there
    cut.write_bytes(data[:-40])
    assert open_log(cut).complete is False
    assert list(read_events(cut)) == expected_dicts(events)
    # killed before anything reached the disk
    for n in (0, 5, 8):
        cut.write_bytes(data[:n])
        assert list(read_events(cut)) == []
        assert open_log(cut).counts == {}
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"not an mcap file")
    with pytest.raises(CorruptArtifactError, match="bad.mcap is not an MCAP event log"):
        open_log(bad)
    with pytest.raises(ArtifactNotFoundError, match="no event log at"):
        read_events(tmp_path / "missing.mcap")


def test_reader_dispatches_on_schema_name(tmp_path, caplog):
    """A future schema version on the same topic is skipped (with a warning), not misread."""
    path = tmp_path / "events.mcap"
    with open(path, "wb") as f:
        w = Writer(f)
        w.start(profile="eaa", library="eaa")
        for name in ("eaa.Reuse.v1", "eaa.Reuse.v99"):
            sid = w.register_schema(name=name, encoding="jsonschema", data=b"{}")
            cid = w.register_channel(topic="/reuse", message_encoding="json", schema_id=sid)
            payload = dataclasses.asdict(ONE_OF_EACH[2][1]) | {"new_field": 1}
            w.add_message(cid, log_time=sid, data=json.dumps(payload).encode(), publish_time=sid)
        w.finish()
    with caplog.at_level(logging.WARNING, logger="eaa_cli.events"):
        got = list(read_events(path))
    assert [e["log_time"] for _, e in got] == [1]
    assert "unknown schema 'eaa.Reuse.v99'" in caplog.text


# --------------------------------------------------------------------------------------------------
# summaries and formatting


def _advice(clock_budget: int, agent: str, heuristic: str, reason: str | None) -> Advice:
    return Advice(
        episode=0,
        step=0,
        agent=agent,
        heuristic=heuristic,
        importance=1.0,
        teacher_action=4,
        student_action=0,
        executed_action=4,
        budget_left=clock_budget,
        explanation_attached=reason is None,
        no_explanation_reason=reason,
    )


def _episode(ep: int, ret: float, budget: int | None) -> Episode:
    return Episode(episode=ep, episode_return=ret, length=3, budget_left=budget, terminated=True)


def _eval(ep: int, mode: str, mean: float) -> Eval:
    return Eval(
        episode=ep,
        n_episodes=1,
        mean_return=mean,
        std_return=0.0,
        mean_length=3.0,
        mode=mode,
        returns=[mean],
    )


def _reuse(agent: str) -> Reuse:
    return Reuse(episode=0, step=0, agent=agent, leaf_id=1, action=4, explanation_ids=[0])


def _reject(reason: str, source: str) -> Reject:
    return Reject(episode=0, step=0, agent="engineer", reason=reason, features=[], source=source)


def _explanation(stored: bool) -> ExplanationEvent:
    return dataclasses.replace(ONE_OF_EACH[1][1], stored=stored)


HAND_BUILT = [
    (0, _advice(9, "medic", "early", None)),
    (0, _explanation(True)),
    (1, _advice(8, "engineer", "importance", "low_confidence")),
    (1, _reject("feature_not_applicable", "advice")),
    (2, _reuse("medic")),
    (2, _episode(0, 1.0, 8)),
    (3, _advice(7, "medic", "early", None)),
    (3, _explanation(False)),
    (4, _reuse("engineer")),
    (4, _reject("rubble", "internal_model")),
    (4, _episode(1, -2.0, 7)),
    (4, _eval(2, "policy", 2.0)),
    (5, _advice(6, "medic", "importance", "tree_disagrees")),
    (5, _reject("feature_not_applicable", "advice")),
    (5, _episode(2, float("nan"), None)),
    (6, _reuse("medic")),
    (6, _episode(3, 4.5, 5)),
    (6, _eval(4, "policy", 3.0)),
    (6, _eval(4, "deployed", 2.5)),
]


def test_summarize_hand_built_log(tmp_path):
    path = write_log(tmp_path / "events.mcap", HAND_BUILT, metadata={"seed": "7"}, flush_every=5)
    s = summarize(path)
    assert s == {
        "complete": True,
        "metadata": {"seed": "7"},
        "counts": {
            "/advice": 4,
            "/episode": 4,
            "/eval": 3,
            "/explanation": 2,
            "/reject": 3,
            "/reuse": 3,
        },
        "n_messages": 19,
        "n_episodes": 4,
        "first_return": 1.0,
        "last_return": 4.5,
        "mean_return": pytest.approx((1.0 - 2.0 + 4.5) / 3),  # the NaN (null) return is skipped
        "max_return": 4.5,
        "eval": {"deployed": {4: 2.5}, "policy": {2: 2.0, 4: 3.0}},
        "advice_per_agent": {"engineer": 1, "medic": 3},
        "advice_per_heuristic": {"early": 2, "importance": 2},
        "explanations_attached": 2,
        "no_explanation_reasons": {"low_confidence": 1, "tree_disagrees": 1},
        "n_explanations": 2,
        "explanations_stored": 1,
        "reuse_per_agent": {"engineer": 1, "medic": 2},
        "rejects_per_reason": {"feature_not_applicable": 2, "rubble": 1},
        "last_budget_left": 5,
        "budget_exhaustion_episode": None,  # 8, 7, null, 5: never 0
        "reuse_rate": 3 / (4 * 3 * 2),  # 3 reuses over 4 episodes x 3 steps x 2 agents seen
    }


def test_summarize_budget_exhaustion_and_reuse_rate(tmp_path):
    events = [
        (1, ONE_OF_EACH[0][1]),  # an /advice event
        (3, _episode(0, 1.0, 2)),
        (6, _episode(1, 1.0, 0)),  # ran out during episode index 1: 2 episodes done
        (9, _episode(2, 1.0, 0)),
    ]
    s = summarize(write_log(tmp_path / "e.mcap", events, metadata={"agents": "medic,engineer"}))
    assert s["budget_exhaustion_episode"] == 2
    assert s["reuse_rate"] == 0.0
    no_advice = [(3, _episode(0, 1.0, 0))]  # budget 0 from the start is not "exhausted"
    assert summarize(write_log(tmp_path / "f.mcap", no_advice))["budget_exhaustion_episode"] is None


def test_summarize_empty_log(tmp_path):
    s = summarize(write_log(tmp_path / "events.mcap", []))
    assert s["complete"] is True and s["n_messages"] == 0 and s["n_episodes"] == 0
    assert s["first_return"] is None and s["mean_return"] is None and s["last_budget_left"] is None
    assert s["counts"] == dict.fromkeys(sorted(EVENT_TYPES.names()), 0)


def test_format_path_matches_the_documented_form():
    assert (
        format_path([VICTIM, RUBBLE], "triage", 0.97)
        == "room 2: victim seen > 0.5 AND room 2: rubble seen <= 0.5 -> triage (0.97)"
    )
    assert format_path([], "up", 1.0) == "true -> up (1.00)"
    odd = dataclasses.replace(VICTIM, threshold=0.30000001192092896)  # a float32 threshold
    assert (
        format_path([dataclasses.asdict(odd)], "dig", 0.5)
        == "room 2: victim seen > 0.3 -> dig (0.50)"
    )


def test_format_event_lines(tmp_path):
    advice = dataclasses.replace(ONE_OF_EACH[0][1], episode=12, importance=6.41)
    assert (
        format_event("/advice", advice, action_names=ACTIONS)
        == "ep 12 step 3 medic: advice triage (student: up) importance 6.41, budget 87 left"
    )
    assert (
        format_event("/advice", advice)
        == "ep 12 step 3 medic: advice 4 (student: 0) importance 6.41, budget 87 left"
    )
    declined = dataclasses.replace(
        advice,
        agent="engineer",
        executed_action=0,
        explanation_attached=False,
        no_explanation_reason="low_confidence",
    )
    assert format_event("/advice", declined, action_names={"engineer": ACTIONS}) == (
        "ep 12 step 3 engineer: advice triage (student: up, executed: up) importance 6.41, "
        "budget 87 left, no explanation (low_confidence)"
    )
    # read-back dicts format the same as the dataclasses
    path = write_log(tmp_path / "events.mcap", ONE_OF_EACH)
    lines = [format_event(t, e, action_names=ACTIONS) for t, e in read_events(path)]
    assert lines == [
        "ep 1 step 3 medic: advice triage (student: up) importance 6.25, budget 87 left",
        "ep 1 step 3 medic: explanation room 2: victim seen > 0.5 AND room 2: rubble seen <= 0.5"
        " -> triage (0.97), stored",
        "ep 1 step 4 engineer: reuse dig from leaf 2 (explanations 0, 3)",
        "ep 1 step 5 engineer: reject advice (feature_not_applicable): room 2: rubble seen",
        "ep 1: return 10.00, length 6, terminated, budget 86 left, epsilon 0.250, "
        "internal model size 3, critic_loss 0.5",
        "eval at ep 2 (policy, 2 episodes): mean return 7.50 +/- 2.50, mean length 10.0",
    ]
    assert format_event("/reject", _reject("rubble", "internal_model")) == (
        "ep 0 step 0 engineer: reject internal model (rubble)"
    )
    assert format_event("/episode", _episode(2, float("nan"), None)) == (
        "ep 2: return n/a, length 3, terminated"
    )


def _chunk_count(path: Path) -> int:
    with open(path, "rb") as f:
        return make_reader(f).get_summary().statistics.chunk_count


def test_end_episode_flushes_every_flush_every_episodes(tmp_path):
    events = [episode_events(ep) for ep in range(7)]
    for every, chunks in ((1, 7), (3, 3), (100, 1)):  # 7 episodes: ceil(7 / every) chunks
        path = tmp_path / f"every{every}.mcap"
        with EventWriter(path, flush_every=every) as w:
            for episode in events:
                for clock, event in episode:
                    w.write(event, clock=clock)
                w.end_episode()
        assert w.n_episodes == 7
        assert _chunk_count(path) == chunks
        assert list(read_events(path)) == expected_dicts([p for ep in events for p in ep])


@pytest.mark.parametrize("bad", [0, -1, 1.5, True, "10"])
def test_flush_every_must_be_a_positive_int(tmp_path, bad):
    with pytest.raises(ConfigError, match="'flush_every' must be an int >= 1"):
        EventWriter(tmp_path / "e.mcap", flush_every=bad)


def test_an_exception_keeps_every_event_but_no_summary(tmp_path):
    path = tmp_path / "events.mcap"
    written = [p for ep in range(2) for p in episode_events(ep)]
    with pytest.raises(KeyboardInterrupt), EventWriter(path, flush_every=100) as w:
        for clock, event in written:
            w.write(event, clock=clock)
        raise KeyboardInterrupt  # e.g. Ctrl-C or SIGTERM through the CLI, mid-chunk
    log = open_log(path)
    assert log.complete is False
    assert list(log.iter()) == expected_dicts(written)
    w.abort()  # idempotent, like close()
    w.close()


def test_payloads_are_compact_sorted_json(tmp_path):
    path = write_log(tmp_path / "events.mcap", ONE_OF_EACH)
    with open(path, "rb") as f:
        data = [m.data for _, _, m in make_reader(f).iter_messages()]
    assert len(data) == len(ONE_OF_EACH)
    for raw in data:  # these events' floats have one spelling: the stdlib's bytes, exactly
        doc = json.loads(raw)
        plain = json.dumps(doc, sort_keys=True, separators=(",", ":"), ensure_ascii=False)
        assert raw == plain.encode()


def test_explanation_is_the_deprecated_alias_of_explanation_event() -> None:
    from eaa_cli.events import Explanation

    assert Explanation is ExplanationEvent
    assert EVENT_TYPES.get("/explanation") is ExplanationEvent
    assert json_schema(Explanation)["title"] == "eaa.Explanation.v1"  # the schema keeps its name
