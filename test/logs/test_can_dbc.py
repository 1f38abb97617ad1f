"""The can source and the DBC's meaning, on python-can's virtual bus with DBCs written by cantools
(test/can_corpus.py): value-table entries, values beyond the declared range and undeclared
multiplexer values are counted under their own names and never become samples; multiplexed
messages decode per bank; the DBC loads leniently and only the mapped message is checked; a CAN FD
frame of the wrong length is malformed; two messages on one id are told apart by name or refused."""
import os

import can
import numpy as np
import pytest

from can_corpus import bank_data, bms_database, pack_data, write_bms_dbc
from racecar_sim_ros.logs.sources import FRAME_KINDS, CanConfig, CanSource, SourceError

pytestmark = pytest.mark.timeout(300)  # a failure bound only


def _run(dbc, frames, **cfg):
    """(the blocks' stamps [ns], voltages, currents, the counters) after every frame was received."""
    chan = f"racecar_dbc_{os.getpid()}_{id(frames)}"
    base = dict(interface="virtual", channel=chan, dbc_file=str(dbc), message="BMS_Pack",
                voltage_signal="PackVoltage", current_signal="PackCurrent")
    base.update(cfg)
    src = CanSource(CanConfig(**base))
    src.open()
    car = can.Bus(interface="virtual", channel=chan)
    stamps, u, i = [], [], []
    try:
        src.start()
        for f in frames:
            car.send(f)
        while src.counts["frames"] < len(frames):  # the virtual bus queued every frame at send
            b = src.read(1.0)
            if b is not None:
                stamps += b.stamps_ns.tolist()
                u += b.voltage_v.tolist()
                i += (b.current_a.tolist() if b.current_a is not None else [])
    finally:
        car.shutdown()
        src.close()
    counts = src.status()
    assert sum(int(counts[k]) for k in FRAME_KINDS) == int(counts["frames"]) == len(frames)
    return np.array(stamps), np.array(u), np.array(i), counts


def _frame(fid, data, **kw):
    return can.Message(arbitration_id=fid, data=data, is_extended_id=False, **kw)


def test_value_table_entries_are_counted_by_name_never_published(tmp_path):
    dbc = write_bms_dbc(tmp_path / "bms.dbc")
    db = bms_database()
    raws = [890] * 20 + [1023, 890, 1022, 890, 1023] + [890] * 5  # 445 V, then "Fault", "Unknown"
    frames = [_frame(0x100, pack_data(db, r)) for r in raws]
    frames.append(_frame(0x100, pack_data(db, 890, current_raw=-32768)))  # the current's "Init"
    stamps, u, i, c = _run(dbc, frames)
    assert len(u) == 27 and np.all(u == 445.0) and np.allclose(i, 20.0)
    assert c["value_table"] == 4 and c["decoded"] == 27 and c["malformed"] == 0
    assert c["value_table:PackVoltage=Fault"] == 2 and c["value_table:PackVoltage=Unknown"] == 1
    assert c["value_table:PackCurrent=Init"] == 1
    # the withheld frames kept their slots on the 100 Hz cycle
    assert stamps[21] - stamps[20] == 20_000_000 and stamps[22] - stamps[21] == 20_000_000


def test_values_beyond_the_declared_range_are_counted_never_published(tmp_path):
    dbc = write_bms_dbc(tmp_path / "bms.dbc")
    db = bms_database()
    raws = [800, 1001, 1000, 1020, 0]  # 400 V, 500.5 V > max 500, 500 V (max itself), 510 V, 0 V
    _, u, _, c = _run(dbc, [_frame(0x100, pack_data(db, r)) for r in raws])
    assert list(u) == [400.0, 500.0, 0.0]
    assert c["out_of_range"] == 2 and c["out_of_range:PackVoltage>max"] == 2


def test_multiplexed_message_decodes_per_bank(tmp_path):
    dbc = write_bms_dbc(tmp_path / "bms.dbc")
    db = bms_database()
    frames = []
    for k in range(30):
        frames.append(_frame(0x200, bank_data(db, k % 3, 40.0 + k % 3)))
    frames.append(_frame(0x200, bank_data(db, 7, 41.0)))  # a bank the DBC does not declare
    stamps, u, _, c = _run(dbc, frames, message="BMS_Banks", voltage_signal="BankVoltage1", current_signal="")
    assert len(u) == 10 and np.allclose(u, 41.0)
    assert c["other_mux"] == 20 and c["malformed"] == 0 and c["invalid_mux"] == 1 and c["invalid_mux:Bank"] == 1
    assert set(np.diff(stamps)) == {30_000_000}  # every bank's frame is a slot of the message's 100 Hz


