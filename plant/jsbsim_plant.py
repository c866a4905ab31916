#!/usr/bin/env python3
"""JSBSim 6-DoF fixed-wing plant that talks MAVLink like a PX4 (offboard, Hold, what a
ground station asks for).

One aircraft per process.  The airframe is JSBSim's Cessna 172 ("c172x") from
the installed ``jsbsim`` wheel, with its stock autopilot patched so that the
wing leveler holds a commanded roll angle.  A controller streams
SET_ATTITUDE_TARGET (only the roll of the quaternion is used) and switches to
OFFBOARD with a mode command, as on a PX4; the plant answers with HEARTBEAT,
ATTITUDE, LOCAL_POSITION_NED and GLOBAL_POSITION_INT, and what a ground station
or MAVSDK asks of a PX4 at start (see "MAVLink").

Requirements: Python >= 3.8, ``python3 -m pip install jsbsim pymavlink``
(tested with jsbsim 1.3.3, pymavlink 2.4.50).

Usage
-----
::

    python3 plant/jsbsim_plant.py --bind 127.0.0.1:14560 --peer 127.0.0.1:14550 \\
        [--sysid 1] [--north-m 0 --east-m 0 --alt-m 100 --heading-deg 0] \\
        [--speed-mps 40] [--throttle T] [--speedup K | --lockstep --step-ms 1000] \\
        [--setpoint-timeout-s 1.0] [--duration-s S] [--log run.csv] [--work-dir DIR]

Flags
-----
``--bind HOST:PORT``        UDP address the plant receives on (required).
``--peer HOST:PORT``        UDP address telemetry is sent to.  Optional; once a
                            datagram arrives, telemetry also goes to the
                            address of its sender (the latest sender).
``--sysid N``               MAVLink system id (default 1); component id is 1.
``--origin-lat/--origin-lon`` Origin of the shared local NED frame, degrees
                            (default 47.397742, 8.545594).  The origin is at
                            ground level, and ground level is 0 m MSL (the
                            JSBSim terrain elevation is set to 0).
``--north-m/--east-m``      Initial position relative to the origin, m (0, 0).
``--alt-m``                 Initial altitude above the origin, m (default 100).
                            Altitude hold is engaged at this altitude.
``--heading-deg``           Initial true heading, deg (default 0 = north).
``--speed-mps``             Initial true airspeed, m/s (default 40).  The
                            c172x flies level from about 37 to 58 m/s; it
                            stalls near 25 m/s.
``--throttle T``            Fixed throttle 0..1.  Default: the throttle that
                            JSBSim's trim routine finds for straight and level
                            flight at the initial speed and altitude, so the
                            speed stays near ``--speed-mps``.
``--speedup K``             Free running, K times faster than real time
                            (default 1 = real time).  If JSBSim cannot keep
                            up, the plant runs as fast as it can.
``--lockstep``              The plant only advances when a SET_ATTITUDE_TARGET
                            arrives (see "Lockstep convention").
``--step-ms MS``            Lockstep step, ms of simulated time (default 1000);
                            a multiple of the simulation period.
``--sim-rate-hz HZ``        JSBSim integration rate (default 100; a multiple
                            of 50 so that the 50/10/1 Hz streams are exact).
``--setpoint-timeout-s S``  Failsafe timeout (default 1.0): wall-clock seconds
                            in real-time mode (``--speedup 1``), simulated
                            seconds with ``--speedup K != 1`` or ``--lockstep``.
``--duration-s S``          Exit (status 0) after S seconds of simulated time.
``--log FILE``              CSV at 10 Hz of simulated time: t_s, north_m,
                            east_m, down_m, roll_deg, pitch_deg, yaw_deg,
                            airspeed_mps (true), roll_setpoint_deg.
``--work-dir DIR``          Where the patched aircraft is generated (default:
                            a temporary directory removed at exit).
``--roll-kp/--roll-ki/--roll-kd`` Roll-hold gains (default 35 / 0 / 12, see
                            below).
``--quiet``                 Only print errors.

The aircraft patch
------------------
At start the plant copies ``aircraft/c172x/`` out of the installed wheel
(``jsbsim.get_default_root_dir()``) into ``<work-dir>/aircraft/c172x/`` and
edits ``c172ap.xml`` there (the repository never receives JSBSim files):

* a new property ``ap/roll-setpoint-rad`` (default 0) is declared;
* a summer ``fcs/roll-ap-error`` = ``attitude/phi-rad - ap/roll-setpoint-rad``
  is inserted in the "Roll wing leveler" channel and becomes the input of the
  stock PID ``fcs/roll-ap-error-pid`` (whose output, negated, is the aileron
  command; the flight control system clips it to +-1);
* the PID's derivative term is taken from the measured roll rate
  (``<pvdot> velocities/phidot-rad_sec``) instead of differentiating the
  error, so a setpoint step gives no derivative kick;
* the gains ``ap/roll-pid-kp/ki/kd`` (stock 50 / 5 / 17) are set to the
  roll-hold gains, by default kp = 35, ki = 0, kd = 12 (aileron command per
  rad of error, per rad/s of roll rate; ki per rad*s).  Measured at 40 m/s:
  0 -> 15 deg step rises (10-90 %) in 0.37 s with 4 % overshoot; an
  integral term only added overshoot and slow creep, so ki = 0 (steady error
  about 0.2 deg);
* the altitude hold gets a bank-angle feed-forward: a component
  ``fcs/bank-elevator-ff`` = 0.8 * (q0/qbar) * (1/cos(phi) - 1), q0 = 20.26 psf
  (the dynamic pressure at 40 m/s) (nose up, only while
  ``ap/altitude_hold`` is on) is added to the stock PID output before it
  becomes ``ap/elevator_cmd``; without it the stock loop sags 12-20 m in a
  20-30 deg turn, with it the sag stays under about 8 m.

If the stock file does not have the expected elements (the roll channel, the
PID with input ``attitude/phi-rad``, the gain properties) the plant stops with
an error naming what is missing.  The copied ``c172x.xml`` loses its
``<output>`` directives (the stock file would write ``JSBout172B.csv`` into
the current directory and send to localhost ports 1138/1140), and JSBSim
output is disabled.  JSBSim is then loaded with the patched
aircraft directory plus the wheel's own ``engine/`` and ``systems/``
directories (``FGFDMExec.load_model_with_paths``).

Flight setup: engine running, mixture automatic, throttle fixed, altitude hold
(stock c172x PI climb-rate loop on the elevator) at the initial altitude,
heading hold off, roll-setpoint hold on.  The rudder is not used (turns are
not coordinated; the c172x's yaw stability keeps sideslip small).

MAVLink
-------
MAVLink 2, dialect ``common``, over UDP, system ``--sysid``, component 1
(MAV_COMP_ID_AUTOPILOT1).  ``time_boot_ms`` is the simulated time in ms, and
all rates below are in simulated time.  Telemetry goes to ``--peer`` and to every
address heard from in the last 10 s (at most 8), so a ground station and a
controller can be on one plant at once, as on a PX4's MAVLink port.

Modes, the PX4 way (custom_mode = main mode << 16 | sub mode << 24):

* ALTCTL (``2 << 16`` = 131072) at start, after the failsafe, and on request:
  wings level at the held altitude (PX4's fixed-wing Altitude mode, sticks
  centred).  Setpoints are received but not flown.
* OFFBOARD (``6 << 16`` = 393216) only on a mode command (COMMAND_LONG or
  COMMAND_INT MAV_CMD_DO_SET_MODE, or SET_MODE) while the setpoint stream is
  there (the last SET_ATTITUDE_TARGET younger than COM_OF_LOSS_T, as PX4's
  offboard check); else TEMPORARILY_REJECTED and a STATUSTEXT.  The roll of
  the latest setpoint is flown.
* Hold, PX4's AUTO.LOITER (``4 << 16 | 3 << 24`` = 50593792), on request:
  the aircraft circles clockwise through where it was, radius NAV_LOITER_RAD
  (at least what a 30 deg bank flies at the current speed).  MAVSDK's
  ``offboard.stop()`` and ``action.hold()`` ask for it.
* Other modes: DENIED.  The mode command needs MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
  in param1 (base mode); param2 is the main, param3 the sub mode.  Every
  mode change sends a HEARTBEAT at once.

Sent (default rates; SET_MESSAGE_INTERVAL changes them, -1 = off, 0 = default):

* HEARTBEAT 1 Hz: MAV_TYPE_FIXED_WING, MAV_AUTOPILOT_PX4, base_mode as PX4
  sets it (CUSTOM_MODE_ENABLED | SAFETY_ARMED and the mode's flags),
  MAV_STATE_ACTIVE, custom_mode the mode above.
* ATTITUDE 50 Hz: roll, pitch, yaw (rad, yaw in -pi..pi, true heading),
  rollspeed/pitchspeed/yawspeed = body rates p, q, r (rad/s).
  ATTITUDE_QUATERNION 10 Hz, the same as a quaternion.
* LOCAL_POSITION_NED 50 Hz: x north, y east, z down (m) relative to the
  origin; vx, vy, vz NED ground velocity (m/s).  x and y come from
  latitude/longitude with the ellipsoid's meridian and prime-vertical radii at
  the origin latitude (the same mapping places the initial position); z is
  minus the altitude above the origin (0 m MSL).
* GLOBAL_POSITION_INT 10 Hz: lat/lon (1e-7 deg, geodetic), alt (mm MSL,
  origin at 0 m MSL), relative_alt (mm above the origin; equal to alt),
  vx/vy/vz (cm/s NED), hdg (cdeg 0..35999, yaw).
* GPS_RAW_INT 5 Hz: a 3D fix at the true position (DOP and satellites unknown).
* VFR_HUD 4 Hz: calibrated airspeed, ground speed, heading, throttle, MSL
  altitude, climb rate.
* SYS_STATUS 1 Hz: gyro, accelerometer, magnetometer, pressures, GPS, AHRS,
  the control loops, motor outputs, battery and the pre-arm check present,
  enabled and healthy (so MAVSDK's health_all_ok holds); load = the share of
  wall time JSBSim took; the c172x's fuel left as the battery's remaining
  charge (voltage and current unknown); errors_comm = malformed datagrams.
* EXTENDED_SYS_STATE 1 Hz: in air; vtol_state UNDEFINED (a fixed wing that is
  no VTOL, as PX4 reports it).
* HOME_POSITION on request: the ground (0 m MSL) below the start.
* AUTOPILOT_VERSION on request: capabilities MAVLINK2, SET_ATTITUDE_TARGET,
  COMMAND_INT, PARAM_ENCODE_BYTEWISE, MISSION_INT; uid "FLK" + sysid.

Received (messages for another target_system or, where they have one, another
target_component than 0 or 1, and malformed datagrams are ignored; nothing
received can stop the plant):

* SET_ATTITUDE_TARGET with target_system 0 or ``--sysid``: roll setpoint =
  roll of the quaternion q = (w, x, y, z),
  atan2(2(wx + yz), 1 - 2(x^2 + y^2)), clamped to +-35 deg, flown in OFFBOARD.
  Positive roll is right wing down, i.e. a right turn (heading increasing).
  Pitch, yaw, rates and thrust are ignored.  If ATTITUDE_IGNORE (type_mask
  bit 7) is set, or q is not finite / has zero norm, the roll setpoint is left
  unchanged but the message still keeps the stream alive (and is a lockstep
  step).
* COMMAND_LONG / COMMAND_INT, answered with COMMAND_ACK to the sender:
  DO_SET_MODE (above); COMPONENT_ARM_DISARM: arm ACCEPTED (always armed),
  disarm DENIED; SET_MESSAGE_INTERVAL: ACCEPTED and a MESSAGE_INTERVAL with
  the interval in force (DENIED for a message the plant does not stream);
  GET_MESSAGE_INTERVAL; REQUEST_MESSAGE: ACCEPTED and the message (DENIED
  for one it does not have); REQUEST_AUTOPILOT_CAPABILITIES: ACCEPTED and
  AUTOPILOT_VERSION; any other command: UNSUPPORTED.
* SET_MODE: as DO_SET_MODE, acknowledged as MAV_CMD_DO_SET_MODE (as PX4 does).
* PING with target 0/0: answered to its sender with the same time and seq.
* Parameters (PARAM_REQUEST_LIST, PARAM_REQUEST_READ, PARAM_SET; every change
  is echoed with PARAM_VALUE; an unknown name gets no answer, a value out of
  range or a read-only one a STATUSTEXT and the value in force):
  COM_OF_LOSS_T (s, the failsafe timeout, 0.1..60), NAV_LOITER_RAD (m,
  25..5000, default the radius of a 25 deg bank at the start speed),
  PLT_ROLL_KP / PLT_ROLL_KI / PLT_ROLL_KD (the roll-hold gains, 0..500),
  MAV_SYS_ID (INT32, read only; INT32 values are encoded bytewise, as PX4).
* MISSION_REQUEST_LIST: MISSION_COUNT 0; an upload (MISSION_COUNT) gets
  MISSION_ACK UNSUPPORTED.

Failsafe
--------
If no SET_ATTITUDE_TARGET arrives for ``--setpoint-timeout-s`` (COM_OF_LOSS_T)
in OFFBOARD, the plant switches to ALTCTL: roll setpoint 0 (wings level,
altitude still held).  Setpoints coming back do not restore OFFBOARD; the mode
command does (as on a PX4).

Pacing and lockstep convention
------------------------------
Default: real time.  ``--speedup K``: free running at K x real time; the
50/10/1 Hz streams keep their simulated-time rates (so K times as many
messages per wall second).

``--lockstep``: the simulation does not advance by itself.  At start the plant
sends HEARTBEAT, ATTITUDE, LOCAL_POSITION_NED and GLOBAL_POSITION_INT for
t = 0 (to the peer).  Then, for every SET_ATTITUDE_TARGET received, it applies
the roll setpoint, advances the simulation by exactly ``--step-ms`` ms of
simulated time as fast as JSBSim allows, and replies with whichever of the
other streams are due (HEARTBEAT at least once per simulated second, SYS_STATUS
...; at most one of each), then exactly one ATTITUDE, one LOCAL_POSITION_NED
and one GLOBAL_POSITION_INT, all stamped with the new time (previous
time_boot_ms + step-ms).  Nothing is sent in between.  The setpoints of a
lockstep controller are its stream: a mode command between two steps finds it
fresh (when the step is at most COM_OF_LOSS_T) and is answered at once.  A controller therefore sends one setpoint, waits for the
ATTITUDE/LOCAL_POSITION_NED with the new time_boot_ms, computes, and repeats.
While waiting for a setpoint the plant sends, once per wall second, a HEARTBEAT
and the current state again (same time_boot_ms, so it cannot be taken for the
reply to a setpoint; a controller that started after the t = 0 state went out
still learns where the aircraft is).
The failsafe timer counts simulated time; a setpoint is held for the whole
step, so the failsafe only engages inside a step longer than the timeout.

Exit: SIGINT/SIGTERM or ``--duration-s`` end the run cleanly (status 0).
Bad arguments, missing packages (with an install hint), a patch failure or an
unusable address print one error line and exit non-zero.
"""

