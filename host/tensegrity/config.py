"""Robot configs in TOML: which robot, on which port, with which tracker. Validated, with
messages that name the bad key.

    [robot]
    kind = "qik"                  # or "strut"
    port = "/dev/ttyUSB0"         # any pyserial URL: COM3, socket://host:7777, rfc2217://...
    baud = 19200                  # qik: 1200-38400
    timeout_s = 0.5               # qik: the controllers' own serial timeout
    kick_ms = 200
    kick_threshold = 12           # of 127: faster motors start at full speed (the authors')
    motors = [{device = 0, channel = 0, sign = 1}, {device = 0, channel = 1},
              {device = 1, channel = 0}]

    # strut: port, baud, ttl_ms (the board's own stop), ack_timeout_s = 0.1 and retries = 3
    # (how long to wait for each ack, how often to send again: more on a slow radio link)

    [tracker]
    kind = "mocap"                # or "imu" (strut only), "manual"
    system = "optitrack"          # mocap: a libmotioncapture kind
    hostname = "192.168.1.10"
    rigid_body = "tensegrity"

    # camera (docs/hardware.md): a webcam over the floor, the robot's cards and floor markers
    # kind = "camera"
    # device = 0                  # an index, "/dev/video0", "http://HOST:PORT/..." (MJPEG),
    #                             # or a video file
    # calibration = "camera.json" # from `tensegrity camera calibrate`, beside this file
    # width = 1280, height = 720, fps = 30, latency_s = 0.03, max_age_s = 0.5
    # pair_gap_mm = 41.4          # measured: the distance between two parallel struts' axes
    # floor = {"20" = [-20, 15], "21" = [20, 15], "22" = [20, -15], "23" = [-20, -15]}  # cm
    # floor_marker_mm = 60, marker_mm = 20, lift_mm = 18.5

    [trial]
    yaw_rule = "strikes"          # or "plain"

    [operator]                    # who resets the robot between trials
    kind = "console"              # the person at the keyboard; "world": the simulator
                                  # (tensegrity sim board), with url = "tcp://HOST:PORT"
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any

from . import TensegrityError


class ConfigError(TensegrityError, ValueError):
    pass


# What each table takes: key -> (the TOML types allowed, what is expected, in words). A key
# missing here is unknown; every check runs before anything is opened or imported.
_STR = (str,)
_INT = (int,)
_NUM = (int, float)
_TABLE = (dict,)

ROBOT_SCHEMA: dict[str, dict[str, tuple[tuple[type, ...], str]]] = {
    "qik": {
        "kind": (_STR, '"qik" or "strut"'),
        "port": (_STR, 'a serial port or pyserial URL, as a string ("/dev/ttyUSB0")'),
        "baud": (_INT, "an integer baud rate, 1200 to 38400 (the Qik's range)"),
        "timeout_s": (_NUM, "a number of seconds, 0.262 to 503 (the Qik's serial timeout)"),
        "kick_ms": (_INT, "an integer number of milliseconds, 0 to 1000"),
        "kick_threshold": (_INT, "an integer, 0 to 127 (of full speed 127)"),
        "motors": ((list,), "an array of 3 tables {device = 0, channel = 0, sign = 1}"),
        "heartbeat_s": (_NUM, "a number of seconds, shorter than timeout_s"),
    },
    "strut": {
        "kind": (_STR, '"qik" or "strut"'),
        "port": (_STR, 'a serial port or pyserial URL, as a string ("socket://HOST:PORT")'),
        "baud": (_INT, "an integer baud rate, at least 1200 (the board's USB serial: 115200)"),
        "ttl_ms": (_INT, "an integer number of milliseconds, 0 (off) to 60000"),
        "ack_timeout_s": (_NUM, "a number of seconds to wait for each ack, 0.01 to 10"),
        "retries": (_INT, "an integer number of retries, 0 to 20"),
    },
}
TRACKER_SCHEMA: dict[str, dict[str, tuple[tuple[type, ...], str]]] = {
    "mocap": {
        "kind": (_STR, "a tracker kind"),
        "system": (_STR, 'a libmotioncapture system name, as a string ("optitrack", "vicon")'),
        "hostname": (_STR, 'the motion-capture server, as a string ("192.168.1.10")'),
        "rigid_body": (_STR, "the rigid body's name, as a string"),
        "max_age_s": (_NUM, "a number of seconds, > 0"),
        "options": (_TABLE, "a table of the system's options"),
    },
    "imu": {
        "kind": (_STR, "a tracker kind"),
        "max_age_s": (_NUM, "a number of seconds, > 0"),
        "calibrate_samples": (_INT, "an integer number of samples, 1 to 10000"),
    },
    "manual": {"kind": (_STR, "a tracker kind")},
    "camera": {
        "kind": (_STR, "a tracker kind"),
        "device": ((int, str), "a camera index, a device path, an http:// stream or a video file"),
        "calibration": (_STR, "the calibration file's path, as a string"),
        "width": (_INT, "an integer width in pixels, 16 to 8192"),
        "height": (_INT, "an integer height in pixels, 16 to 8192"),
        "fps": (_NUM, "a frame rate, > 0 and at most 240"),
        "latency_s": (_NUM, "a number of seconds, 0 to 1"),
        "max_age_s": (_NUM, "a number of seconds, > 0"),
        "pair_gap_mm": (_NUM, "the gap between parallel struts' axes in mm, measured"),
        "marker_mm": (_NUM, "the robot's printed marker size in mm"),
        "lift_mm": (_NUM, "the card's height over its strut's axis in mm"),
        "floor": (_TABLE, 'a table of floor marker ids to [x_cm, y_cm] ("20" = [-20, 15])'),
        "floor_marker_mm": (_NUM, "the floor markers' printed size in mm"),
    },
    "world": {
        "kind": (_STR, "a tracker kind"),
        "url": (_STR, 'the world\'s address, as a string ("tcp://HOST:PORT")'),
    },
}
TRIAL_SCHEMA = {
    "yaw_rule": (_STR, '"strikes" (the authors\' code) or "plain" (the paper\'s text)'),
    "trial_s": (_NUM, "a number of seconds, > 0 and at most 60"),
}
OPERATOR_SCHEMA = {
    "console": {"kind": (_STR, '"console" or "world"')},
    "world": {
        "kind": (_STR, '"console" or "world"'),
        "url": (_STR, 'the world\'s address, as a string ("tcp://HOST:PORT")'),
    },
}
MOTOR_SCHEMA = {
    "device": (_INT, "an integer Qik device id, 0 to 127"),
    "channel": (_INT, "0 (M0) or 1 (M1)"),
    "sign": (_INT, "1, or -1 for a motor wired the other way round"),
}
#: ranges checked here, before any robot opens: key -> (low, high)
RANGES = {
    ("qik", "baud"): (1200, 38400),
    ("qik", "timeout_s"): (0.262, 0.262 * 15 * 128),
    ("qik", "kick_ms"): (0, 1000),
    ("qik", "kick_threshold"): (0, 127),
    ("qik", "heartbeat_s"): (0.001, 503),
    ("strut", "baud"): (1200, 10_000_000),
    ("strut", "ttl_ms"): (0, 60000),
    ("strut", "ack_timeout_s"): (0.01, 10),
    ("strut", "retries"): (0, 20),
    ("tracker", "max_age_s"): (1e-3, 60),
    ("tracker", "width"): (16, 8192),
    ("tracker", "height"): (16, 8192),
    ("tracker", "fps"): (1e-3, 240),
    ("tracker", "latency_s"): (0, 1),
    ("tracker", "pair_gap_mm"): (10, 200),
    ("tracker", "marker_mm"): (1, 200),
    ("tracker", "lift_mm"): (0, 100),
    ("tracker", "floor_marker_mm"): (1, 1000),
    ("tracker", "calibrate_samples"): (1, 10000),
    ("trial", "trial_s"): (1e-3, 60),
}


def _found(value: Any) -> str:
    """What was found, as a TOML user reads it: its type in TOML's words, and the value."""
    kinds = {
        bool: "a boolean",
        int: "an integer",
        float: "a number",
        str: "a string",
        list: "an array",
        dict: "a table",
    }
    kind = next((w for t, w in kinds.items() if type(value) is t), type(value).__name__)
    shown = repr(value) if not isinstance(value, dict) else "{" + ", ".join(value) + "}"
    if len(shown) > 60:
        shown = shown[:57] + "..."
    return f"{kind} {shown}" if kind != "a table" else f"a table of {shown}"


