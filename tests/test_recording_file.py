"""The recording's MCAP layer (``uuv_dash.recording.mcapfile``) against the ``mcap``
package's own ``Writer``: for the same messages in the same chunks, the same bytes; and the
message records that ``assemble`` makes are the ones ``Writer`` makes of the same data."""

from __future__ import annotations

import io
import json
import struct
from typing import Any

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from uuv_dash import config
from uuv_dash.recording.assemble import (
    Templates,
    assemble,
    int_slot,
    milli_slot,
    num_slot,
    text_slot,
)
from uuv_dash.recording.mcapfile import ChunkWriter
from uuv_dash.recording.writer import record_run
from uuv_dash.sim import Simulation

TOPICS = [("/a", "json", "test.A", b'{"type":"object"}'),
          ("/b", "json", "test.B", b'{"title":"b"}')]


def _theirs(chunks: list[list[tuple[int, int, bytes]]]) -> bytes:
    out = io.BytesIO()
    w = Writer(out, chunk_size=1 << 40, compression=CompressionType.NONE)
    w.start(profile="", library="uuv-dash")
    for topic, encoding, name, data in TOPICS:
        w.register_channel(topic, encoding, w.register_schema(name, "jsonschema", data))
    seq = 0
    for chunk in chunks:
        for ch, t, data in chunk:
            w.add_message(ch, log_time=t, data=data, publish_time=t, sequence=seq)
            seq += 1
        w.flush()  # ends the chunk
    w.finish()
    return out.getvalue()


def _ours(chunks: list[list[tuple[int, int, bytes]]], bulk: bool) -> bytes:
    out = io.BytesIO()
    w = ChunkWriter(out, compression="")
    assert w.start("", "uuv-dash", TOPICS) == {"/a": 1, "/b": 2}
    for chunk in chunks:
        if bulk:  # as one run of records made elsewhere
            seq, parts, at = w.sequence, [], []
            for k, (ch, t, data) in enumerate(chunk):
                at.append(sum(map(len, parts)))
                parts.append(struct.pack("<BQHIQQ", 5, 22 + len(data), ch, seq + k, t, t)
                             + data)
            w.records(b"".join(parts), np.array(at), np.array([c for c, _, _ in chunk]),
                      np.array([t for _, t, _ in chunk]))
        else:
            for ch, t, data in chunk:
                w.message(ch, t, data)
        w.end_chunk()
    w.finish()
    return out.getvalue()


@pytest.mark.parametrize("bulk", [False, True])
def test_the_same_bytes_as_mcaps_writer(bulk: bool) -> None:
    rng = np.random.default_rng(7)
    chunks = [[(int(rng.integers(1, 3)), 1000 * (100 * c + k),
                json.dumps({"k": k, "v": float(rng.normal())}).encode()) for k in range(n)]
              for c, n in enumerate((5, 1, 40))]
    chunks[1] = [(2, 100_000, b"{}")]  # a chunk with one channel only
    ours, theirs = _ours(chunks, bulk), _theirs(chunks)
    assert ours == theirs
    summary = make_reader(io.BytesIO(ours), validate_crcs=True).get_summary()
    assert summary is not None and len(summary.chunk_indexes) == 3
    assert summary.statistics.message_count == 46