import argparse
import math
import os
import select
import shutil
import signal
import socket
import struct
import sys
import tempfile
import time
import xml.etree.ElementTree as ET

FT = 0.3048  # m per ft
G = 9.80665  # m/s^2
# PX4 custom modes (px4_custom_mode.h): main mode in bits 16..23, sub mode in bits 24..31.
PX4_MAIN_ALTCTL, PX4_MAIN_AUTO, PX4_MAIN_OFFBOARD = 2, 4, 6
PX4_SUB_AUTO_LOITER = 3
PX4_MODE_OFFBOARD = PX4_MAIN_OFFBOARD << 16  # 393216
PX4_MODE_ALTCTL = PX4_MAIN_ALTCTL << 16  # 131072
PX4_MODE_LOITER = (PX4_MAIN_AUTO << 16) | (PX4_SUB_AUTO_LOITER << 24)  # 50593792, "Hold"
ROLL_LIMIT_RAD = math.radians(35.0)
# The loiter ("Hold") circle: at least the radius a 30 deg bank flies at the current speed,
# so the circle is flown inside the roll limit with margin for the radial correction.
LOITER_MAX_BANK_RAD = math.radians(30.0)
LOITER_DEFAULT_BANK_RAD = math.radians(25.0)  # sets NAV_LOITER_RAD's default from the start speed
# The radial correction of the loiter: a second-order loop on the distance to the circle
# with about 0.15 rad/s natural frequency (a 40 s period, far slower than the roll loop)
# and damping 0.7: lateral acceleration per m of error and per m/s of radial speed.
LOITER_KP = 0.01
LOITER_KD = 0.2
# What this plant reports as its firmware: version 0.2.0, FIRMWARE_VERSION_TYPE_DEV (0).
PLANT_VERSION = (0 << 24) | (2 << 16) | (0 << 8) | 0
DEFAULT_ROLL_GAINS = (35.0, 0.0, 12.0)
ROLL_SETPOINT_PROP = "ap/roll-setpoint-rad"
BANK_FF = 0.8  # elevator command (norm) per unit of (1/cos(phi) - 1) at q0, nose up
BANK_FF_QBAR_PSF = 20.26  # q0: dynamic pressure at 40 m/s, 100 m MSL (psf)

# WGS-84 ellipsoid
WGS84_A = 6378137.0
WGS84_E2 = 6.69437999014e-3


class PlantError(Exception):
    """An expected error: printed as one line, exit status 1."""


def log(msg):
    print("jsbsim_plant: " + msg, file=sys.stderr, flush=True)


# --------------------------------------------------------------------------
# imports with install hints


