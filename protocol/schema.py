# The message definitions of the strut-board protocol: the one source both sides import.
#
# Written in the common subset of CPython and MicroPython (no typing, no dataclasses, no
# f-strings): the host imports it as tensegrity_protocol.schema, the firmware as strut.schema
# (the same file, copied to the board by `tensegrity flash`). See SPEC.md beside this file.

VERSION = 1  # the wire version, byte 0 of every packet
PROTOCOL_MINOR = 4  # SPEC.md's revision: 1.4 (told in the identity message)

# header: version, flags, seq, msg id, payload length; then payload; then (signed frames) the
# signature trailer; then CRC-32 (LE) as the last 4 bytes
HEADER_FMT = "<BBBBB"
HEADER_LEN = 5
CRC_LEN = 4
SIG_LEN = 13  # link id (1), counter (6, LE), tag (6): first 48 bits of an HMAC-SHA256
KEY_LEN = 32  # the signing key, bytes
MAX_PAYLOAD = 255
MAX_PACKET = HEADER_LEN + MAX_PAYLOAD + SIG_LEN + CRC_LEN  # 277
# canonical COBS adds one byte per started 254 bytes; plus the 0x00 delimiter
MAX_FRAME = MAX_PACKET + (MAX_PACKET + 253) // 254 + 1  # 280

# flags
FLAG_SIGNED = 0x01  # a signature trailer follows the payload (SPEC.md 7)
FLAGS_KNOWN = 0x01  # flags this revision implements; any other bit set: refused (error 5)

# error codes (NACK)
ERR_NONE = 0
ERR_UNKNOWN_MSG = 1
ERR_BAD_LENGTH = 2
ERR_OUT_OF_RANGE = 3
ERR_VERSION = 4
ERR_FLAGS = 5
ERR_BUSY = 6
ERR_IMU = 7
ERR_FAULTED = 8
ERR_AUTH = 9
ERRORS = {
    0: "none",
    1: "unknown message id",
    2: "payload length wrong for the message",
    3: "field out of range",
    4: "unsupported protocol version",
    5: "unsupported flags",
    6: "busy",
    7: "IMU error",
    8: "board is faulted: stop first",
    9: "not authenticated: unsigned, wrongly signed or replayed",
}

# telemetry's ax, ay, az, gx, gy, gz (raw) while the board has no fresh IMU sample (SPEC.md 5)
NO_READING = -32768

# fault codes (FAULT)
FAULT_LINK_LOST = 1
FAULT_WATCHDOG_RESET = 2
FAULT_IMU = 3
FAULT_LOW_BATTERY = 4
FAULT_BROWN_OUT = 5
FAULT_MOTOR = 6
FAULT_TASK = 7
FAULT_AUTH = 8
FAULT_RESET = 9
FAULTS = {
    1: "link lost: no valid command or heartbeat within the timeout; motors stopped",
    2: "the board was reset by its hardware watchdog",
    3: "IMU not answering",
    4: "battery low; motors stopped",
    5: "brown-out reset",
    6: "motor driver fault",
    7: "a firmware task failed: motors stopped, the task restarted (detail: which task)",
    8: "commands refused: not signed, wrongly signed or replayed (detail: how many so far)",
    9: "the board restarted unexpectedly (detail: reset cause, and 1 + the task it gave up on)",
}

# A message: (id, name, direction, fields, tail)
#   direction: "h2b" (host to board) or "b2h"
#   fields: tuple of (name, struct code, scale, low, high, unit); the physical value is
#           raw * scale, and raw must lie in [low, high] (raw units)
#   tail: None, or (name, max bytes, kind) for a variable-length last field ("ascii"/"utf8")
S16 = 32767  # speeds: -1..1 as -32767..32767 (0 is stopped; the paper's v = (s + 1) / 2)

