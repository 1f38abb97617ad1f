"""MCAP files as other tools write them, made with the real libraries (the ``mcap`` Writer and the
foxglove-sdk writer, each summary/index option off), and damaged copies of them, for the reading
tests. Payloads are BatteryState CDR from mcap_ros2's encoder; schemas the installed .msg files."""
from __future__ import annotations

import struct
from pathlib import Path

from mcap.stream_reader import StreamReader

TYPE = "sensor_msgs/msg/BatteryState"
TOPIC = "/racecar/battery"


def schema_text() -> str:
    from racecar_sim_ros.logs.mcap_io import ros2_schema_text

    return ros2_schema_text(TYPE)


def battery_cdr(k: int) -> bytes:
    """BatteryState k: stamped k ms, voltage 40 + k / 1000, by mcap_ros2's CDR encoder."""
    from mcap_ros2._dynamic import serialize_dynamic

    enc = serialize_dynamic(TYPE, schema_text())[TYPE]
    ns = k * 10**6
    return enc({"header": {"stamp": {"sec": ns // 10**9, "nanosec": ns % 10**9}, "frame_id": ""},
                "voltage": 40.0 + k / 1000.0, "present": True, "location": "ai0"})


def payloads(n: int) -> list[tuple[int, bytes]]:
    return [(k * 10**6, battery_cdr(k)) for k in range(n)]


#: the mcap Writer's options, each off (name -> Writer keyword arguments)
MCAP_WRITER_OPTIONS = {
    "no summary at all": dict(use_statistics=False, repeat_channels=False, repeat_schemas=False,
                              use_summary_offsets=False, index_types=0),
    "no index": dict(index_types=0),
    "no chunks": dict(use_chunking=False),
    "no statistics": dict(use_statistics=False),
    "no repeated channels and schemas": dict(repeat_channels=False, repeat_schemas=False),
    "no summary offsets": dict(use_summary_offsets=False),
    "no CRCs": dict(enable_crcs=False),
}


def write_mcap(path: Path, n: int = 300, chunk_size: int = 4096, schema: bytes | None = None, **options) -> Path:
    """``n`` BatteryStates on /racecar/battery by the ``mcap`` Writer with ``options``."""
    from mcap.writer import IndexType, Writer

    if "index_types" in options:
        options["index_types"] = IndexType(options["index_types"])
    with open(path, "wb") as f:
        w = Writer(f, chunk_size=chunk_size, **options)
        w.start(profile="ros2", library="test corpus")
        sid = w.register_schema(TYPE, "ros2msg", schema if schema is not None else schema_text().encode())
        cid = w.register_channel(TOPIC, "cdr", sid)
        for seq, (ns, data) in enumerate(payloads(n)):
            w.add_message(cid, log_time=ns, data=data, publish_time=ns, sequence=seq)
        w.finish()
    return path


#: foxglove-sdk's MCAPWriteOptions, each off
FOXGLOVE_OPTIONS = {
    "no summary at all": dict(emit_statistics=False, emit_summary_offsets=False, emit_message_indexes=False,
                              emit_chunk_indexes=False, repeat_channels=False, repeat_schemas=False),
    "no statistics": dict(emit_statistics=False),
    "no summary offsets": dict(emit_summary_offsets=False),
    "no message indexes": dict(emit_message_indexes=False),
    "no chunk indexes": dict(emit_chunk_indexes=False),
    "no chunks": dict(use_chunks=False),
    "no repeated channels and schemas": dict(repeat_channels=False, repeat_schemas=False),
    "no CRCs": dict(calculate_chunk_crcs=False, calculate_data_section_crc=False,
                    calculate_summary_section_crc=False),
}


def write_foxglove(path: Path, n: int = 300, **options) -> Path:
    """``n`` BatteryStates on /racecar/battery by foxglove-sdk's MCAP writer with ``options``."""
    import foxglove
    from foxglove.mcap import MCAPWriteOptions

    ctx = foxglove.Context()
    writer = foxglove.open_mcap(str(path), allow_overwrite=True, context=ctx,
                                writer_options=MCAPWriteOptions(profile="ros2", chunk_size=4096, **options))
    ch = foxglove.Channel(TOPIC, message_encoding="cdr", context=ctx,
                          schema=foxglove.Schema(name=TYPE, encoding="ros2msg", data=schema_text().encode()))
    for ns, data in payloads(n):
        ch.log(data, log_time=ns)
    writer.close()
    return path


def chunk_offsets(path: Path) -> list[tuple[int, int]]:
    """(offset, length) of each chunk record of ``path``, by a linear walk of its records."""
    data = path.read_bytes()
    pos, out = 8, []
    while pos + 9 <= len(data):
        op, length = struct.unpack_from("<BQ", data, pos)
        if op == 0x06:
            out.append((pos, length))
        if op == 0x02:  # footer
            break
        pos += 9 + length
    return out


def chunk_messages(path: Path) -> list[int]:
    """Messages per chunk of ``path`` (mcap's StreamReader)."""
    from mcap.records import Chunk
    from mcap.stream_reader import breakup_chunk

    with open(path, "rb") as f:
        return [sum(1 for r in breakup_chunk(c) if type(r).__name__ == "Message")
                for c in StreamReader(f, emit_chunks=True).records if isinstance(c, Chunk)]


def corrupt_chunk(src: Path, dst: Path, k: int = 1) -> int:
    """``src`` with the compressed data of chunk ``k`` overwritten; returns the chunk's offset."""
    data = bytearray(src.read_bytes())
    off, length = chunk_offsets(src)[k]
    mid = off + 9 + length // 2
    data[mid:mid + 64] = b"\xa5" * 64
    dst.write_bytes(bytes(data))
    return off


def bad_uncompressed_size(src: Path, dst: Path, k: int = 1) -> int:
    """``src`` with chunk ``k``'s uncompressed-size field set to 2**62; returns the chunk's offset."""
    data = bytearray(src.read_bytes())
    off, _ = chunk_offsets(src)[k]
    struct.pack_into("<Q", data, off + 9 + 16, 2**62)  # after message start and end time
    dst.write_bytes(bytes(data))
    return off