def import_jsbsim():
    try:
        import jsbsim  # noqa: F401
    except ImportError as exc:
        raise PlantError(
            "cannot import jsbsim (%s); install it with: python3 -m pip install jsbsim" % exc)
    return jsbsim


def import_mavlink():
    try:
        from pymavlink.dialects.v20 import common  # noqa: F401
    except ImportError as exc:
        raise PlantError(
            "cannot import pymavlink (%s); install it with: python3 -m pip install pymavlink" % exc)
    return common


# --------------------------------------------------------------------------
# local frame


class LocalFrame:
    """Flat-earth mapping between lat/lon and north/east around an origin."""

    def __init__(self, lat0_deg, lon0_deg):
        self.lat0 = lat0_deg
        self.lon0 = lon0_deg
        s = math.sin(math.radians(lat0_deg))
        w = 1.0 - WGS84_E2 * s * s
        self.r_north = WGS84_A * (1.0 - WGS84_E2) / (w ** 1.5)  # meridian radius
        self.r_east = WGS84_A / math.sqrt(w) * math.cos(math.radians(lat0_deg))

    def to_latlon(self, north_m, east_m):
        return (self.lat0 + math.degrees(north_m / self.r_north),
                self.lon0 + math.degrees(east_m / self.r_east))

    def to_ne(self, lat_deg, lon_deg):
        dlon = (lon_deg - self.lon0 + 180.0) % 360.0 - 180.0
        return (math.radians(lat_deg - self.lat0) * self.r_north,
                math.radians(dlon) * self.r_east)


# --------------------------------------------------------------------------
# aircraft generation


def find_channel(root, name, where):
    """The autopilot's <channel> called `name`, or a PlantError saying it is missing."""
    for ch in root.findall("channel"):
        if ch.get("name") == name:
            return ch
    raise PlantError("%s: no <channel name=\"%s\">" % (where, name))


def patch_pitch_channel(root, where, bank_ff):
    """Add a bank-angle feed-forward to the altitude hold's elevator command."""
    channel = find_channel(root, "Pitch altitude hold", where)
    children = list(channel)
    names = [c.get("name") for c in children]
    if "fcs/altitude-hold-pid" not in names or "fcs/elevator" not in names:
        raise PlantError("%s: altitude hold lacks fcs/altitude-hold-pid or fcs/elevator" % where)
    elev = children[names.index("fcs/elevator")]
    inp = elev.find("input")
    out = elev.find("output")
    if (elev.tag != "pure_gain" or inp is None or (inp.text or "").strip() != "fcs/altitude-hold-pid"
            or out is None or (out.text or "").strip() != "ap/elevator_cmd"):
        raise PlantError("%s: fcs/elevator is not pure_gain(fcs/altitude-hold-pid) -> "
                         "ap/elevator_cmd" % where)
    # ff = bank_ff * q0/qbar * (1/cos(phi) - 1) * altitude_hold, phi limited to
    # +-60 deg: the extra lift coefficient a banked turn needs scales with
    # (n - 1)/qbar, and q0 (dynamic pressure at 40 m/s, 100 m) makes bank_ff
    # the gain at the default speed.
    # The PID output is negated into ap/elevator_cmd, so positive ff = nose up.
    xml = (
        '<fcs_function name="fcs/bank-elevator-ff"><function><product>'
        '<value>%r</value><p>ap/altitude_hold</p>'
        '<quotient><value>%r</value><max><p>aero/qbar-psf</p><value>5.0</value></max></quotient>'
        '<difference><quotient><value>1.0</value>'
        '<cos><min><max><p>attitude/phi-rad</p><value>-1.047</value></max>'
        '<value>1.047</value></min></cos></quotient><value>1.0</value></difference>'
        '</product></function></fcs_function>' % (float(bank_ff), BANK_FF_QBAR_PSF))
    ff = ET.fromstring(xml)
    ff.tail = "\n\n  "
    summer = ET.fromstring(
        '<summer name="fcs/altitude-hold-cmd"><input> fcs/altitude-hold-pid </input>'
        '<input> fcs/bank-elevator-ff </input><clipto><min>-1.0</min><max>1.0</max></clipto>'
        '</summer>')
    summer.tail = "\n\n  "
    idx = names.index("fcs/elevator")
    channel.insert(idx, summer)
    channel.insert(idx, ff)
    inp.text = " fcs/altitude-hold-cmd "


def read_stock(src_path, root_tag):
    """The parsed stock JSBSim file, or a PlantError if it is unreadable or not a <root_tag>."""
    try:
        tree = ET.parse(src_path)
    except (OSError, ET.ParseError) as exc:
        raise PlantError("cannot read stock file %s: %s" % (src_path, exc))
    if tree.getroot().tag != root_tag:
        raise PlantError("stock file %s: root element is <%s>, expected <%s>"
                         % (src_path, tree.getroot().tag, root_tag))
    return tree


def patch_autopilot(src_path, dst_path, kp, ki, kd, bank_ff=BANK_FF):
    """Write a copy of c172ap.xml whose wing leveler holds ap/roll-setpoint-rad."""
    where = "stock file %s" % src_path
    tree = read_stock(src_path, "autopilot")
    root = tree.getroot()

    def prop_elements():
        return {(e.text or "").strip(): e for e in root.findall("property")}

    props = prop_elements()
    for name in ("ap/attitude_hold", "ap/roll-pid-kp", "ap/roll-pid-ki", "ap/roll-pid-kd"):
        if name not in props:
            raise PlantError("%s: no <property> %s; cannot patch the roll hold" % (where, name))
    if ROLL_SETPOINT_PROP in props:
        raise PlantError("%s already declares %s; unexpected stock file" % (where, ROLL_SETPOINT_PROP))

    channel = find_channel(root, "Roll wing leveler", where)
    children = list(channel)
    pid = None
    for idx, el in enumerate(children):
        if el.tag == "pid" and el.get("name") == "fcs/roll-ap-error-pid":
            pid, pid_index = el, idx
    if pid is None:
        raise PlantError("%s: no <pid name=\"fcs/roll-ap-error-pid\"> in the wing leveler" % where)
    inp = pid.find("input")
    if inp is None or (inp.text or "").strip() != "attitude/phi-rad":
        raise PlantError("%s: fcs/roll-ap-error-pid input is not attitude/phi-rad" % where)
    for tag, prop in (("kp", "ap/roll-pid-kp"), ("ki", "ap/roll-pid-ki"), ("kd", "ap/roll-pid-kd")):
        el = pid.find(tag)
        if el is None or (el.text or "").strip() != prop:
            raise PlantError("%s: fcs/roll-ap-error-pid <%s> is not %s" % (where, tag, prop))
    if pid.find("pvdot") is not None:
        raise PlantError("%s: fcs/roll-ap-error-pid already has <pvdot>" % where)
    selector_ok = any(
        sw.get("name") == "fcs/roll-ap-autoswitch" for sw in channel.findall("switch"))
    if not selector_ok:
        raise PlantError("%s: no fcs/roll-ap-autoswitch in the wing leveler" % where)

    # 1. declare the setpoint property (after the last interface property)
    all_children = list(root)
    last_prop = max(i for i, e in enumerate(all_children) if e.tag == "property")
    new_prop = ET.Element("property", {"value": "0.0"})
    new_prop.text = " %s " % ROLL_SETPOINT_PROP
    new_prop.tail = "\n  "
    root.insert(last_prop + 1, new_prop)

    # 2. gains
    props = prop_elements()
    for name, value in (("ap/roll-pid-kp", kp), ("ap/roll-pid-ki", ki), ("ap/roll-pid-kd", kd)):
        props[name].set("value", repr(float(value)))

    # 3. error = phi - setpoint, fed to the PID; derivative from roll rate
    summer = ET.Element("summer", {"name": "fcs/roll-ap-error"})
    summer.text = "\n    "
    a = ET.SubElement(summer, "input")
    a.text = " attitude/phi-rad "
    a.tail = "\n    "
    b = ET.SubElement(summer, "input")
    b.text = " -%s " % ROLL_SETPOINT_PROP
    b.tail = "\n  "
    summer.tail = "\n\n  "
    channel.insert(pid_index, summer)
    inp.text = " fcs/roll-ap-error "
    pvdot = ET.Element("pvdot")
    pvdot.text = " velocities/phidot-rad_sec "
    pvdot.tail = "\n    "
    pid.insert(list(pid).index(inp) + 1, pvdot)

    patch_pitch_channel(root, where, bank_ff)

    root.insert(0, ET.Comment(
        " Generated by plant/jsbsim_plant.py from the jsbsim wheel's c172ap.xml: the wing "
        "leveler holds %s (error = phi - setpoint, D on roll rate), gains kp=%g ki=%g kd=%g. "
        % (ROLL_SETPOINT_PROP, kp, ki, kd)))
    try:
        tree.write(dst_path, encoding="utf-8", xml_declaration=True)
    except OSError as exc:
        raise PlantError("cannot write %s: %s" % (dst_path, exc))