MESSAGES = (
    # host to board
    (0x01, "set_speeds", "h2b", (
        ("m1", "h", 1.0 / S16, -S16, S16, "1"),
        ("m2", "h", 1.0 / S16, -S16, S16, "1"),
        ("m3", "h", 1.0 / S16, -S16, S16, "1"),
        ("ttl_ms", "H", 1, 0, 60000, "ms"),
    ), None),
    (0x02, "stop", "h2b", (), None),
    (0x03, "heartbeat", "h2b", (
        ("host_ms", "I", 1, 0, 0xFFFFFFFF, "ms"),
    ), None),
    (0x04, "get_info", "h2b", (), None),
    (0x05, "set_config", "h2b", (
        ("telemetry_hz", "H", 1, 0, 500, "Hz"),
        ("kick_ms", "H", 1, 0, 1000, "ms"),
        ("kick_threshold", "B", 1.0 / 127, 0, 127, "1"),
        ("accel_range", "B", 1, 0, 3, "code"),
        ("gyro_range", "B", 1, 0, 3, "code"),
        ("link_timeout_ms", "H", 1, 50, 250, "ms"),
    ), None),
    (0x06, "calibrate_imu", "h2b", (
        ("samples", "H", 1, 1, 2000, "1"),
    ), None),
    (0x07, "reset_odometry", "h2b", (), None),
    (0x08, "maintenance", "h2b", (), None),
    # board to host
    (0x80, "ack", "b2h", (
        ("acked_seq", "B", 1, 0, 255, "1"),
        ("acked_id", "B", 1, 0, 255, "1"),
    ), None),
    (0x81, "nack", "b2h", (
        ("acked_seq", "B", 1, 0, 255, "1"),
        ("acked_id", "B", 1, 0, 255, "1"),
        ("error", "B", 1, 0, 255, "code"),
    ), None),
    (0x82, "telemetry", "b2h", (
        ("board_ms", "I", 1, 0, 0xFFFFFFFF, "ms"),
        ("ax", "h", 0.001, -32768, 32767, "g"),
        ("ay", "h", 0.001, -32768, 32767, "g"),
        ("az", "h", 0.001, -32768, 32767, "g"),
        ("gx", "h", 0.001, -32768, 32767, "rad/s"),
        ("gy", "h", 0.001, -32768, 32767, "rad/s"),
        ("gz", "h", 0.001, -32768, 32767, "rad/s"),
        ("roll", "h", 0.0001, -31416, 31416, "rad"),
        ("pitch", "h", 0.0001, -31416, 31416, "rad"),
        ("yaw", "h", 0.0001, -31416, 31416, "rad"),
        ("odo_x", "h", 0.0001, -32768, 32767, "m"),
        ("odo_y", "h", 0.0001, -32768, 32767, "m"),
        ("m1", "b", 1.0 / 127, -127, 127, "1"),
        ("m2", "b", 1.0 / 127, -127, 127, "1"),
        ("m3", "b", 1.0 / 127, -127, 127, "1"),
        ("battery", "B", 0.02, 0, 255, "V"),
        ("dropped", "B", 1, 0, 255, "1"),
        ("watchdog", "B", 1, 0, 255, "1"),
    ), None),
    (0x83, "info", "b2h", (
        ("protocol", "B", 1, 0, 255, "1"),
        ("fw_major", "B", 1, 0, 255, "1"),
        ("fw_minor", "B", 1, 0, 255, "1"),
        ("fw_patch", "B", 1, 0, 255, "1"),
        ("n_motors", "B", 1, 0, 8, "1"),
        ("board_id", "Q", 1, 0, 0xFFFFFFFFFFFFFFFF, "1"),
    ), ("board", 32, "ascii")),
    (0x84, "fault", "b2h", (
        ("code", "B", 1, 0, 255, "code"),
        ("board_ms", "I", 1, 0, 0xFFFFFFFF, "ms"),
        ("detail", "H", 1, 0, 65535, "1"),
    ), None),
    (0x85, "log", "b2h", (
        ("level", "B", 1, 0, 255, "code"),
    ), ("text", 200, "utf8")),
    (0x86, "identity", "b2h", (
        ("protocol_minor", "B", 1, 0, 255, "1"),
        ("schema_hash", "I", 1, 0, 0xFFFFFFFF, "1"),
        ("signing", "B", 1, 0, 255, "code"),
        ("auth_refused", "H", 1, 0, 65535, "1"),
        ("counter_floor", "Q", 1, 0, 0xFFFFFFFFFFFF, "1"),
    ), None),
)


def struct_format(fields):
    """The struct format of a message's fixed fields, little-endian."""
    return "<" + "".join(f[1] for f in fields)


BY_ID = {}
BY_NAME = {}
for _m in MESSAGES:
    BY_ID[_m[0]] = _m
    BY_NAME[_m[1]] = _m
