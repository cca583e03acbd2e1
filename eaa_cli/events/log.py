"""The MCAP event log: a writer with deterministic bytes and a crash-tolerant reader.

:class:`EventWriter` writes events (the dataclasses of :mod:`eaa_cli.events.schema`) to an MCAP
file; :func:`open_log` / :func:`read_events` read one back, also one whose writer was killed.
The file layout, the logical clock and the payload encoding are described in
:mod:`eaa_cli.events`.
"""

from __future__ import annotations

import json
import logging
import operator
import struct
from collections import Counter
from collections.abc import Iterable, Iterator, Mapping, Sequence
from functools import cached_property
from pathlib import Path
from typing import IO, Any

import orjson
import zstandard
from mcap.exceptions import McapError
from mcap.reader import NonSeekingReader, SeekingReader
from mcap.records import Channel, Message, Schema
from mcap.summary import Summary
from mcap.well_known import MessageEncoding, SchemaEncoding

from eaa_cli.errors import ArtifactNotFoundError, ConfigError, CorruptArtifactError
from eaa_cli.events.mcap_chunks import ChunkWriter
from eaa_cli.events.schema import (
    EVENT_TYPES,
    SPECS_BY_SCHEMA,
    SPECS_BY_TYPE,
    Event,
    EventSpec,
    Reject,
    Reuse,
)

__all__ = [
    "CLOCK_RESOLUTION",
    "DEFAULT_CHUNK_SIZE",
    "DEFAULT_FLUSH_EVERY",
    "LIBRARY",
    "PROFILE",
    "RUN_METADATA",
    "NS_PER_CLOCK",
    "TIME_EPOCH_NS",
    "TIME_METADATA",
    "EventLog",
    "EventWriter",
    "WriterLog",
    "open_log",
    "read_events",
]

logger = logging.getLogger(__name__)

CLOCK_RESOLUTION = 1000
"""logical log_time units per clock tick: at most this many events may share one clock value."""
TIME_EPOCH_NS = 1_577_836_800_000_000_000
"""the MCAP ``log_time`` of clock 0, 2020-01-01T00:00:00Z: a viewer (Foxglove, ``mcap info``)
shows a run as a timeline that starts there, never the wall clock (which goes in the manifest)"""
NS_PER_CLOCK = 1_000_000
"""MCAP nanoseconds per clock tick (1 ms per env step); the k-th event at a tick is k µs later"""
TIME_METADATA = "eaa.time"
"""the metadata record that says how the file's ``log_time`` maps to the logical clock"""
_NS_PER_EVENT = NS_PER_CLOCK // CLOCK_RESOLUTION
_REUSE_CACHE = 4096  # encoded payload parts kept by EventWriter.write_reuse / write_reject
_TIME_RECORD = {"epoch_ns": str(TIME_EPOCH_NS), "ns_per_log_time": str(_NS_PER_EVENT)}
DEFAULT_CHUNK_SIZE = 1024 * 1024
"""uncompressed bytes after which a chunk is closed even without flush() (mcap's default, 1 MiB)."""
DEFAULT_FLUSH_EVERY = 100
"""training episodes per chunk: :meth:`EventWriter.end_episode` flushes every this many calls."""
PROFILE = "eaa"
LIBRARY = "eaa"
RUN_METADATA = "eaa.run"

_MAGIC = b"\x89MCAP0\r\n"  # MCAP spec: magic at the start and the end of every file
_FOOTER_RECORD_SIZE = 1 + 8 + 8 + 8 + 4  # opcode, length, summary_start, summary_offset_start, crc
_FOOTER_OPCODE = 0x02
# A killed writer leaves a file that ends at a chunk boundary or inside a record; these are what
# the front-to-back reader raises on such a tail (EndOfFile is an McapError, CRC failures are
# ValueErrors).
_TRUNCATION_ERRORS = (McapError, struct.error, ValueError, zstandard.ZstdError)


# --------------------------------------------------------------------------------------------------
# Writer
# --------------------------------------------------------------------------------------------------


