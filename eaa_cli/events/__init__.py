"""MCAP event log: event schemas, a deterministic writer, a crash-tolerant reader and summaries.

Every stage that runs episodes (``advise``, ``transfer``) logs what happened to ``events.mcap``
inside its artefact (DESIGN.md §4). The file is plain MCAP (https://mcap.dev), readable by
Foxglove, ``pymcap-cli`` or the ``mcap`` CLI, and by :func:`read_events` / :func:`summarize` here.

File layout
-----------
- Header: profile ``"eaa"``, library ``"eaa"``. The library string is fixed on purpose (not
  ``mcap-python/<version>``) so the same events give the same bytes across mcap upgrades.
- One metadata record ``"eaa.run"``: the ``str -> str`` dict given to :class:`EventWriter`, keys
  sorted. Only deterministic values belong there (config hash, seed, env id, artefact ids).
  Wall-clock time, host and pid go in the artefact manifest, never here (STYLE rule 18).
- One JSON-schema channel per event type, registered on first use: schema encoding
  ``"jsonschema"``, message encoding ``"json"``, versioned schema name (``eaa.Advice.v1``), topic
  as in the table below. The JSON Schema is generated from the event dataclass (title = schema
  name, every field required, ``enum`` for closed choices).
- zstd-compressed chunks. A chunk ends when it holds ``chunk_size`` uncompressed bytes, at
  :meth:`EventWriter.flush`, and at every ``flush_every``-th :meth:`EventWriter.end_episode`
  (the stages call it after each training episode and flush at each evaluation point).
- A summary section (statistics, chunk indexes) written by :meth:`EventWriter.close`.

================  ======================  =====================================================
topic             schema                  one message per
================  ======================  =====================================================
``/episode``      ``eaa.Episode.v1``      finished training episode (return, length, budget)
``/eval``         ``eaa.Eval.v1``         evaluation point (mean/std return over n episodes)
``/advice``       ``eaa.Advice.v1``       piece of advice given by a teacher
``/explanation``  ``eaa.Explanation.v1``  decision path attached to a piece of advice
``/reuse``        ``eaa.Reuse.v2``        action reused from the internal model / advice memory
``/reject``       ``eaa.Reject.v1``       advice or stored branch rejected by reflection
================  ======================  =====================================================

Logical clock
-------------
Times are never wall time. The caller passes a deterministic ``clock`` (e.g. the global env step)
to :meth:`EventWriter.write`; an event's logical ``log_time`` is ``clock * CLOCK_RESOLUTION + k``,
where ``k`` counts the events already written at that clock, so several events at one step keep
their order (the reader returns this value as ``"log_time"``). In the file, MCAP's ``log_time``
and ``publish_time`` put the same order on a timeline that a viewer shows sensibly:
``TIME_EPOCH_NS`` (2020-01-01T00:00:00Z) + 1 ms per clock tick + 1 µs per earlier event at that
tick; the ``"eaa.time"`` metadata record holds the mapping, and the run's real start time is in
its manifest. ``sequence`` is the 1-based running message count. Clocks must not decrease, so
file order equals log-time order.

Payloads
--------
Compact JSON with sorted keys, encoded by orjson (byte-deterministic: the shortest float text
that reads back to the same double); numpy scalars become Python numbers. NaN and
infinite floats are written as ``null``: a diverging loss must not kill a long run, and the
``null`` keeps the fact visible. Every float field's schema is therefore ``["number", "null"]``.

Crash tolerance and versions
----------------------------
A writer killed before :meth:`EventWriter.close` leaves no summary; so does one whose ``with``
block ends in an exception (it flushes its open chunk, then closes the file without a summary, so
the log reads as interrupted). A stage run by the CLI turns SIGTERM into such an exception.
:func:`open_log` detects a missing summary
(``.complete`` is False) and reads the file front to back, yielding every message of every
complete chunk and stopping quietly at the partial one. Schemas are never edited in place (STYLE
rule 21): a changed event gets a new class with a ``.v2`` name, the reader dispatches on the
schema name, and old files stay readable.
"""

from __future__ import annotations

from eaa_cli.events.log import (
    CLOCK_RESOLUTION,
    DEFAULT_CHUNK_SIZE,
    DEFAULT_FLUSH_EVERY,
    NS_PER_CLOCK,
    RUN_METADATA,
    TIME_EPOCH_NS,
    TIME_METADATA,
    EventLog,
    EventWriter,
    WriterLog,
    open_log,
    read_events,
)
from eaa_cli.events.schema import (
    EVENT_TYPES,
    Advice,
    Condition,
    Episode,
    Eval,
    Event,
    Explanation,
    ExplanationEvent,
    Reject,
    Reuse,
    ReuseV1,
    json_schema,
)
from eaa_cli.events.summary import format_event, format_path, summarize

__all__ = [
    "CLOCK_RESOLUTION",
    "NS_PER_CLOCK",
    "TIME_EPOCH_NS",
    "TIME_METADATA",
    "DEFAULT_CHUNK_SIZE",
    "DEFAULT_FLUSH_EVERY",
    "RUN_METADATA",
    "EVENT_TYPES",
    "Advice",
    "Condition",
    "Episode",
    "Eval",
    "Event",
    "EventLog",
    "EventWriter",
    "WriterLog",
    "Explanation",  # deprecated alias of ExplanationEvent (kept for existing imports)
    "ExplanationEvent",
    "Reject",
    "Reuse",
    "ReuseV1",
    "format_event",
    "format_path",
    "json_schema",
    "open_log",
    "read_events",
    "summarize",
]