class _Checker:
    """Checks one file's tables; every message names the file, the table and the key."""

    def __init__(self, path: str | Path) -> None:
        self.path = path

    def fail(self, table: str, key: str | None, expected: str, value: Any = None) -> None:
        where = f"[{table}]" + (f" {key}" if key else "")
        found = "it is missing" if value is _MISSING else f"found {_found(value)}"
        raise ConfigError(f"{self.path}: {where}: expected {expected}; {found}")

    def table(self, name: str, value: Any) -> dict[str, Any]:
        if not isinstance(value, dict):
            self.fail(name, None, "a table", value)
        return value

    def keys(self, name: str, table: dict[str, Any], schema: dict[str, Any], kind=None) -> None:
        unknown = sorted(set(table) - set(schema))
        if unknown:
            what = f" for kind {kind!r}" if kind else ""
            raise ConfigError(
                f"{self.path}: [{name}]: unknown key(s) {', '.join(unknown)}{what}; "
                f"allowed: {', '.join(sorted(schema))}"
            )
        for key, value in table.items():
            types, expected = schema[key]
            if isinstance(value, bool) and bool not in types or not isinstance(value, types):
                self.fail(name, key, expected, value)
            rng = RANGES.get((kind if name == "robot" else name, key))
            if rng is not None and not rng[0] <= value <= rng[1]:
                self.fail(name, key, expected, value)

    def kind(self, name: str, table: dict[str, Any], kinds) -> str:
        kind = table.get("kind")
        if not isinstance(kind, str) or kind not in kinds:
            self.fail(
                name,
                "kind",
                "one of " + ", ".join(f'"{k}"' for k in kinds),
                _MISSING if "kind" not in table else table["kind"],
            )
        return kind

    def require(self, name: str, table: dict[str, Any], key: str, schema) -> None:
        if key not in table:
            self.fail(name, key, schema[key][1], _MISSING)