class EventWriter:
    """Write events to an MCAP file with deterministic bytes.

    Use it as a context manager (or call :meth:`open` and :meth:`close`). The constructor only
    stores its arguments; the file is created by :meth:`open`.

    Parameters
    ----------
    path : file to create (overwritten if present).
    metadata : deterministic ``str -> str`` values stored as the ``"eaa.run"`` metadata record
        (seed, config hash, env id...). Wall time, host and pid belong in the manifest, not here.
    chunk_size : uncompressed bytes after which a chunk is closed without :meth:`flush`.
    flush_every : :meth:`end_episode` flushes every ``flush_every``-th call, so a killed run loses
        at most that many episodes of events; 1 flushes after every episode.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> p = pathlib.Path(tempfile.mkdtemp()) / "events.mcap"
    >>> with EventWriter(p, metadata={"seed": "0"}) as w:
    ...     _ = w.write(Reuse(episode=0, step=1, agent="medic", leaf_id=3, action=4,
    ...                       explanation_ids=[0]), clock=1)
    >>> [t for t, _ in read_events(p)]
    ['/reuse']
    """

    def __init__(
        self,
        path: str | Path,
        *,
        metadata: Mapping[str, str] | None = None,
        chunk_size: int = DEFAULT_CHUNK_SIZE,
        flush_every: int = DEFAULT_FLUSH_EVERY,
    ) -> None:
        for key, value in (("chunk_size", chunk_size), ("flush_every", flush_every)):
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ConfigError(f"'{key}' must be an int >= 1; got {value!r}.")
        metadata = dict(metadata or {})
        for k, v in metadata.items():
            assert isinstance(k, str) and isinstance(v, str), (
                f"event log metadata must map str to str; got {k!r}: {v!r}"
            )
        self.path = Path(path)
        self.metadata: dict[str, str] = dict(sorted(metadata.items()))
        self.chunk_size = chunk_size
        self.flush_every = flush_every
        self.n_messages = 0
        self.n_episodes = 0
        self._payload_parts: dict[tuple[Any, ...], tuple[bytes, bytes]] = {}
        self._stream: IO[bytes] | None = None
        self._writer: ChunkWriter | None = None
        self._channels: dict[str, int] = {}
        self._by_type: dict[type, tuple[EventSpec, int]] = {}  # event type -> spec, channel
        self._last_clock = -1
        self._clock_seq = 0
        self._closed = False

    # --- lifecycle

    def open(self) -> EventWriter:
        """Create the file and write the header and the ``"eaa.run"`` metadata record."""
        assert self._writer is None and not self._closed, f"{self.path}: EventWriter opened twice"
        self._stream = open(self.path, "wb")  # closed in close()
        self._writer = ChunkWriter(self._stream, chunk_size=self.chunk_size)
        self._writer.start(profile=PROFILE, library=LIBRARY)
        self._writer.add_metadata(RUN_METADATA, self.metadata)
        self._writer.add_metadata(TIME_METADATA, _TIME_RECORD)
        self._stream.flush()  # a killed run still shows its metadata
        return self

    def __enter__(self) -> EventWriter:
        return self.open()

    def __exit__(self, exc_type: type[BaseException] | None, *exc_info: object) -> None:
        if exc_type is None:
            self.close()
        else:  # interrupted: keep every event written so far, but no summary (incomplete)
            self.abort()

    def abort(self) -> None:
        """Flush the open chunk and close the file without a summary (idempotent).

        The log then reads as interrupted (``open_log(...).complete`` is False) with every event
        written so far.
        """
        if self._closed or self._writer is None:
            self._closed = True
            return
        try:
            self._writer.flush()
        finally:
            assert self._stream is not None
            self._stream.close()
            self._closed = True

    def close(self) -> None:
        """Finish the open chunk, write the summary section and close the file (idempotent)."""
        if self._closed or self._writer is None:
            self._closed = True
            return
        self._writer.finish()
        assert self._stream is not None
        self._stream.close()
        self._closed = True
        logger.debug("wrote %d events to %s", self.n_messages, self.path)

    # --- writing

    def write(self, event: Event, *, clock: int) -> int:
        """Append one event at logical time ``clock``; return its ``log_time``.

        Parameters
        ----------
        event : an instance of one of the event dataclasses (:data:`EVENT_TYPES`).
        clock : deterministic logical time, e.g. the global env step; never decreasing.

        Returns
        -------
        int : ``clock * CLOCK_RESOLUTION + k``, k = events already written at this clock.
        """
        channel = self._channel(type(event))
        data = orjson.dumps(channel[0].to_payload(event), option=orjson.OPT_SORT_KEYS)
        return self._write_data(channel, data, clock)

    def write_reuse(
        self,
        *,
        episode: int,
        step: int,
        agent: str,
        leaf_id: int,
        action: int,
        explanation_ids: Sequence[int],
        memory_key: str | None = None,
        clock: int,
    ) -> int:
        """``write(Reuse(...), clock=clock)`` without building the event: the same bytes.

        A reusing student logs one ``/reuse`` per reused agent-step, most of them repeating the
        same branch, so the payload around ``episode`` and ``step`` is encoded once per (agent,
        leaf, action, explanations, memory key) and kept (up to ``_REUSE_CACHE`` payloads of
        either kind).
        """
        key = (Reuse, agent, leaf_id, action, tuple(explanation_ids), memory_key)
        parts = self._payload_parts.get(key)
        if parts is None:
            event = Reuse(
                episode=0,
                step=0,
                agent=agent,
                leaf_id=leaf_id,
                action=action,
                explanation_ids=list(explanation_ids),
                memory_key=memory_key,
            )
            parts = self._encode_parts(key, event)
        return self._write_parts(Reuse, parts, episode, step, clock)

    def write_reject(
        self,
        *,
        episode: int,
        step: int,
        agent: str,
        reason: str,
        features: Sequence[str],
        source: str,
        clock: int,
    ) -> int:
        """``write(Reject(...), clock=clock)`` without building the event: the same bytes.

        A transfer student's reflection rejects at most steps of a run in an env the teacher did
        not know, nearly always for the same few (agent, reason, features, source); their
        payloads are encoded once and kept, as :meth:`write_reuse` does.
        """
        key = (Reject, agent, reason, tuple(features), source)
        parts = self._payload_parts.get(key)
        if parts is None:
            event = Reject(
                episode=0,
                step=0,
                agent=agent,
                reason=reason,
                features=list(features),
                source=source,  # type: ignore[arg-type]  # checked by the payload
            )
            parts = self._encode_parts(key, event)
        return self._write_parts(Reject, parts, episode, step, clock)

    def _write_parts(
        self, cls: type, parts: tuple[bytes, bytes], episode: int, step: int, clock: int
    ) -> int:
        if type(episode) is not int:
            episode = operator.index(episode)
        if type(step) is not int:
            step = operator.index(step)
        head, mid = parts
        data = b"%b%d%b%d}" % (head, episode, mid, step)
        return self._write_data(self._channel(cls), data, clock)

    def _encode_parts(self, key: tuple[Any, ...], event: Event) -> tuple[bytes, bytes]:
        """The payload of ``event`` (made with episode 0, step 0) split around those two values;
        sorted keys put "episode" before "step", and "step" last."""
        data = orjson.dumps(
            SPECS_BY_TYPE[type(event)].to_payload(event), option=orjson.OPT_SORT_KEYS
        )
        head, sep, rest = data.partition(b'"episode":0,')
        mid, sep2, tail = rest.rpartition(b'"step":0')
        assert sep and sep2 and tail == b"}", data
        parts = (head + b'"episode":', b"," + mid + b'"step":')
        if len(self._payload_parts) >= _REUSE_CACHE:
            self._payload_parts.clear()
        self._payload_parts[key] = parts
        return parts

    def _channel(self, cls: type) -> tuple[EventSpec, int]:
        """The spec and channel of event type ``cls`` in the open file."""
        assert self._writer is not None and not self._closed, (
            f"{self.path}: call open() (or use 'with EventWriter(...)') before write()"
        )
        return self._by_type.get(cls) or self._channel_of(cls)

    def _write_data(self, channel: tuple[EventSpec, int], data: bytes, clock: int) -> int:
        """Append an already encoded payload on ``channel`` (from :meth:`_channel`) at ``clock``."""
        writer = self._writer
        assert writer is not None
        spec, channel_id = channel
        if type(clock) is not int:
            clock = operator.index(clock)
        if clock == self._last_clock:
            self._clock_seq += 1
            assert self._clock_seq < CLOCK_RESOLUTION, (
                f"more than {CLOCK_RESOLUTION} events at clock {clock}"
            )
        else:
            assert clock > self._last_clock, (
                f"event clock went backwards: {clock} after {self._last_clock} ({spec.schema_name})"
            )
            assert clock >= 0, f"event clock must be >= 0; got {clock}"
            self._last_clock, self._clock_seq = clock, 0
        log_time = clock * CLOCK_RESOLUTION + self._clock_seq
        self.n_messages += 1
        file_time = TIME_EPOCH_NS + log_time * _NS_PER_EVENT
        writer.add_message(channel_id, file_time, data, file_time, self.n_messages)
        return log_time

    def _channel_of(self, cls: type) -> tuple[EventSpec, int]:
        """The spec and channel of event type ``cls`` (registered on first use)."""
        spec = SPECS_BY_TYPE.get(cls)
        if spec is None:
            raise TypeError(
                f"{cls.__name__} is not an event type; use one of "
                f"{[c.__name__ for _, c in EVENT_TYPES.items()]}"
            )
        channel_id = self._channels.get(spec.schema_name)
        if channel_id is None:
            channel_id = self._register(spec)
        self._by_type[cls] = (spec, channel_id)
        return spec, channel_id

    def end_episode(self) -> None:
        """Mark the end of a training episode; every ``flush_every``-th call flushes."""
        self.n_episodes += 1
        if self.n_episodes % self.flush_every == 0:
            self.flush()

    def flush(self) -> None:
        """End the open chunk and hand it to the OS (no fsync): a killed run keeps it.

        Each flush starts a new zstd frame and costs a chunk index, so flushing every few events
        costs compression ratio and time; :meth:`end_episode` flushes every ``flush_every``
        episodes.
        """
        assert self._writer is not None and not self._closed, (
            f"{self.path}: flush() on a closed log"
        )
        self._writer.flush()

    def _register(self, spec: EventSpec) -> int:
        assert self._writer is not None
        schema_id = self._writer.register_schema(
            name=spec.schema_name, encoding=SchemaEncoding.JSONSchema, data=spec.schema_bytes
        )
        channel_id = self._writer.register_channel(
            topic=spec.topic,
            message_encoding=MessageEncoding.JSON,
            schema_id=schema_id,
            metadata={},
        )
        self._channels[spec.schema_name] = channel_id
        return channel_id