def strip_outputs(src_path, dst_path):
    """Copy c172x.xml without its <output> directives.

    The stock file writes JSBout172B.csv into the current directory and sends
    to localhost sockets 1138/1140; the plant must do neither."""
    tree = read_stock(src_path, "fdm_config")
    root = tree.getroot()
    for el in root.findall("output"):
        root.remove(el)
    try:
        tree.write(dst_path, encoding="utf-8", xml_declaration=True)
    except OSError as exc:
        raise PlantError("cannot write %s: %s" % (dst_path, exc))
    return fuel_capacity_lbs(root, src_path)


def fuel_capacity_lbs(root, where):
    """The summed <capacity> of the aircraft's fuel tanks, lbs (SYS_STATUS reports the fuel
    left as the battery's remaining charge)."""
    per_unit = {"LBS": 1.0, "KG": 2.2046226}
    total = 0.0
    for tank in root.iter("tank"):
        cap = tank.find("capacity")
        if cap is None:
            continue
        unit = cap.get("unit", "LBS").upper()
        try:
            value = float((cap.text or "").strip())
        except ValueError:
            raise PlantError("stock file %s: tank capacity %r is not a number" % (where, cap.text))
        if unit not in per_unit:
            raise PlantError("stock file %s: tank capacity in unknown unit %s" % (where, unit))
        total += value * per_unit[unit]
    if total <= 0.0:
        raise PlantError("stock file %s: no fuel tank with a capacity" % where)
    return total


def prepare_aircraft(jsbsim, work_dir, gains):
    """Copy c172x out of the wheel into work_dir/aircraft and patch it.

    Returns (aircraft_path, engine_path, systems_path, fuel_capacity_lbs)."""
    root = jsbsim.get_default_root_dir()
    src = os.path.join(root, "aircraft", "c172x")
    for path in (src, os.path.join(src, "c172x.xml"), os.path.join(src, "c172ap.xml"),
                 os.path.join(root, "engine"), os.path.join(root, "systems")):
        if not os.path.exists(path):
            raise PlantError("the installed jsbsim has no %s" % path)
    aircraft_path = os.path.join(os.path.abspath(work_dir), "aircraft")
    dst = os.path.join(aircraft_path, "c172x")
    try:
        if os.path.exists(dst):
            shutil.rmtree(dst)
        shutil.copytree(src, dst)
    except OSError as exc:
        raise PlantError("cannot copy %s to %s: %s" % (src, dst, exc))
    patch_autopilot(os.path.join(src, "c172ap.xml"), os.path.join(dst, "c172ap.xml"), *gains)
    fuel = strip_outputs(os.path.join(src, "c172x.xml"), os.path.join(dst, "c172x.xml"))
    return aircraft_path, os.path.join(root, "engine"), os.path.join(root, "systems"), fuel


# --------------------------------------------------------------------------
# the aircraft


class Aircraft:
    def __init__(self, jsbsim, paths, frame, rate_hz, north_m, east_m, alt_m,
                 heading_deg, speed_mps, throttle, quiet=True):
        self.frame = frame
        self.rate_hz = rate_hz
        jsbsim.FGJSBBase().debug_lvl = 0
        fdm = jsbsim.FGFDMExec(None)
        fdm.set_debug_level(0)
        aircraft_path, engine_path, systems_path, self.fuel_capacity_lbs = paths
        self.start_lat, self.start_lon = frame.to_latlon(north_m, east_m)
        try:
            ok = fdm.load_model_with_paths("c172x", aircraft_path, engine_path, systems_path)
        except Exception as exc:  # jsbsim raises on XML errors
            raise PlantError("JSBSim could not load the patched c172x: %s" % exc)
        if not ok:
            raise PlantError("JSBSim could not load the patched c172x from %s" % aircraft_path)
        fdm.disable_output()  # no JSBSim data logging (see strip_outputs)
        fdm.set_dt(1.0 / rate_hz)
        lat, lon = frame.to_latlon(north_m, east_m)
        fdm["ic/terrain-elevation-ft"] = 0.0
        fdm["ic/lat-geod-deg"] = lat
        fdm["ic/long-gc-deg"] = lon
        fdm["ic/h-sl-ft"] = alt_m / FT
        fdm["ic/psi-true-deg"] = heading_deg
        fdm["ic/vt-fps"] = speed_mps / FT
        fdm["ic/gamma-deg"] = 0.0
        # Set before run_ic/trim: the altitude-error lag filter runs (and keeps
        # its state) even while the hold is off.
        fdm["ap/altitude_setpoint"] = alt_m / FT  # ft above ground (= MSL here)
        if not fdm.run_ic():
            raise PlantError("JSBSim rejected the initial conditions")
        fdm["propulsion/set-running"] = -1
        fdm["fcs/mixture-cmd-norm"] = 1.0
        fdm["fcs/throttle-cmd-norm"] = 0.6 if throttle is None else throttle
        fdm["ap/attitude_hold"] = 0
        fdm["ap/altitude_hold"] = 0
        fdm["ap/heading_hold"] = 0
        self.trimmed = False
        try:
            fdm.do_trim(1)  # full trim: wings level, steady, at the IC speed
            self.trimmed = True
        except Exception as exc:  # JSBSim raises TrimFailureException
            if throttle is None:
                raise PlantError(
                    "JSBSim cannot trim the c172x for level flight at %.1f m/s, %.0f m (%s); "
                    "use a speed of about 37..60 m/s, or give --throttle to start untrimmed"
                    % (speed_mps, alt_m, str(exc).strip()))
            if not quiet:
                log("trim failed (%s); starting untrimmed" % str(exc).strip())
        self.trim_throttle = fdm["fcs/throttle-cmd-norm"] if self.trimmed else None
        self.throttle = self.trim_throttle if throttle is None else throttle
        # the trim may have set aileron/rudder trims; keep only the elevator.
        fdm["fcs/aileron-cmd-norm"] = 0.0
        fdm["fcs/rudder-cmd-norm"] = 0.0
        fdm["fcs/throttle-cmd-norm"] = self.throttle
        fdm["ap/altitude_setpoint"] = alt_m / FT  # ft above ground (= MSL here)
        fdm["ap/altitude_hold"] = 1
        fdm["ap/heading_hold"] = 0
        fdm[ROLL_SETPOINT_PROP] = 0.0
        fdm["ap/attitude_hold"] = 1
        self.fdm = fdm
        self.steps = 0

    def set_roll_setpoint(self, rad):
        self.fdm[ROLL_SETPOINT_PROP] = max(-ROLL_LIMIT_RAD, min(ROLL_LIMIT_RAD, rad))

    def roll_gain(self, name):
        """The roll-hold PID gain `name` (kp, ki or kd) JSBSim flies with."""
        return self.fdm["ap/roll-pid-" + name]

    def set_roll_gain(self, name, value):
        self.fdm["ap/roll-pid-" + name] = value

    def fuel_fraction(self):
        return max(0.0, min(1.0, self.fdm["propulsion/total-fuel-lbs"] / self.fuel_capacity_lbs))

    def roll_setpoint(self):
        return self.fdm[ROLL_SETPOINT_PROP]

    def step(self):
        if not self.fdm.run():
            raise PlantError("JSBSim stopped at t=%.3f s" % self.sim_time())
        self.steps += 1

    def sim_time(self):
        return self.steps / self.rate_hz

    def time_boot_ms(self):
        return (self.steps * 1000) // self.rate_hz

    def state(self):
        f = self.fdm
        lat = f["position/lat-geod-deg"]
        lon = f["position/long-gc-deg"]
        north, east = self.frame.to_ne(lat, lon)
        h = f["position/h-sl-meters"]
        yaw = f["attitude/psi-rad"]
        if yaw > math.pi:
            yaw -= 2.0 * math.pi
        return {
            "lat": lat, "lon": lon, "north": north, "east": east, "down": -h, "alt": h,
            "roll": f["attitude/phi-rad"], "pitch": f["attitude/theta-rad"], "yaw": yaw,
            "p": f["velocities/p-rad_sec"], "q": f["velocities/q-rad_sec"],
            "r": f["velocities/r-rad_sec"],
            "vn": f["velocities/v-north-fps"] * FT, "ve": f["velocities/v-east-fps"] * FT,
            "vd": f["velocities/v-down-fps"] * FT, "airspeed": f["velocities/vt-fps"] * FT,
            "cas": f["velocities/vc-fps"] * FT, "throttle": f["fcs/throttle-cmd-norm"],
        }


# --------------------------------------------------------------------------
# MAVLink link


def roll_from_quaternion(q):
    """Roll (rad) of q = (w, x, y, z), or None if q is unusable."""
    try:
        w, x, y, z = (float(v) for v in q)
    except (TypeError, ValueError):
        return None
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if not math.isfinite(n) or n < 1e-6:
        return None
    w, x, y, z = w / n, x / n, y / n, z / n
    return math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))