_MISSING = object()


def url_problem(url: str) -> str | None:
    """What is wrong with a pyserial URL of the socket:// or rfc2217:// kind (a host and a
    port of 1 to 65535), or None. pyserial's own message for a bad port is about its logging
    options; other ports and URLs are pyserial's to judge."""
    scheme, sep, rest = url.partition("://")
    if not sep or scheme not in ("socket", "rfc2217"):
        return None
    hostport = rest.split("?", 1)[0].split("/", 1)[0]
    host, colon, port = hostport.rpartition(":")
    if not colon or not host:
        return f"{url!r} needs a host and a port: {scheme}://HOST:PORT"
    if not port.isdigit() or not 1 <= int(port) <= 65535:
        return f"{url!r}: the port must be a number from 1 to 65535, got {port!r}"
    return None


def toml_text(raw: bytes, path: str | Path) -> str:
    """A TOML file's bytes as text. TOML is UTF-8 (toml.io, v1.0.0); a byte-order mark (what
    some Windows editors write first) is dropped, and anything else is a ConfigError that
    names the file, the first bad byte and, for UTF-16, what to do."""
    if raw.startswith(b"\xef\xbb\xbf"):
        raw = raw[3:]
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as e:
        utf16 = raw[:2] in (b"\xff\xfe", b"\xfe\xff")
        hint = "it is UTF-16: save it as UTF-8" if utf16 else "save it as UTF-8"
        raise ConfigError(
            f"{path} is not UTF-8 text, as a TOML file must be: byte {e.start} "
            f"(0x{raw[e.start]:02x}) is not UTF-8 ({hint})"
        ) from None