class WriterLog:
    """The ``log(event, clock)`` callback of an advised run, writing to an open
    :class:`EventWriter`; ``log.reuse(...)`` and ``log.reject(...)`` write a ``/reuse`` or a
    ``/reject`` without building the event (:meth:`EventWriter.write_reuse`,
    :meth:`EventWriter.write_reject`), which the student's loop uses where it has them."""

    __slots__ = ("_write", "reuse", "reject")

    def __init__(self, writer: EventWriter) -> None:
        self._write = writer.write
        self.reuse = writer.write_reuse
        self.reject = writer.write_reject

    def __call__(self, event: Event, clock: int) -> None:
        self._write(event, clock=clock)


# --------------------------------------------------------------------------------------------------
# Reader
# --------------------------------------------------------------------------------------------------


def _read_summary(f: IO[bytes]) -> Summary | None:
    """The summary section if the file was finished (magic + footer at the end), else None."""
    size = f.seek(0, 2)
    if size < 2 * len(_MAGIC) + _FOOTER_RECORD_SIZE:
        return None
    f.seek(size - len(_MAGIC))
    if f.read(len(_MAGIC)) != _MAGIC:
        return None
    f.seek(size - len(_MAGIC) - _FOOTER_RECORD_SIZE)
    if f.read(1) != bytes([_FOOTER_OPCODE]):
        return None
    f.seek(0)
    try:
        summary = SeekingReader(f).get_summary()
    except _TRUNCATION_ERRORS:
        return None
    if summary is None or summary.statistics is None:
        return None
    return summary