def quaternion_from_euler(roll, pitch, yaw):
    """(w, x, y, z) of the ZYX Euler angles, rad."""
    cr, sr = math.cos(roll / 2.0), math.sin(roll / 2.0)
    cp, sp = math.cos(pitch / 2.0), math.sin(pitch / 2.0)
    cy, sy = math.cos(yaw / 2.0), math.sin(yaw / 2.0)
    return (cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy)


# A client (ground station, SDK, controller) gets telemetry while it was heard within this
# many wall seconds; at most this many at once.
CLIENT_TIMEOUT_S = 10.0
MAX_CLIENTS = 8


class Link:
    def __init__(self, mavlink, bind, peer, sysid):
        self.m = mavlink
        self.sysid = sysid
        self.enc = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=1)
        self.peer = peer
        # Every address heard from recently gets the telemetry too, so a ground station and
        # a controller can be on the plant at once (as on a PX4's MAVLink port).
        self.clients = {}  # (ip, port) -> wall time last heard
        self.bad_datagrams = 0
        try:
            self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            self.sock.bind(bind)
        except OSError as exc:
            raise PlantError("cannot bind UDP %s:%d: %s" % (bind[0], bind[1], exc))
        self.sock.setblocking(False)

    def targets(self):
        now = time.monotonic()
        for addr in [a for a, t in self.clients.items() if now - t > CLIENT_TIMEOUT_S]:
            del self.clients[addr]
        out = [] if self.peer is None else [self.peer]
        out.extend(a for a in self.clients if a not in out)
        return out

    def send(self, msg):
        buf = msg.pack(self.enc)
        self.enc.seq = (self.enc.seq + 1) % 256
        for addr in self.targets():
            try:
                self.sock.sendto(buf, addr)
            except OSError:
                pass  # peer not there (yet); UDP is best effort

    def wait(self, timeout):
        if timeout <= 0:
            return
        try:
            select.select([self.sock], [], [], timeout)
        except (OSError, ValueError):
            pass

    def receive(self):
        """Yield decoded messages of all pending datagrams."""
        while True:
            try:
                data, addr = self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                return  # e.g. ICMP errors reported on the socket
            if addr in self.clients or len(self.clients) < MAX_CLIENTS:
                self.clients[addr] = time.monotonic()
            parser = self.m.MAVLink(None)
            parser.robust_parsing = True
            try:
                msgs = parser.parse_buffer(data) or []
            except Exception:
                self.bad_datagrams += 1
                continue  # malformed datagram
            good = [m for m in msgs if m is not None and m.get_type() not in ("BAD_DATA", "UNKNOWN")]
            if len(good) < len(msgs) or not msgs:
                self.bad_datagrams += 1
            for msg in good:
                yield msg

    # --- telemetry
    def heartbeat(self, custom_mode):
        m = self.m
        # base_mode as PX4 sets it for the mode (commander's get_mavlink_mode_state).
        base = m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | m.MAV_MODE_FLAG_SAFETY_ARMED
        if custom_mode == PX4_MODE_ALTCTL:
            base |= m.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED | m.MAV_MODE_FLAG_STABILIZE_ENABLED
        else:
            base |= (m.MAV_MODE_FLAG_AUTO_ENABLED | m.MAV_MODE_FLAG_GUIDED_ENABLED
                     | m.MAV_MODE_FLAG_STABILIZE_ENABLED)
        self.send(self.enc.heartbeat_encode(
            m.MAV_TYPE_FIXED_WING, m.MAV_AUTOPILOT_PX4, base, custom_mode, m.MAV_STATE_ACTIVE))

    def attitude(self, t_ms, s):
        self.send(self.enc.attitude_encode(t_ms, s["roll"], s["pitch"], s["yaw"],
                                           s["p"], s["q"], s["r"]))

    def attitude_quaternion(self, t_ms, s):
        w, x, y, z = quaternion_from_euler(s["roll"], s["pitch"], s["yaw"])
        self.send(self.enc.attitude_quaternion_encode(t_ms, w, x, y, z, s["p"], s["q"], s["r"]))

    def local_position(self, t_ms, s):
        self.send(self.enc.local_position_ned_encode(
            t_ms, s["north"], s["east"], s["down"], s["vn"], s["ve"], s["vd"]))

    def global_position(self, t_ms, s):
        def cm(v):
            return max(-32767, min(32767, int(round(v * 100.0))))
        hdg = int(round(math.degrees(s["yaw"]) * 100.0)) % 36000
        alt_mm = int(round(s["alt"] * 1000.0))
        self.send(self.enc.global_position_int_encode(
            t_ms, int(round(s["lat"] * 1e7)), int(round(s["lon"] * 1e7)), alt_mm, alt_mm,
            cm(s["vn"]), cm(s["ve"]), cm(s["vd"]), hdg))

    def gps_raw(self, t_ms, s):
        # A perfect receiver with a 3D fix; what it cannot know (dilution of precision,
        # satellites) is sent as "unknown" (UINT16_MAX, 255).
        speed = math.hypot(s["vn"], s["ve"])
        cog = int(round(math.degrees(math.atan2(s["ve"], s["vn"])) * 100.0)) % 36000
        self.send(self.enc.gps_raw_int_encode(
            t_ms * 1000, self.m.GPS_FIX_TYPE_3D_FIX, int(round(s["lat"] * 1e7)),
            int(round(s["lon"] * 1e7)), int(round(s["alt"] * 1000.0)), 65535, 65535,
            min(65534, int(round(speed * 100.0))), cog, 255))

    def vfr_hud(self, s):
        hdg = int(round(math.degrees(s["yaw"]))) % 360
        self.send(self.enc.vfr_hud_encode(
            s["cas"], math.hypot(s["vn"], s["ve"]), hdg,
            int(round(100.0 * max(0.0, min(1.0, s["throttle"])))), s["alt"], -s["vd"]))

    def sys_status(self, load_permille, fuel_fraction):
        m = self.m
        # What a healthy PX4 fixed wing reports: its sensors, controllers and pre-arm check
        # present, enabled and healthy (no RC receiver: flown by MAVLink). The c172x has no
        # battery model; its fuel left stands for the remaining charge, the voltage and
        # current are "unknown".
        sensors = (m.MAV_SYS_STATUS_SENSOR_3D_GYRO | m.MAV_SYS_STATUS_SENSOR_3D_ACCEL
                   | m.MAV_SYS_STATUS_SENSOR_3D_MAG | m.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
                   | m.MAV_SYS_STATUS_SENSOR_DIFFERENTIAL_PRESSURE | m.MAV_SYS_STATUS_SENSOR_GPS
                   | m.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
                   | m.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
                   | m.MAV_SYS_STATUS_SENSOR_YAW_POSITION | m.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
                   | m.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL | m.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
                   | m.MAV_SYS_STATUS_AHRS | m.MAV_SYS_STATUS_SENSOR_BATTERY
                   | m.MAV_SYS_STATUS_PREARM_CHECK)
        self.send(self.enc.sys_status_encode(
            sensors, sensors, sensors, max(0, min(1000, int(load_permille))), 65535, -1,
            int(round(100.0 * fuel_fraction)), 0, min(65535, self.bad_datagrams), 0, 0, 0, 0))

    def extended_sys_state(self):
        # A fixed wing that is not a VTOL: PX4 reports MAV_VTOL_STATE_UNDEFINED; always in air.
        self.send(self.enc.extended_sys_state_encode(
            self.m.MAV_VTOL_STATE_UNDEFINED, self.m.MAV_LANDED_STATE_IN_AIR))

    def home_position(self, t_ms, lat, lon):
        # Home is the ground (0 m MSL, z = 0) below where the aircraft started.
        self.send(self.enc.home_position_encode(
            int(round(lat * 1e7)), int(round(lon * 1e7)), 0, 0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0],
            0.0, 0.0, 0.0, t_ms * 1000))

    def autopilot_version(self):
        m = self.m
        caps = (m.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | m.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
                | m.MAV_PROTOCOL_CAPABILITY_COMMAND_INT | m.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
                | m.MAV_PROTOCOL_CAPABILITY_MISSION_INT)  # missions: an empty list, INT messages
        # uid: "FLK" and the system id, so that each plant of a flock is told apart.
        uid = (0x464C4B << 40) | self.sysid
        self.send(self.enc.autopilot_version_encode(
            caps, PLANT_VERSION, 0, 0, 0, list(b"jsbsim\0\0"), [0] * 8, [0] * 8, 0, 0, uid))

    def command_ack(self, msg, result):
        self.send(self.enc.command_ack_encode(
            msg.command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()))

    def statustext(self, severity, text):
        self.send(self.enc.statustext_encode(severity, text.encode("ascii")[:50]))


# --------------------------------------------------------------------------
# the run loop


class Param:
    """One entry of the parameter list: a name, a MAV_PARAM_TYPE, how to read and set it."""

    def __init__(self, name, ptype, get, set_=None, lo=None, hi=None):
        self.name, self.ptype, self.get, self.set, self.lo, self.hi = name, ptype, get, set_, lo, hi


