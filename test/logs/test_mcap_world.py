"""Issues 23 and 25: every valid MCAP is read, damage is named, schemas are held once.

* A complete MCAP without a summary (the ``mcap`` Writer or foxglove-sdk with the summary options
  off) crashed ``read_messages`` with ``UnboundLocalError``; any option off is now read right, a
  file without an index by a linear scan that a note says once.
* A corrupted chunk, a damaged uncompressed-size field and a schema that is not UTF-8 were raw
  tracebacks (``ZstdError``, ``OverflowError``, ``UnicodeDecodeError``): now one McapDamaged line
  naming the file, the record or topic and the byte offset; ``allow_truncated`` reads what came
  before.
* ``read_messages`` kept a decoded copy of the schema text with every message; now one per channel.
* rosbag2 ``metadata.yaml``: ``relative_file_paths`` as a string was read character by character,
  and ``../x.mcap`` was followed out of the bag folder.
"""
import pytest

import mcap_corpus as corpus
from racecar_sim_ros.logs.mcap_io import McapFormatError, read_messages, summarize

N = 300


def check_all_read(path, notes):
    want = corpus.payloads(N)
    got = [(m.log_time_ns, m.data) for m in read_messages(path, note=notes.append)]
    assert got == want
    assert [(m.log_time_ns, m.data) for m in read_messages(path, order="file")] == want
    assert summarize(path) == {corpus.TOPIC: {"type": corpus.TYPE, "count": N}}


@pytest.mark.parametrize("option", list(corpus.MCAP_WRITER_OPTIONS))
def test_mcap_writer_with_an_option_off_is_read_right(tmp_path, option):
    path = corpus.write_mcap(tmp_path / "w.mcap", N, **corpus.MCAP_WRITER_OPTIONS[option])
    notes = []
    check_all_read(path, notes)
    assert len(notes) <= 1 and all("linearly" in n for n in notes), notes  # a linear scan is said once


@pytest.mark.parametrize("option", list(corpus.FOXGLOVE_OPTIONS))
def test_foxglove_writer_with_an_option_off_is_read_right(tmp_path, option):
    path = corpus.write_foxglove(tmp_path / "f.mcap", N, **corpus.FOXGLOVE_OPTIONS[option])
    notes = []
    check_all_read(path, notes)
    assert len(notes) <= 1 and all("linearly" in n for n in notes), notes


def test_a_file_without_summary_says_it_is_read_linearly(tmp_path):
    path = corpus.write_mcap(tmp_path / "w.mcap", N, **corpus.MCAP_WRITER_OPTIONS["no summary at all"])
    notes = []
    assert sum(1 for _ in read_messages(path, note=notes.append)) == N
    assert notes == [f"{path}: no summary section; reading it linearly from the start"]


@pytest.mark.parametrize("damage", ["corrupted chunk", "bad uncompressed size"])
@pytest.mark.parametrize("summary", [True, False])
def test_a_damaged_chunk_is_one_line_with_file_and_offset(tmp_path, damage, summary):
    opts = {} if summary else corpus.MCAP_WRITER_OPTIONS["no summary at all"]
    good = corpus.write_mcap(tmp_path / "good.mcap", N, **opts)
    bad = tmp_path / "bad.mcap"
    off = (corpus.corrupt_chunk if damage == "corrupted chunk" else corpus.bad_uncompressed_size)(good, bad, k=1)
    with pytest.raises(McapFormatError) as e:
        list(read_messages(bad))
    text = str(e.value)
    assert "\n" not in text and str(bad) in text and f"at byte {off}" in text and "chunk" in text, text
    assert "--allow-truncated" in text and "Pass allow_truncated" not in text, text
    notes = []
    first = corpus.chunk_messages(good)[0]
    got = [(m.log_time_ns, m.data) for m in read_messages(bad, allow_truncated=True, note=notes.append)]
    assert got == corpus.payloads(N)[:first]  # chunk 0, exactly
    assert any(f"stopped at byte {off}" in n for n in notes), notes


@pytest.mark.parametrize("summary", [True, False])
def test_a_schema_that_is_not_utf8_names_file_and_topic(tmp_path, summary):
    opts = {} if summary else corpus.MCAP_WRITER_OPTIONS["no summary at all"]
    path = corpus.write_mcap(tmp_path / "latin.mcap", 10, schema="float32 voltage # \u00b0C".encode("latin-1"), **opts)
    with pytest.raises(McapFormatError) as e:
        list(read_messages(path))
    text = str(e.value)
    assert str(path) in text and corpus.TOPIC in text and "not UTF-8" in text and "at byte" in text, text


def test_the_schema_text_is_held_once_per_channel(tmp_path):
    path = corpus.write_mcap(tmp_path / "w.mcap", N)
    msgs = list(read_messages(path))
    assert len(msgs) == N and all(m.schema_text is msgs[0].schema_text for m in msgs)
    assert not hasattr(msgs[0], "__dict__")  # slots: topic, type and schema come from the one channel


def _bag(tmp_path, listing):
    bag = tmp_path / "bag"
    bag.mkdir()
    corpus.write_mcap(bag / "run_0.mcap", 20)
    (bag / "metadata.yaml").write_text("rosbag2_bagfile_information:\n  version: 5\n  storage_identifier: mcap\n"
                                       f"  relative_file_paths: {listing}\n")
    return bag


def test_rosbag2_relative_file_paths_as_a_string_is_one_file(tmp_path):
    bag = _bag(tmp_path, "run_0.mcap")
    assert sum(1 for _ in read_messages(bag)) == 20


def test_rosbag2_paths_out_of_the_folder_are_refused(tmp_path):
    corpus.write_mcap(tmp_path / "x.mcap", 5)
    bag = _bag(tmp_path, "[../x.mcap]")
    with pytest.raises(McapFormatError, match=r"relative_file_paths names '\.\./x\.mcap', outside the bag folder"):
        list(read_messages(bag))
