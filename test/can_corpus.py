"""DBC files of the kinds BMS vendors ship, written by cantools itself (``Database.as_dbc_string``):

* ``BMS_Pack`` (0x100, 8 bytes, 100 Hz): ``PackVoltage`` little-endian unsigned 10 bit, 0.5 V,
  declared [0, 500] V, value table 1023 = "Fault", 1022 = "Unknown"; ``PackCurrent`` big-endian
  signed 16 bit, 0.1 A, declared [-1000, 1000] A, value table -32768 = "Init";
* ``BMS_Banks`` (0x200, 8 bytes, 100 Hz): multiplexer ``Bank`` (0, 1, 2), ``BankVoltage0/1/2``
  one per bank, and ``PageVoltage`` sent under banks 0 and 1 (SG_MUL_VAL_);
* optionally ``Vendor_Debug`` (0x300): two overlapping signals (cantools' strict mode refuses the file);
* optionally ``VCU_Cmd`` on 0x100 too (two messages on one id).
"""
from cantools.database.can import Database, Message, Signal
from cantools.database.conversion import BaseConversion


def _conv(scale, offset=0.0, choices=None):
    return BaseConversion.factory(scale=scale, offset=offset, choices=choices, is_float=False)


def bms_database(twin_on_pack_id: bool = False, vendor_debug: bool = False) -> Database:
    volt = Signal("PackVoltage", 0, 10, conversion=_conv(0.5, 0, {1023: "Fault", 1022: "Unknown"}),
                  minimum=0, maximum=500, unit="V")
    cur = Signal("PackCurrent", 23, 16, byte_order="big_endian", is_signed=True,
                 conversion=_conv(0.1, 0, {-32768: "Init"}), minimum=-1000, maximum=1000, unit="A")
    pack = Message(0x100, "BMS_Pack", 8, [volt, cur], cycle_time=10)
    bank = Signal("Bank", 0, 8, is_multiplexer=True, conversion=_conv(1, 0))
    banks = [Signal(f"BankVoltage{k}", 15, 16, byte_order="big_endian", conversion=_conv(0.01), minimum=0,
                    maximum=100, multiplexer_ids=[k], multiplexer_signal="Bank", unit="V") for k in range(3)]
    page = Signal("PageVoltage", 24, 16, conversion=_conv(0.01), minimum=0, maximum=100, multiplexer_ids=[0, 1],
                  multiplexer_signal="Bank", unit="V")
    mux = Message(0x200, "BMS_Banks", 8, [bank, *banks, page], cycle_time=10)
    debug = Message(0x300, "Vendor_Debug", 8, [Signal("DebugA", 0, 16), Signal("DebugB", 8, 16)], strict=False)
    msgs = [pack, mux] + ([debug] if vendor_debug else [])
    if twin_on_pack_id:
        msgs.append(Message(0x100, "VCU_Cmd", 2, [Signal("Torque", 0, 16)]))
    return Database(msgs, strict=False)


def write_bms_dbc(path, twin_on_pack_id: bool = False, vendor_debug: bool = False):
    path.write_text(bms_database(twin_on_pack_id, vendor_debug).as_dbc_string())
    return path


def pack_data(db: Database, voltage_raw: int, current_raw: int = 200) -> bytes:
    """BMS_Pack's 8 bytes with these raw values (raw, so value-table entries can be sent)."""
    m = db.get_message_by_name("BMS_Pack")
    return m.encode({"PackVoltage": voltage_raw, "PackCurrent": current_raw}, scaling=False, strict=False)


def bank_data(db: Database, bank: int, volts: float) -> bytes:
    """BMS_Banks' 8 bytes for bank ``bank`` (0..2 declared; others written raw) at ``volts``."""
    m = db.get_message_by_name("BMS_Banks")
    if bank in (0, 1, 2):
        sig = {"Bank": bank, f"BankVoltage{bank}": volts}
        if bank < 2:
            sig["PageVoltage"] = volts
        return m.encode(sig)
    return bytes([bank]) + m.encode({"Bank": 2, "BankVoltage2": volts})[1:]