def load(path: str | Path) -> dict[str, Any]:
    """The checked tables of a robot config; ConfigError naming the file, the table, the key,
    what was found and what is expected, for anything else. Opens nothing."""
    try:
        data = tomllib.loads(toml_text(Path(path).read_bytes(), path))
    except FileNotFoundError:
        raise ConfigError(f"robot config {path} does not exist") from None
    except OSError as e:
        raise ConfigError(f"cannot read robot config {path}: {e.strerror or e}") from None
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{path} is not valid TOML: {e}") from e
    c = _Checker(path)
    unknown = sorted(set(data) - {"robot", "tracker", "trial", "operator"})
    if unknown:
        raise ConfigError(
            f"{path}: unknown table(s) or key(s) {', '.join(unknown)} at the top level; "
            "allowed: [robot], [tracker], [trial], [operator]"
        )
    if "robot" not in data:
        raise ConfigError(f'{path}: the [robot] table is missing (kind = "strut" or "qik")')
    robot = c.table("robot", data["robot"])
    kind = c.kind("robot", robot, ROBOT_SCHEMA)
    c.keys("robot", robot, ROBOT_SCHEMA[kind], kind)
    c.require("robot", robot, "port", ROBOT_SCHEMA[kind])
    problem = url_problem(robot["port"])
    if problem is not None:
        raise ConfigError(f"{path}: [robot] port: {problem}")
    if kind == "qik" and "motors" in robot:
        motors = robot["motors"]
        if len(motors) != 3 or not all(isinstance(m, dict) for m in motors):
            c.fail("robot", "motors", ROBOT_SCHEMA["qik"]["motors"][1], motors)
        for i, m in enumerate(motors):
            c.keys(f"robot.motors[{i}]", m, MOTOR_SCHEMA)
            for key in ("device", "channel"):
                c.require(f"robot.motors[{i}]", m, key, MOTOR_SCHEMA)
            if not 0 <= m["device"] <= 127:
                c.fail(f"robot.motors[{i}]", "device", MOTOR_SCHEMA["device"][1], m["device"])
            if m["channel"] not in (0, 1):
                c.fail(f"robot.motors[{i}]", "channel", MOTOR_SCHEMA["channel"][1], m["channel"])
            if m.get("sign", 1) not in (1, -1):
                c.fail(f"robot.motors[{i}]", "sign", MOTOR_SCHEMA["sign"][1], m["sign"])
    tracker = c.table("tracker", data.get("tracker", {"kind": "manual"}))
    tkind = c.kind("tracker", tracker, TRACKER_SCHEMA)
    c.keys("tracker", tracker, TRACKER_SCHEMA[tkind], tkind)
    if tkind == "imu" and kind != "strut":
        raise ConfigError(
            f'{path}: [tracker] kind: "imu" is the strut board\'s own odometry; [robot] kind '
            f"is {kind!r}"
        )
    required = {
        "mocap": ("system", "hostname", "rigid_body"),
        "world": ("url",),
        "camera": ("device", "calibration"),
    }
    for key in required.get(tkind, ()):
        c.require("tracker", tracker, key, TRACKER_SCHEMA[tkind])
    if tkind == "camera" and "floor" in tracker:
        expected = TRACKER_SCHEMA["camera"]["floor"][1]
        for mid, place in tracker["floor"].items():
            ok = (
                mid.isdigit()
                and isinstance(place, list)
                and len(place) == 2
                and all(isinstance(v, int | float) and not isinstance(v, bool) for v in place)
            )
            if not ok:
                c.fail("tracker", f"floor.{mid}", expected, place)
    trial = c.table("trial", data.get("trial", {}))
    c.keys("trial", trial, TRIAL_SCHEMA)
    if trial.get("yaw_rule", "strikes") not in ("strikes", "plain"):
        c.fail("trial", "yaw_rule", TRIAL_SCHEMA["yaw_rule"][1], trial["yaw_rule"])
    operator = c.table("operator", data.get("operator", {"kind": "console"}))
    okind = c.kind("operator", operator, OPERATOR_SCHEMA)
    c.keys("operator", operator, OPERATOR_SCHEMA[okind], okind)
    if okind == "world":
        c.require("operator", operator, "url", OPERATOR_SCHEMA["world"])
    return {"robot": robot, "tracker": tracker, "trial": trial, "operator": operator}