def _salvage_records(f: IO[bytes], what: str) -> Iterator[Any]:
    """Yield (schema, channel, message) front to back, stopping quietly at a truncated tail."""
    reader = NonSeekingReader(f, validate_crcs=True)
    n = 0
    try:
        for item in reader.iter_messages(log_time_order=False):
            n += 1
            yield item
    except _TRUNCATION_ERRORS as e:
        logger.debug("%s: stopped after %d messages at a partial record (%s)", what, n, e)


def _normalise_topics(topics: Iterable[str] | str | None) -> list[str] | None:
    if topics is None:
        return None
    if isinstance(topics, str):
        topics = [topics]
    out = []
    for t in topics:
        t = t if t.startswith("/") else f"/{t}"
        EVENT_TYPES.get(t)  # UnknownNameError with "did you mean" for a typo
        out.append(t)
    return sorted(set(out))


class EventLog:
    """An opened event log: completeness, run metadata, counts per topic, and event iteration.

    Build it with :func:`open_log`. It holds no open file; each :meth:`iter` opens the file anew.

    Attributes
    ----------
    path : the MCAP file.
    complete : False if the writer never finished (killed run); events then come from the
        complete chunks only.
    metadata : the ``"eaa.run"`` record (empty dict if absent).
    """

    def __init__(
        self,
        path: Path,
        *,
        complete: bool,
        metadata: dict[str, str],
        time_base: tuple[int, int] = (0, 1),
    ) -> None:
        self.path = path
        self.complete = complete
        self.metadata = metadata
        self._time_base = time_base

    def __repr__(self) -> str:
        return f"EventLog({str(self.path)!r}, complete={self.complete})"

    @cached_property
    def counts(self) -> dict[str, int]:
        """Messages per topic (from the summary statistics, or by scanning an unfinished file)."""
        counter: Counter[str] = Counter()
        with open(self.path, "rb") as f:
            summary = _read_summary(f) if self.complete else None
            if summary is not None and summary.statistics is not None:
                for channel_id, n in summary.statistics.channel_message_counts.items():
                    counter[summary.channels[channel_id].topic] += n
            else:
                f.seek(0)
                for _, channel, _ in self._raw(f):
                    counter[channel.topic] += 1
        return dict(sorted(counter.items()))

    def iter(
        self,
        *,
        topics: Iterable[str] | str | None = None,
        episode: int | None = None,
        agent: str | None = None,
    ) -> Iterator[tuple[str, dict[str, Any]]]:
        """Yield ``(topic, event dict with "log_time")`` in log-time order.

        Parameters
        ----------
        topics : keep only these topics (``"/advice"`` or ``"advice"``); None keeps all.
        episode : keep only events whose ``episode`` field equals this.
        agent : keep only events whose ``agent`` field equals this (drops /episode and /eval).

        Raises
        ------
        UnknownNameError : a topic is not one of :data:`EVENT_TYPES`.
        CorruptArtifactError : a message inside a complete chunk is not a valid event.
        """
        topic_list = _normalise_topics(topics)
        return self._iter(topic_list, episode, agent)

    def _iter(
        self, topic_list: list[str] | None, episode: int | None, agent: str | None
    ) -> Iterator[tuple[str, dict[str, Any]]]:
        unknown: set[str] = set()
        with open(self.path, "rb") as f:
            if self.complete:
                records = SeekingReader(f).iter_messages(topics=topic_list, log_time_order=True)
            else:
                records = self._raw(f)
            for schema, channel, message in records:
                if topic_list is not None and channel.topic not in topic_list:
                    continue
                event = self._decode(schema, channel, message, unknown)
                if event is None:
                    continue
                if episode is not None and event.get("episode") != episode:
                    continue
                if agent is not None and event.get("agent") != agent:
                    continue
                yield channel.topic, event

    def _raw(self, f: IO[bytes]) -> Iterator[tuple[Schema | None, Channel, Message]]:
        f.seek(0)
        if len(f.read(len(_MAGIC))) < len(_MAGIC):
            return  # killed before the header reached the disk: an empty log
        f.seek(0)
        yield from _salvage_records(f, str(self.path))

    def _decode(
        self, schema: Schema | None, channel: Channel, message: Message, unknown: set[str]
    ) -> dict[str, Any] | None:
        """Dispatch on the schema name; None (with one warning per schema) for foreign channels."""
        name = schema.name if schema is not None else ""
        spec = SPECS_BY_SCHEMA.get(name)
        if (
            spec is None
            or schema is None
            or schema.encoding != SchemaEncoding.JSONSchema
            or channel.message_encoding != MessageEncoding.JSON
        ):
            if name not in unknown:
                unknown.add(name)
                logger.warning(
                    "%s: skipping channel %s with unknown schema %r (written by a newer eaa?)",
                    self.path,
                    channel.topic,
                    name,
                )
            return None
        try:
            event = json.loads(message.data)
        except ValueError:
            raise CorruptArtifactError(
                f"event log {self.path} is corrupt: message {message.sequence} on "
                f"{channel.topic} is not JSON; rerun the stage with --force to rebuild it"
            ) from None
        if not isinstance(event, dict) or not spec.field_names <= event.keys():
            raise CorruptArtifactError(
                f"event log {self.path} is corrupt: message {message.sequence} on "
                f"{channel.topic} does not match {spec.schema_name}; rerun the stage with --force "
                "to rebuild it"
            )
        epoch, ns_per_log_time = self._time_base
        event["log_time"] = (message.log_time - epoch) // ns_per_log_time
        return event