# Streams the plant can send, by message id: name and default rate (Hz of simulated time,
# 0 = only on request). ATTITUDE, LOCAL_POSITION_NED and GLOBAL_POSITION_INT are what the
# controller flies on; the others are what a ground station expects of a PX4.
STREAMS = {
    0: ("HEARTBEAT", 1.0), 1: ("SYS_STATUS", 1.0), 24: ("GPS_RAW_INT", 5.0),
    30: ("ATTITUDE", 50.0), 31: ("ATTITUDE_QUATERNION", 10.0), 32: ("LOCAL_POSITION_NED", 50.0),
    33: ("GLOBAL_POSITION_INT", 10.0), 74: ("VFR_HUD", 4.0), 242: ("HOME_POSITION", 0.0),
    245: ("EXTENDED_SYS_STATE", 1.0),
}
AUTOPILOT_VERSION_ID = 148
LOCKSTEP_STATE = (30, 32, 33)  # sent after every lockstep step, whatever their rate
MODE_NAMES = {PX4_MODE_ALTCTL: "ALTCTL", PX4_MODE_OFFBOARD: "OFFBOARD", PX4_MODE_LOITER: "HOLD (loiter)"}


class Runner:
    def __init__(self, args, aircraft, link, logfile):
        self.a = args
        self.ac = aircraft
        self.link = link
        self.m = link.m
        self.logfile = logfile
        self.rate = args.sim_rate_hz
        self.realtime = (not args.lockstep) and args.speedup == 1.0
        self.mode = PX4_MODE_ALTCTL
        self.sp_roll = 0.0  # the latest offboard roll setpoint, flown only in OFFBOARD
        self.last_sp_wall = None
        self.last_sp_step = None
        self.timeout_steps = int(round(args.setpoint_timeout_s * self.rate))
        self.stop = False
        self.duration_steps = (None if args.duration_s is None
                               else int(math.ceil(args.duration_s * self.rate - 1e-9)))
        # Per stream: interval in simulation steps (0 = off) and the step it is due next.
        self.interval = {mid: self.default_interval(mid) for mid in STREAMS}
        self.next_due = {mid: 0 for mid in STREAMS}
        self.loiter_center = None  # (north, east) of the Hold circle
        self.loiter_radius = None
        self.loiter_dir = 1.0  # +1 clockwise (PX4's default for a positive radius)
        v0 = args.speed_mps
        self.loiter_rad_param = round(v0 * v0 / (G * math.tan(LOITER_DEFAULT_BANK_RAD)), -1)
        self.busy_s = 0.0  # wall time spent in JSBSim since the last SYS_STATUS
        self.busy_since = time.monotonic()
        self.params = self.make_params()

    def default_interval(self, mid):
        hz = STREAMS[mid][1]
        return 0 if hz <= 0 else max(1, int(round(self.rate / hz)))

    # --- parameters
    def make_params(self):
        m = self.m
        real, i32 = m.MAV_PARAM_TYPE_REAL32, m.MAV_PARAM_TYPE_INT32

        def set_timeout(v):
            self.a.setpoint_timeout_s = v
            self.timeout_steps = int(round(v * self.rate))

        def gain(name):
            return Param("PLT_ROLL_" + name.upper(), real, lambda: self.ac.roll_gain(name),
                         lambda v: self.ac.set_roll_gain(name, v), 0.0, 500.0)

        return [
            Param("COM_OF_LOSS_T", real, lambda: self.a.setpoint_timeout_s, set_timeout, 0.1, 60.0),
            Param("NAV_LOITER_RAD", real, lambda: self.loiter_rad_param,
                  lambda v: setattr(self, "loiter_rad_param", v), 25.0, 5000.0),
            gain("kp"), gain("ki"), gain("kd"),
            Param("MAV_SYS_ID", i32, lambda: self.a.sysid),  # read only: the plant's address
        ]

    def param_wire_value(self, p):
        """PARAM_VALUE's float field: REAL32 as is, INT32 bytewise (as PX4 encodes it)."""
        v = p.get()
        if p.ptype == self.m.MAV_PARAM_TYPE_INT32:
            return struct.unpack("<f", struct.pack("<i", int(v)))[0]
        return float(v)

    def send_param(self, index):
        p = self.params[index]
        self.link.send(self.link.enc.param_value_encode(
            p.name.encode("ascii"), self.param_wire_value(p), p.ptype, len(self.params), index))

    def param_index(self, name):
        if isinstance(name, bytes):
            name = name.decode("ascii", "replace")
        name = name.split("\0", 1)[0]
        for i, p in enumerate(self.params):
            if p.name == name:
                return i
        return None

    def handle_param_set(self, msg):
        i = self.param_index(msg.param_id)
        if i is None:
            return  # unknown: PX4 does not answer either
        p = self.params[i]
        if p.set is None:
            self.link.statustext(self.m.MAV_SEVERITY_WARNING, "%s is read only" % p.name)
        else:
            if p.ptype == self.m.MAV_PARAM_TYPE_INT32:
                v = float(struct.unpack("<i", struct.pack("<f", msg.param_value))[0])
            else:
                v = float(msg.param_value)
            if math.isfinite(v) and p.lo <= v <= p.hi:
                p.set(v)
                if not self.a.quiet:
                    log("t=%.2f s: %s = %g" % (self.ac.sim_time(), p.name, v))
            else:
                self.link.statustext(self.m.MAV_SEVERITY_WARNING,
                                     "%s: %g outside %g..%g" % (p.name, v, p.lo, p.hi))
        self.send_param(i)  # the value now in force, changed or not

    # --- modes
    def stream_fresh(self):
        """PX4's offboard condition: a setpoint younger than COM_OF_LOSS_T."""
        if self.last_sp_step is None:
            return False
        if self.realtime:
            return time.monotonic() - self.last_sp_wall <= self.a.setpoint_timeout_s
        return self.ac.steps - self.last_sp_step <= self.timeout_steps

    def enter(self, mode, why):
        if mode == self.mode:
            return
        self.mode = mode
        if mode == PX4_MODE_OFFBOARD:
            self.ac.set_roll_setpoint(self.sp_roll)
        elif mode == PX4_MODE_LOITER:
            self.start_loiter()
        else:
            self.ac.set_roll_setpoint(0.0)  # ALTCTL with centred sticks: wings level
        if not self.a.quiet:
            log("t=%.2f s: %s, %s" % (self.ac.sim_time(), why, MODE_NAMES[mode]))
        self.link.heartbeat(self.mode)  # say the new mode at once

    def set_mode(self, base_mode, main, sub, why):
        """A mode request (DO_SET_MODE or SET_MODE); returns the MAV_RESULT."""
        m = self.m
        if not (base_mode & m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED):
            return m.MAV_RESULT_DENIED  # only PX4 custom modes are understood
        if main == PX4_MAIN_OFFBOARD:
            if not self.stream_fresh():
                # As PX4: no setpoint stream, no OFFBOARD.
                self.link.statustext(m.MAV_SEVERITY_CRITICAL,
                                     "Switching to Offboard is currently not available")
                return m.MAV_RESULT_TEMPORARILY_REJECTED
            self.enter(PX4_MODE_OFFBOARD, why)
        elif main == PX4_MAIN_ALTCTL and sub == 0:
            self.enter(PX4_MODE_ALTCTL, why)
        elif main == PX4_MAIN_AUTO and sub == PX4_SUB_AUTO_LOITER:
            self.enter(PX4_MODE_LOITER, why)
        else:
            return m.MAV_RESULT_DENIED  # a mode this plant does not fly
        return m.MAV_RESULT_ACCEPTED

    def start_loiter(self):
        """Circle clockwise through the current position: the centre one radius to the right."""
        s = self.ac.state()
        v = math.hypot(s["vn"], s["ve"])
        self.loiter_radius = max(self.loiter_rad_param, v * v / (G * math.tan(LOITER_MAX_BANK_RAD)))
        course = math.atan2(s["ve"], s["vn"])
        right = course + math.pi / 2.0
        self.loiter_center = (s["north"] + self.loiter_radius * math.cos(right),
                              s["east"] + self.loiter_radius * math.sin(right))

    def loiter_roll(self):
        """Bank for the circle: the centripetal acceleration v^2/R, plus a correction on the
        distance to the circle and the radial speed; positive (right) for clockwise."""
        s = self.ac.state()
        dn, de = s["north"] - self.loiter_center[0], s["east"] - self.loiter_center[1]
        d = max(1.0, math.hypot(dn, de))
        radial_speed = (dn * s["vn"] + de * s["ve"]) / d
        v2 = s["vn"] ** 2 + s["ve"] ** 2
        a = v2 / self.loiter_radius + LOITER_KP * (d - self.loiter_radius) + LOITER_KD * radial_speed
        return self.loiter_dir * math.atan2(a, G)

    # --- what comes in
    def handle(self, msg):
        """Process one message; returns True for a SET_ATTITUDE_TARGET."""
        m = self.m
        t = msg.get_type()
        if t == "SET_ATTITUDE_TARGET":
            if msg.target_system not in (0, self.a.sysid):
                return False
            if not (msg.type_mask & m.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE):
                roll = roll_from_quaternion(msg.q)
                if roll is not None:
                    self.sp_roll = roll
                    if self.mode == PX4_MODE_OFFBOARD:
                        self.ac.set_roll_setpoint(roll)
            self.last_sp_wall = time.monotonic()
            self.last_sp_step = self.ac.steps
            return True
        if t == "HEARTBEAT":
            return False
        target = getattr(msg, "target_system", None)
        if target is not None and target not in (0, self.a.sysid):
            return False
        comp = getattr(msg, "target_component", 0)
        if t == "PING":
            if msg.target_system == 0 and msg.target_component == 0:  # a request, not a reply
                self.link.send(self.link.enc.ping_encode(
                    msg.time_usec, msg.seq, msg.get_srcSystem(), msg.get_srcComponent()))
            return False
        if comp not in (0, 1):
            return False  # for another component of this system (which has none)
        if t in ("COMMAND_LONG", "COMMAND_INT"):
            self.command(msg)
        elif t == "SET_MODE":
            main, sub = (msg.custom_mode >> 16) & 0xFF, (msg.custom_mode >> 24) & 0xFF
            result = self.set_mode(msg.base_mode, main, sub, "SET_MODE")
            # PX4 turns SET_MODE into a DO_SET_MODE command and acknowledges that.
            self.link.send(self.link.enc.command_ack_encode(
                m.MAV_CMD_DO_SET_MODE, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()))
        elif t == "PARAM_REQUEST_LIST":
            for i in range(len(self.params)):
                self.send_param(i)
        elif t == "PARAM_REQUEST_READ":
            i = self.param_index(msg.param_id) if msg.param_index < 0 else msg.param_index
            if i is not None and 0 <= i < len(self.params):
                self.send_param(i)
        elif t == "PARAM_SET":
            self.handle_param_set(msg)
        elif t == "MISSION_REQUEST_LIST":
            self.link.send(self.link.enc.mission_count_encode(
                msg.get_srcSystem(), msg.get_srcComponent(), 0, msg.mission_type))
        elif t in ("MISSION_COUNT", "MISSION_CLEAR_ALL"):
            # No missions are flown: an upload is refused, clearing the empty list is fine.
            result = m.MAV_MISSION_UNSUPPORTED if t == "MISSION_COUNT" else m.MAV_MISSION_ACCEPTED
            self.link.send(self.link.enc.mission_ack_encode(
                msg.get_srcSystem(), msg.get_srcComponent(), result, msg.mission_type))
        return False

    def command(self, msg):
        m = self.m
        c = msg.command
        p = [msg.param1, msg.param2, msg.param3, msg.param4]

        def integer(v):
            return int(v) if math.isfinite(v) else -1

        ack = self.link.command_ack
        if c == m.MAV_CMD_DO_SET_MODE:
            ack(msg, self.set_mode(integer(p[0]), integer(p[1]), integer(p[2]),
                                   "DO_SET_MODE from %d/%d" % (msg.get_srcSystem(),
                                                               msg.get_srcComponent())))
        elif c == m.MAV_CMD_COMPONENT_ARM_DISARM:
            # Always armed and in the air: arming is a no-op, disarming is refused.
            ack(msg, m.MAV_RESULT_ACCEPTED if p[0] == 1.0 else m.MAV_RESULT_DENIED)
        elif c == m.MAV_CMD_SET_MESSAGE_INTERVAL:
            mid, us = integer(p[0]), p[1]
            if mid not in STREAMS or not math.isfinite(us):
                ack(msg, m.MAV_RESULT_DENIED)
                return
            if us < 0:
                self.interval[mid] = 0
            elif us == 0:
                self.interval[mid] = self.default_interval(mid)
            else:
                self.interval[mid] = max(1, int(round(us * 1e-6 * self.rate)))
            self.next_due[mid] = self.ac.steps
            ack(msg, m.MAV_RESULT_ACCEPTED)
            self.send_interval(mid)
        elif c == m.MAV_CMD_GET_MESSAGE_INTERVAL:
            ack(msg, m.MAV_RESULT_ACCEPTED)
            self.send_interval(integer(p[0]))
        elif c == m.MAV_CMD_REQUEST_MESSAGE:
            mid = integer(p[0])
            if mid in STREAMS or mid == AUTOPILOT_VERSION_ID:
                ack(msg, m.MAV_RESULT_ACCEPTED)
                self.send_message(mid)
            else:
                ack(msg, m.MAV_RESULT_DENIED)  # a message this plant does not have
        elif c == m.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            ack(msg, m.MAV_RESULT_ACCEPTED)
            self.link.autopilot_version()
        else:
            ack(msg, m.MAV_RESULT_UNSUPPORTED)

    def send_interval(self, mid):
        """MESSAGE_INTERVAL: -1 disabled, 0 not available, else the interval in us."""
        if mid not in STREAMS:
            us = 0
        elif self.interval[mid] == 0:
            us = -1
        else:
            us = int(round(self.interval[mid] * 1e6 / self.rate))
        self.link.send(self.link.enc.message_interval_encode(max(0, min(65535, mid)), us))

    def check_failsafe(self):
        if self.mode == PX4_MODE_OFFBOARD and not self.stream_fresh():
            self.enter(PX4_MODE_ALTCTL, "no setpoint for %.2f s: failsafe" % self.a.setpoint_timeout_s)

    # --- output
    def write_log(self):
        if self.logfile is None:
            return
        s = self.ac.state()
        self.logfile.write("%.3f,%.3f,%.3f,%.3f,%.4f,%.4f,%.4f,%.4f,%.4f\n" % (
            self.ac.sim_time(), s["north"], s["east"], s["down"], math.degrees(s["roll"]),
            math.degrees(s["pitch"]), math.degrees(s["yaw"]), s["airspeed"],
            math.degrees(self.ac.roll_setpoint())))

    def send_message(self, mid, s=None):
        """One message of the plant's, by id, about the current step."""
        t = self.ac.time_boot_ms()
        if mid == 0:
            self.link.heartbeat(self.mode)
            return
        if mid == AUTOPILOT_VERSION_ID:
            self.link.autopilot_version()
            return
        if mid == 1:
            now = time.monotonic()
            wall = max(1e-3, now - self.busy_since)
            self.link.sys_status(1000.0 * self.busy_s / wall, self.ac.fuel_fraction())
            self.busy_s, self.busy_since = 0.0, now
            return
        if mid == 245:
            self.link.extended_sys_state()
            return
        if mid == 242:
            self.link.home_position(t, self.ac.start_lat, self.ac.start_lon)
            return
        s = s or self.ac.state()
        {24: lambda: self.link.gps_raw(t, s), 30: lambda: self.link.attitude(t, s),
         31: lambda: self.link.attitude_quaternion(t, s), 32: lambda: self.link.local_position(t, s),
         33: lambda: self.link.global_position(t, s), 74: lambda: self.link.vfr_hud(s)}[mid]()

    def send_due(self, skip=()):
        """Every stream whose time has come (at most one of each), but those in `skip`."""
        n = self.ac.steps
        s = None
        for mid, k in self.interval.items():
            if k == 0 or mid in skip or n < self.next_due[mid]:
                continue
            if s is None and mid not in (0, 1, 242, 245):
                s = self.ac.state()
            self.send_message(mid, s)
            self.next_due[mid] = (n // k + 1) * k

    def send_state(self):
        s = self.ac.state()
        for mid in LOCKSTEP_STATE:
            self.send_message(mid, s)

    def done(self):
        return self.stop or (self.duration_steps is not None
                             and self.ac.steps >= self.duration_steps)

    def step(self):
        if self.mode == PX4_MODE_LOITER:
            self.ac.set_roll_setpoint(self.loiter_roll())
        t0 = time.monotonic()
        self.ac.step()
        self.busy_s += time.monotonic() - t0
        self.check_failsafe()
        if self.ac.steps % (self.rate // 10) == 0:
            self.write_log()

    # --- pacing
    def run_free(self):
        k = self.a.speedup
        self.send_due()
        self.write_log()
        t0 = time.monotonic()
        behind_warned = False
        while not self.done():
            for msg in self.link.receive():
                self.handle(msg)
            self.check_failsafe()
            target = int((time.monotonic() - t0) * k * self.rate)
            budget = max(1, self.rate // 50)  # then look at the socket again
            while self.ac.steps < target and budget > 0 and not self.done():
                self.step()
                self.send_due()
                budget -= 1
            lag = target - self.ac.steps
            if lag > self.rate // 2:  # more than 0.5 s behind: run as fast as possible
                if not behind_warned and not self.a.quiet:
                    log("JSBSim cannot run %gx real time here; running as fast as possible" % k)
                    behind_warned = True
                t0 = time.monotonic() - self.ac.steps / (k * self.rate)
            if self.ac.steps >= target:
                wake = t0 + (self.ac.steps + 1) / (k * self.rate)
                self.link.wait(min(0.05, wake - time.monotonic()))

    def run_lockstep(self):
        step_steps = self.a.step_ms * self.rate // 1000
        self.send_due(skip=LOCKSTEP_STATE)
        self.send_state()
        self.write_log()
        last_hb_wall = time.monotonic()
        while not self.done():
            got = False
            for msg in self.link.receive():
                if self.handle(msg):
                    got = True
                    for _ in range(step_steps):
                        if self.stop:
                            break
                        self.step()
                    self.send_due(skip=LOCKSTEP_STATE)
                    self.send_state()
                    if self.done():
                        break
            if got:
                last_hb_wall = time.monotonic()
            elif time.monotonic() - last_hb_wall >= 1.0:
                # Idle: say we are here, and the state again (same time stamp) for a
                # controller that started listening after the first one went out.
                self.link.heartbeat(self.mode)
                self.send_state()
                last_hb_wall = time.monotonic()
            if not self.done():
                self.link.wait(min(0.2, max(0.0, last_hb_wall + 1.0 - time.monotonic())))


# --------------------------------------------------------------------------
# command line


def parse_addr(text):
    host, sep, port = text.rpartition(":")
    if not sep or not host:
        raise argparse.ArgumentTypeError("expected HOST:PORT, got %r" % text)
    try:
        port = int(port)
    except ValueError:
        raise argparse.ArgumentTypeError("bad port in %r" % text)
    if not 0 <= port <= 65535:
        raise argparse.ArgumentTypeError("port out of range in %r" % text)
    try:
        ip = socket.gethostbyname(host)
    except OSError:
        raise argparse.ArgumentTypeError("cannot resolve host %r" % host)
    return ip, port


def build_parser():
    p = argparse.ArgumentParser(
        prog="jsbsim_plant.py",
        description="JSBSim c172x plant speaking MAVLink like a PX4 (offboard, Hold) "
                    "(see the module docstring / plant/README.md).")
    p.add_argument("--bind", type=parse_addr, required=True, metavar="HOST:PORT",
                   help="UDP address to receive on")
    p.add_argument("--peer", type=parse_addr, default=None, metavar="HOST:PORT",
                   help="UDP address telemetry is sent to (also to the latest sender)")
    p.add_argument("--sysid", type=int, default=1, help="MAVLink system id (default 1)")
    p.add_argument("--origin-lat", type=float, default=47.397742)
    p.add_argument("--origin-lon", type=float, default=8.545594)
    p.add_argument("--north-m", type=float, default=0.0)
    p.add_argument("--east-m", type=float, default=0.0)
    p.add_argument("--alt-m", type=float, default=100.0, help="altitude above origin (m)")
    p.add_argument("--heading-deg", type=float, default=0.0)
    p.add_argument("--speed-mps", type=float, default=40.0, help="initial true airspeed")
    p.add_argument("--throttle", type=float, default=None,
                   help="fixed throttle 0..1 (default: trim throttle for --speed-mps)")
    p.add_argument("--speedup", type=float, default=1.0, help="K x real time (default 1)")
    p.add_argument("--lockstep", action="store_true",
                   help="advance --step-ms per received SET_ATTITUDE_TARGET")
    p.add_argument("--step-ms", type=int, default=1000)
    p.add_argument("--sim-rate-hz", type=int, default=100)
    p.add_argument("--setpoint-timeout-s", type=float, default=1.0)
    p.add_argument("--duration-s", type=float, default=None)
    p.add_argument("--log", default=None, metavar="FILE", help="CSV log at 10 Hz")
    p.add_argument("--work-dir", default=None, help="where the patched aircraft is written")
    p.add_argument("--roll-kp", type=float, default=DEFAULT_ROLL_GAINS[0])
    p.add_argument("--roll-ki", type=float, default=DEFAULT_ROLL_GAINS[1])
    p.add_argument("--roll-kd", type=float, default=DEFAULT_ROLL_GAINS[2])
    p.add_argument("--quiet", action="store_true", help="only print errors")
    return p


def check_args(p, a):
    def finite(name, v):
        if v is not None and not math.isfinite(v):
            p.error("%s must be finite" % name)
    for name in ("origin_lat", "origin_lon", "north_m", "east_m", "alt_m", "heading_deg",
                 "speed_mps", "speedup", "setpoint_timeout_s", "roll_kp", "roll_ki", "roll_kd"):
        finite("--" + name.replace("_", "-"), getattr(a, name))
    finite("--throttle", a.throttle)
    finite("--duration-s", a.duration_s)
    if not 1 <= a.sysid <= 255:
        p.error("--sysid must be 1..255")
    if not -89.0 <= a.origin_lat <= 89.0:
        p.error("--origin-lat must be within +-89 deg")
    if not -180.0 <= a.origin_lon <= 180.0:
        p.error("--origin-lon must be within +-180 deg")
    if a.alt_m < 10.0:
        p.error("--alt-m must be at least 10 m (the aircraft starts in flight)")
    if not 20.0 <= a.speed_mps <= 80.0:
        p.error("--speed-mps must be 20..80 (c172x flies level at about 37..58 m/s)")
    if a.throttle is not None and not 0.0 <= a.throttle <= 1.0:
        p.error("--throttle must be 0..1")
    if a.speedup <= 0.0:
        p.error("--speedup must be > 0")
    if a.lockstep and a.speedup != 1.0:
        p.error("--lockstep and --speedup are exclusive")
    if a.sim_rate_hz <= 0 or a.sim_rate_hz % 50 != 0 or a.sim_rate_hz > 1000:
        p.error("--sim-rate-hz must be a multiple of 50, at most 1000")
    if a.step_ms <= 0 or (a.step_ms * a.sim_rate_hz) % 1000 != 0:
        p.error("--step-ms must be a positive multiple of the simulation period (%g ms)"
                % (1000.0 / a.sim_rate_hz))
    if a.setpoint_timeout_s <= 0.0:
        p.error("--setpoint-timeout-s must be > 0")
    if a.duration_s is not None and a.duration_s <= 0.0:
        p.error("--duration-s must be > 0")


def main(argv=None):
    parser = build_parser()
    args = parser.parse_args(argv)
    check_args(parser, args)

    stop_flag = {"runner": None, "early": False}

    def on_signal(signum, frame):
        if stop_flag["runner"] is not None:
            stop_flag["runner"].stop = True
        else:
            stop_flag["early"] = True

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)

    tmp = None
    logfile = None
    try:
        jsbsim = import_jsbsim()
        mavlink = import_mavlink()
        if args.work_dir is None:
            tmp = tempfile.mkdtemp(prefix="jsbsim_plant_")
            work_dir = tmp
        else:
            work_dir = args.work_dir
            try:
                os.makedirs(work_dir, exist_ok=True)
            except OSError as exc:
                raise PlantError("cannot create --work-dir %s: %s" % (work_dir, exc))
        paths = prepare_aircraft(jsbsim, work_dir,
                                 (args.roll_kp, args.roll_ki, args.roll_kd))
        link = Link(mavlink, args.bind, args.peer, args.sysid)
        frame = LocalFrame(args.origin_lat, args.origin_lon)
        ac = Aircraft(jsbsim, paths, frame, args.sim_rate_hz, args.north_m, args.east_m,
                      args.alt_m, args.heading_deg, args.speed_mps, args.throttle,
                      quiet=args.quiet)
        if args.log:
            try:
                logfile = open(args.log, "w")
            except OSError as exc:
                raise PlantError("cannot open --log %s: %s" % (args.log, exc))
            logfile.write("t_s,north_m,east_m,down_m,roll_deg,pitch_deg,yaw_deg,"
                          "airspeed_mps,roll_setpoint_deg\n")
        if not args.quiet:
            log("c172x at N%.1f E%.1f alt %.1f m hdg %.1f, %.1f m/s, throttle %.3f%s; "
                "bind %s:%d, %s" % (
                    args.north_m, args.east_m, args.alt_m, args.heading_deg, args.speed_mps,
                    ac.throttle, " (trim)" if args.throttle is None and ac.trimmed else "",
                    args.bind[0], args.bind[1],
                    "lockstep %d ms" % args.step_ms if args.lockstep
                    else "%gx real time" % args.speedup))
        runner = Runner(args, ac, link, logfile)
        stop_flag["runner"] = runner
        runner.stop = stop_flag["early"]
        if args.lockstep:
            runner.run_lockstep()
        else:
            runner.run_free()
        if not args.quiet:
            log("stopped at t=%.2f s" % ac.sim_time())
        return 0
    except PlantError as exc:
        log("error: %s" % exc)
        return 1
    finally:
        if logfile is not None:
            logfile.close()
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
