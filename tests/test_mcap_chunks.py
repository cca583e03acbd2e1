"""The event log's MCAP writer writes the bytes of ``mcap.writer.Writer`` for the same calls."""

from __future__ import annotations

import io

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from eaa_cli.events.mcap_chunks import ChunkWriter


def _script(seed: int) -> list[tuple]:
    """A random sequence of writer calls: metadata, schemas, channels, messages, flushes."""
    rng = np.random.default_rng(seed)
    calls: list[tuple] = [("metadata", "eaa.run", {"seed": str(seed)})]
    n_channels, t = 0, 0
    for _ in range(int(rng.integers(50, 400))):
        u = rng.random()
        if n_channels == 0 or u < 0.03:
            calls.append(("schema", f"eaa.S{n_channels}.v1", b'{"type": "object"}'))
            calls.append(("channel", f"/topic{n_channels}", n_channels + 1))
            n_channels += 1
        elif u < 0.06:
            calls.append(("flush",))
        elif u < 0.07:
            calls.append(("metadata", f"m{t}", {"k": "v" * int(rng.integers(0, 40))}))
        else:
            t += int(rng.integers(0, 3))  # repeated and increasing times
            size = int(rng.integers(0, 300))
            data = bytes(rng.integers(32, 127, size=size, dtype=np.uint8))
            calls.append(("message", int(rng.integers(1, n_channels + 1)), t, data))
    return calls


def _play(writer, calls: list[tuple]) -> None:
    writer.start(profile="eaa", library="eaa-test")
    seq = 0
    for call in calls:
        if call[0] == "metadata":
            writer.add_metadata(call[1], call[2])
        elif call[0] == "schema":
            writer.register_schema(name=call[1], encoding="jsonschema", data=call[2])
        elif call[0] == "channel":
            writer.register_channel(
                topic=call[1], message_encoding="json", schema_id=call[2], metadata={}
            )
        elif call[0] == "flush":
            writer.flush()
        else:
            seq += 1
            _, channel, t, data = call
            writer.add_message(
                channel_id=channel, log_time=t, data=data, publish_time=t, sequence=seq
            )
    writer.finish()


@pytest.mark.parametrize("seed", range(8))
@pytest.mark.parametrize("chunk_size", [64, 4096, 1024 * 1024])
def test_the_bytes_are_those_of_the_mcap_library(seed: int, chunk_size: int) -> None:
    calls = _script(seed)
    ours, theirs = io.BytesIO(), io.BytesIO()
    _play(ChunkWriter(ours, chunk_size=chunk_size), calls)
    _play(Writer(theirs, chunk_size=chunk_size, compression=CompressionType.ZSTD), calls)
    assert ours.getvalue() == theirs.getvalue()
    n = sum(c[0] == "message" for c in calls)
    reader = make_reader(io.BytesIO(ours.getvalue()))
    assert sum(1 for _ in reader.iter_messages()) == n
    summary = reader.get_summary()
    assert summary is not None and summary.statistics is not None
    assert summary.statistics.message_count == n


def test_an_empty_file_is_that_of_the_mcap_library() -> None:
    ours, theirs = io.BytesIO(), io.BytesIO()
    _play(ChunkWriter(ours), [])
    _play(Writer(theirs, compression=CompressionType.ZSTD), [])
    assert ours.getvalue() == theirs.getvalue()
