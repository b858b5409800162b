"""CANopen constants shared by the Elmo driver, the emulated drives and the log decoder.

COB-IDs (CiA 301 predefined connection set), object indices (CiA 402 / Elmo, see FIELD-NOTES), EMCY
error-code texts and the worst-case CAN frame length used for bus-load figures.
"""

from __future__ import annotations

from importlib import resources

NMT_COB = 0x000
SYNC_COB = 0x080
EMCY_BASE = 0x080
TPDO1_BASE = 0x180
TPDO3_BASE = 0x380  # PDO2 (0x280/0x300) is Elmo's binary interpreter: cyclic data in PDO1/3/4
RPDO1_BASE = 0x200
SDO_TX_BASE = 0x580  # server -> client (drive answers)
SDO_RX_BASE = 0x600  # client -> server (master requests)
HEARTBEAT_BASE = 0x700

#: The console's own node-id as a heartbeat producer (0x700 + 127); the drives consume it via 0x1016.
MASTER_NODE_ID = 127

NMT_START = 0x01
NMT_STOP = 0x02
NMT_PRE_OPERATIONAL = 0x80
NMT_RESET_NODE = 0x81
NMT_RESET_COMMUNICATION = 0x82
#: Heartbeat states (CiA 301): boot-up 0, stopped 4, operational 5, pre-operational 127.
NMT_BOOT_UP_STATE = 0
NMT_OPERATIONAL_STATE = 5
NMT_STATE_NAMES = {0: "boot-up", 4: "stopped", 5: "operational", 127: "pre-operational"}
NMT_COMMAND_NAMES = {
    NMT_START: "start",
    NMT_STOP: "stop",
    NMT_PRE_OPERATIONAL: "enter pre-operational",
    NMT_RESET_NODE: "reset node",
    NMT_RESET_COMMUNICATION: "reset communication",
}

DEVICE_TYPE = 0x1000
ERROR_REGISTER = 0x1001
ERROR_HISTORY = 0x1003  # sub0: number of errors, sub1 newest
SOFTWARE_VERSION = 0x100A  # manufacturer software version (string), where offered
CONSUMER_HEARTBEAT = 0x1016
PRODUCER_HEARTBEAT = 0x1017
IDENTITY = 0x1018
RPDO1_COMM = 0x1400
RPDO1_MAP = 0x1600
TPDO1_COMM = 0x1800
TPDO1_MAP = 0x1A00
TPDO3_COMM = 0x1802
TPDO3_MAP = 0x1A02
ELMO_EXTENDED_ERROR = 0x2081  # sub5: motor fault reason
ERROR_CODE = 0x603F
CONTROLWORD = 0x6040
STATUSWORD = 0x6041
MODES_OF_OPERATION = 0x6060
MODES_DISPLAY = 0x6061
POSITION_ACTUAL = 0x6064
SENSOR_SELECTION = 0x606A  # source of 0x606C: 0 position encoder, 1 velocity sensor
VELOCITY_ACTUAL = 0x606C
RATED_CURRENT = 0x6075
CURRENT_ACTUAL = 0x6078
TARGET_POSITION = 0x607A
IP_DATA = 0x60C1  # sub1
IP_PERIOD = 0x60C2  # sub1 value (ms on Elmo), sub2 index (-3)
SUPPORTED_MODES = 0x6502

COB_ID_INVALID = 0x80000000

OBJECT_NAMES = {
    DEVICE_TYPE: "device type",
    ERROR_REGISTER: "error register",
    ERROR_HISTORY: "pre-defined error field",
    SOFTWARE_VERSION: "manufacturer software version",
    CONSUMER_HEARTBEAT: "consumer heartbeat",
    PRODUCER_HEARTBEAT: "producer heartbeat",
    IDENTITY: "identity",
    RPDO1_COMM: "RPDO1 communication",
    RPDO1_MAP: "RPDO1 mapping",
    TPDO1_COMM: "TPDO1 communication",
    TPDO1_MAP: "TPDO1 mapping",
    TPDO3_COMM: "TPDO3 communication",
    TPDO3_MAP: "TPDO3 mapping",
    ELMO_EXTENDED_ERROR: "Elmo extended error",
    ERROR_CODE: "error code",
    CONTROLWORD: "controlword",
    STATUSWORD: "statusword",
    MODES_OF_OPERATION: "modes of operation",
    MODES_DISPLAY: "modes of operation display",
    POSITION_ACTUAL: "position actual",
    SENSOR_SELECTION: "sensor selection code",
    VELOCITY_ACTUAL: "velocity actual",
    RATED_CURRENT: "motor rated current",
    CURRENT_ACTUAL: "current actual",
    TARGET_POSITION: "target position",
    IP_DATA: "interpolation data record",
    IP_PERIOD: "interpolation time period",
    SUPPORTED_MODES: "supported drive modes",
}

#: EMCY / 0x603F error codes (CiA 301 / 402 classes and the ones Elmo documents); longest prefix wins.
EMCY_TEXTS = (
    (0x0000, 0xFF00, "error reset / no error"),
    (0x1000, 0xFF00, "generic error"),
    (0x2310, 0xFFFF, "continuous over-current"),
    (0x2340, 0xFFFF, "short circuit"),
    (0x2000, 0xF000, "current"),
    (0x3110, 0xFFFF, "mains over-voltage"),
    (0x3120, 0xFFFF, "mains under-voltage"),
    (0x3000, 0xF000, "voltage"),
    (0x4310, 0xFFFF, "drive over-temperature"),
    (0x4000, 0xF000, "temperature"),
    (0x5441, 0xFFFF, "inhibit / enable input"),
    (0x5000, 0xFF00, "device hardware"),
    (0x6180, 0xFFFF, "Elmo: stack overflow / software error"),
    (0x6000, 0xF000, "device software"),
    (0x7300, 0xFF00, "sensor (feedback) error"),
    (0x7000, 0xFF00, "additional modules"),
    (0x8110, 0xFFFF, "CAN overrun (objects lost)"),
    (0x8130, 0xFFFF, "life guard / heartbeat error"),
    (0x8140, 0xFFFF, "recovered from bus-off"),
    (0x8611, 0xFFFF, "following error"),
    (0x8000, 0xF000, "monitoring"),
    (0x9000, 0xFF00, "external error"),
    (0xFF00, 0xFF00, "device specific"),
)


def emcy_text(code: int) -> str:
    """Plain-language meaning of an EMCY / 0x603F error code."""
    for value, mask, text in EMCY_TEXTS:
        if code & mask == value:
            return text
    return "unknown"


def object_name(index: int) -> str:
    return OBJECT_NAMES.get(index, "object")


def frame_bits_worst_case(dlc: int) -> int:
    """Worst-case length of a CAN 2.0A data frame with ``dlc`` bytes, stuff bits and the 3-bit
    inter-frame space included: 47 + 8n + floor((34 + 8n - 1) / 4) (135 bits for 8 bytes, 55 for 0)."""
    if not 0 <= dlc <= 8:
        raise ValueError(f"dlc must be within [0, 8], got {dlc!r}")
    return 47 + 8 * dlc + (34 + 8 * dlc - 1) // 4


def eds_path() -> str:
    """Path of our EDS (the objects the driver and the emulated drives use)."""
    return str(resources.files("hardware.elmo").joinpath("elmo_whistle.eds"))