def open_log(path: str | Path) -> EventLog:
    """Open an event log, finished or not.

    Raises
    ------
    ArtifactNotFoundError : no file at ``path``.
    CorruptArtifactError : the file is not an MCAP file.
    """
    path = Path(path)
    if not path.is_file():
        raise ArtifactNotFoundError(
            f"no event log at {path}; pass the events.mcap of an advise or transfer run"
        )
    with open(path, "rb") as f:
        head = f.read(len(_MAGIC))
        if head != _MAGIC[: len(head)]:
            raise CorruptArtifactError(f"{path} is not an MCAP event log (bad magic bytes)")
        summary = _read_summary(f)
        metadata: dict[str, str] = {}
        f.seek(0)
        if summary is not None:
            records = SeekingReader(f).iter_metadata()
        else:
            logger.warning("%s was not finished (killed run?); reading its complete chunks", path)
            records = _salvage_metadata(f) if len(head) == len(_MAGIC) else iter(())
        time_base = (0, 1)  # a log written before the timeline: log_time is the logical time
        for record in records:
            if record.name == RUN_METADATA:
                metadata = dict(record.metadata)
            elif record.name == TIME_METADATA:
                time_base = (
                    int(record.metadata["epoch_ns"]),
                    int(record.metadata["ns_per_log_time"]),
                )
    return EventLog(path, complete=summary is not None, metadata=metadata, time_base=time_base)


def _salvage_metadata(f: IO[bytes]) -> Iterator[Any]:
    try:
        yield from NonSeekingReader(f).iter_metadata()
    except _TRUNCATION_ERRORS:
        return


def read_events(
    path: str | Path,
    *,
    topics: Iterable[str] | str | None = None,
    episode: int | None = None,
    agent: str | None = None,
) -> Iterator[tuple[str, dict[str, Any]]]:
    """Yield ``(topic, event dict incl. "log_time")`` from an event log; see :meth:`EventLog.iter`.

    A finished file is read through its index in log-time order. A file whose writer was killed
    yields every event of every complete chunk, in file order (= log-time order), without raising.
    """
    return open_log(path).iter(topics=topics, episode=episode, agent=agent)