def test_assembled_records_are_the_messages_written_one_by_one() -> None:
    """``assemble``'s records (floats, integers, texts, an infinity, a NaN) against the same
    messages formatted by ``json.dumps`` and written by mcap's ``Writer``."""
    docs = [(1, {"t": num_slot(0), "v": [num_slot(1), num_slot(2)], "s": text_slot(0),
                 "n": int_slot(0)}),
            (2, {"x": {"y": num_slot(2)}, "flag": text_slot(1), "z": 0.0,
                 "m": milli_slot(1)})]
    floats = np.array([[0.1, -0.0, 1e-300], [2.5, np.inf, np.nan], [3.0, 1 / 3, -np.inf]])
    ints = np.array([[7, 1234], [-1, -5], [123456789012, 50]])  # then thousandths
    texts = [b'"solved"', b"true", b'"max \\"iter\\""']
    codes = np.array([[0, 1], [2, 1], [0, 1]])
    emit = np.array([[0, 1], [0, -1], [1, 0]])
    times = np.array([10, 20, 30]) + 1_735_689_600 * 10**9
    body, at, channels, log = assemble(Templates(docs), emit, times, 3, floats, ints, texts,
                                       codes)

    def text(v: float) -> Any:
        return None if np.isnan(v) else ("inf" if v == np.inf else "-inf") \
            if np.isinf(v) else float(v)

    expected = []
    for i, row in enumerate(emit):
        for k in row:
            if k < 0:
                continue
            f, s = [text(v) for v in floats[i]], [json.loads(texts[c]) for c in codes[i]]
            msg: dict[str, Any] = ({"t": f[0], "v": f[1:3], "s": s[0], "n": int(ints[i, 0])}
                                   if k == 0 else {"x": {"y": f[2]}, "flag": s[1], "z": 0.0,
                                                   "m": round(ints[i, 1] / 1000, 3)})
            expected.append((docs[k][0], int(times[i]), msg))
    assert list(channels) == [c for c, _, _ in expected]
    assert list(log) == [t for _, t, _ in expected]
    records = [bytes(body[a:b]) for a, b in zip(at, [*at[1:], len(body)], strict=True)]
    for k, (record, (ch, t, msg)) in enumerate(zip(records, expected, strict=True)):
        opcode, length, channel, seq, log_time, publish = struct.unpack("<BQHIQQ", record[:31])
        assert (opcode, length, channel, seq, log_time, publish) == \
            (5, len(record) - 9, ch, 3 + k, t, t)
        assert json.loads(record[31:]) == msg  # the shortest exact text: the same floats
    first = json.loads(records[0][31:])
    assert str(first["v"][0]) == "-0.0" and first["v"][1] == 1e-300
    assert records[1].endswith(b'"m":1.234}') and records[-2].endswith(b'"m":0.05}')


def test_a_recording_is_what_mcaps_writer_makes_of_its_messages(
        spiral_cfg: config.RunConfig, tmp_path: Any, monkeypatch: pytest.MonkeyPatch) -> None:
    """A whole recording (two chunks, uncompressed here) rewritten message by message with
    mcap's ``Writer``, chunk for chunk: the same file."""
    from uuv_dash.recording import writer

    monkeypatch.setattr(writer, "ChunkWriter", lambda stream: ChunkWriter(stream, ""))
    cfg = config.with_values(spiral_cfg, {"sim.duration": 60.0})
    records = Simulation(cfg).run()
    out = io.BytesIO()
    record_run(out, cfg, records, timings=False)
    data = out.getvalue()
    reader = make_reader(io.BytesIO(data))
    summary = reader.get_summary()
    assert summary is not None and len(summary.chunk_indexes) == 2  # 512 periods, then 88
    bounds = [c.message_end_time for c in summary.chunk_indexes]
    theirs = io.BytesIO()
    w = Writer(theirs, chunk_size=1 << 40, compression=CompressionType.NONE)
    w.start(profile="", library="uuv-dash")
    for cid in sorted(summary.channels):
        ch = summary.channels[cid]
        s = summary.schemas[ch.schema_id]
        w.register_channel(ch.topic, ch.message_encoding,
                           w.register_schema(s.name, s.encoding, s.data))
    chunk = 0
    for _, _, m in make_reader(io.BytesIO(data)).iter_messages(log_time_order=False):
        if m.log_time > bounds[chunk]:
            w.flush()
            chunk += 1
        w.add_message(m.channel_id, log_time=m.log_time, data=m.data,
                      publish_time=m.publish_time, sequence=m.sequence)
    w.finish()
    assert theirs.getvalue() == data