def test_mapping_names_the_multiplexer_value(tmp_path):
    dbc = write_bms_dbc(tmp_path / "bms.dbc")
    db = bms_database()
    frames = [_frame(0x200, bank_data(db, k % 3, 40.0 + k % 3)) for k in range(30)]
    kw = dict(message="BMS_Banks", voltage_signal="PageVoltage", current_signal="")
    _, u, _, c = _run(dbc, frames, **kw)
    assert len(u) == 20 and c["other_mux"] == 10  # PageVoltage is in banks 0 and 1
    _, u, _, c = _run(dbc, frames, mux_value=1, **kw)
    assert len(u) == 10 and np.allclose(u, 41.0) and c["other_mux"] == 20
    with pytest.raises(SourceError) as ei:
        _run(dbc, frames, mux_value=2, **kw)
    assert str(ei.value) == ("parameter can.mux_value = 2: PageVoltage of BMS_Banks are sent under multiplexer "
                             "Bank = 0, 1 only")
    with pytest.raises(SourceError, match="can.mux_value = 1: signal PackVoltage of BMS_Pack is not multiplexed"):
        _run(dbc, frames, mux_value=1)
    with pytest.raises(SourceError, match="BankVoltage0, BankVoltage1 are never in one frame"):
        _run(dbc, frames, message="BMS_Banks", voltage_signal="BankVoltage0", current_signal="BankVoltage1")


def test_dbc_loads_leniently_and_the_mapped_message_is_checked(tmp_path):
    import cantools

    dbc = write_bms_dbc(tmp_path / "vendor.dbc", vendor_debug=True)
    with pytest.raises(Exception, match="overlapping"):  # what strict loading did to the whole file
        cantools.database.load_file(str(dbc), strict=True)
    _, u, _, c = _run(dbc, [_frame(0x100, pack_data(bms_database(), 900))])
    assert list(u) == [450.0]
    with pytest.raises(SourceError) as ei:
        _run(dbc, [], message="Vendor_Debug", voltage_signal="DebugA", current_signal="")
    text = str(ei.value)
    assert text == ("parameter can.message = 'Vendor_Debug': message Vendor_Debug of vendor.dbc is not usable: "
                    "The signals DebugB and DebugA are overlapping in message Vendor_Debug.")


def test_can_fd_frame_of_the_wrong_length_is_malformed(tmp_path):
    dbc = write_bms_dbc(tmp_path / "bms.dbc")
    good = pack_data(bms_database(), 890)
    frames = [_frame(0x100, good), _frame(0x100, good + bytes(56), is_fd=True), _frame(0x100, good[:6]),
              _frame(0x100, good, is_fd=True)]
    _, u, _, c = _run(dbc, frames)
    assert list(u) == [445.0, 445.0]
    assert c["malformed"] == 2 and c["malformed:length=64"] == 1 and c["malformed:length=6"] == 1


def test_two_messages_on_one_id_by_name_or_refused(tmp_path):
    dbc = write_bms_dbc(tmp_path / "twin.dbc", twin_on_pack_id=True)
    frames = [_frame(0x100, pack_data(bms_database(), 890)) for _ in range(5)]
    _, u, _, c = _run(dbc, frames)  # by name: BMS_Pack, though VCU_Cmd is the id's last message
    assert list(u) == [445.0] * 5 and c["malformed"] == 0
    with pytest.raises(SourceError) as ei:
        _run(dbc, frames, message="0x100")
    assert str(ei.value) == ("parameter can.message = '0x100': messages BMS_Pack, VCU_Cmd of the DBC share "
                             "frame id 0x100: name the one the BMS sends")


def test_a_negative_value_table_entry_of_an_unsigned_signal_is_its_all_ones_raw(tmp_path):
    """opendbc's Ford DBCs write "-1 Faulty_FFFFFFFFFFFF" for an unsigned signal: the sender sends
    all bits set, and that is the fault value, not a measurement."""
    from cantools.database.can import Database, Message, Signal
    from cantools.database.conversion import BaseConversion

    conv = BaseConversion.factory(scale=0.1, offset=0.0, choices={-1: "Faulty_FFFF"}, is_float=False)
    msg = Message(0x100, "BMS_Pack", 8, [Signal("PackVoltage", 0, 16, conversion=conv)], cycle_time=10)
    dbc = tmp_path / "ford_style.dbc"
    dbc.write_text(Database([msg]).as_dbc_string())
    frames = [_frame(0x100, bytes([0xC4, 0x09]) + bytes(6)), _frame(0x100, bytes([0xFF, 0xFF]) + bytes(6))]
    _, u, _, c = _run(dbc, frames, current_signal="")
    assert list(u) == [250.0] and c["value_table:PackVoltage=Faulty_FFFF"] == 1
