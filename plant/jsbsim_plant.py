#!/usr/bin/env python3
"""JSBSim 6-DoF fixed-wing plant that talks MAVLink like a PX4 in offboard mode.

One aircraft per process.  The airframe is JSBSim's Cessna 172 ("c172x") from
the installed ``jsbsim`` wheel, with its stock autopilot patched so that the
wing leveler holds a commanded roll angle.  A controller streams
SET_ATTITUDE_TARGET (only the roll of the quaternion is used); the plant
answers with HEARTBEAT, ATTITUDE, LOCAL_POSITION_NED and GLOBAL_POSITION_INT,
as a PX4 autopilot in OFFBOARD mode would.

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
all rates below are in simulated time.

Sent:

* HEARTBEAT, 1 Hz: type MAV_TYPE_FIXED_WING, autopilot MAV_AUTOPILOT_PX4,
  base_mode MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | MAV_MODE_FLAG_SAFETY_ARMED,
  system_status MAV_STATE_ACTIVE, custom_mode:

  - ``6 << 16`` = 393216 (PX4 main mode OFFBOARD) while setpoints arrive;
  - ``2 << 16`` = 131072 (PX4 main mode ALTCTL, "Altitude") in failsafe, i.e.
    before the first setpoint and after the setpoint timeout.  Like PX4's
    fixed-wing Altitude mode with centred sticks, the plant then flies wings
    level at the held altitude.

* ATTITUDE, 50 Hz: roll, pitch, yaw (rad, yaw in -pi..pi, true heading),
  rollspeed/pitchspeed/yawspeed = body rates p, q, r (rad/s).
* LOCAL_POSITION_NED, 50 Hz: x north, y east, z down (m) relative to the
  origin; vx, vy, vz NED ground velocity (m/s).  x and y come from
  latitude/longitude with the ellipsoid's meridian and prime-vertical radii at
  the origin latitude (the same mapping places the initial position); z is
  minus the altitude above the origin (0 m MSL).
* GLOBAL_POSITION_INT, 10 Hz: lat/lon (1e-7 deg, geodetic), alt (mm MSL,
  origin at 0 m MSL), relative_alt (mm above the origin; equal to alt),
  vx/vy/vz (cm/s NED), hdg (cdeg 0..35999, yaw).
* COMMAND_ACK in answer to COMMAND_LONG (see below).

Received (other messages, malformed datagrams and messages for another
target_system are ignored; nothing received can stop the plant):

* SET_ATTITUDE_TARGET with target_system 0 or ``--sysid``: roll setpoint =
  roll of the quaternion q = (w, x, y, z),
  atan2(2(wx + yz), 1 - 2(x^2 + y^2)), clamped to +-35 deg.  Positive roll is
  right wing down, i.e. a right turn (heading increasing).  Pitch, yaw, rates
  and thrust are ignored.  If ATTITUDE_IGNORE (type_mask bit 7) is set, or q
  is not finite / has zero norm, the roll setpoint is left unchanged but the
  message still counts as an offboard keep-alive (and as a lockstep step).
* COMMAND_LONG with target_system 0 or ``--sysid``: MAV_CMD_DO_SET_MODE with
  custom main mode 6 (OFFBOARD) -> ACCEPTED (the plant enters offboard as soon
  as setpoints stream), other modes -> DENIED; MAV_CMD_COMPONENT_ARM_DISARM
  -> ACCEPTED for arm (always armed), DENIED for disarm; any other command ->
  UNSUPPORTED.

Failsafe
--------
If no SET_ATTITUDE_TARGET arrives for ``--setpoint-timeout-s`` the roll
setpoint is set to 0 (wings level, altitude still held) and HEARTBEAT reports
ALTCTL.  The next SET_ATTITUDE_TARGET restores OFFBOARD.

Pacing and lockstep convention
------------------------------
Default: real time.  ``--speedup K``: free running at K x real time; the
50/10/1 Hz streams keep their simulated-time rates (so K times as many
messages per wall second).

``--lockstep``: the simulation does not advance by itself.  At start the plant
sends HEARTBEAT, ATTITUDE, LOCAL_POSITION_NED and GLOBAL_POSITION_INT for
t = 0 (to the peer).  Then, for every SET_ATTITUDE_TARGET received, it applies
the roll setpoint, advances the simulation by exactly ``--step-ms`` ms of
simulated time as fast as JSBSim allows, and replies with HEARTBEAT (only if
one is due, i.e. at least one per simulated second), then exactly one
ATTITUDE, one LOCAL_POSITION_NED and one GLOBAL_POSITION_INT, all stamped with
the new time (previous time_boot_ms + step-ms).  The 50/10 Hz streams are not
sent in between.  A controller therefore sends one setpoint, waits for the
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
import sys
import tempfile
import time
import xml.etree.ElementTree as ET

FT = 0.3048  # m per ft
PX4_MODE_OFFBOARD = 6 << 16  # PX4 main mode 6 (OFFBOARD), sub mode 0
PX4_MODE_ALTCTL = 2 << 16  # PX4 main mode 2 (ALTCTL), sub mode 0
ROLL_LIMIT_RAD = math.radians(35.0)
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


def prepare_aircraft(jsbsim, work_dir, gains):
    """Copy c172x out of the wheel into work_dir/aircraft and patch it.

    Returns (aircraft_path, engine_path, systems_path)."""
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
    strip_outputs(os.path.join(src, "c172x.xml"), os.path.join(dst, "c172x.xml"))
    return aircraft_path, os.path.join(root, "engine"), os.path.join(root, "systems")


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
        aircraft_path, engine_path, systems_path = paths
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


class Link:
    def __init__(self, mavlink, bind, peer, sysid):
        self.m = mavlink
        self.sysid = sysid
        self.enc = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=1)
        self.peer = peer
        self.sender = None
        try:
            self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            self.sock.bind(bind)
        except OSError as exc:
            raise PlantError("cannot bind UDP %s:%d: %s" % (bind[0], bind[1], exc))
        self.sock.setblocking(False)

    def send(self, msg):
        buf = msg.pack(self.enc)
        self.enc.seq = (self.enc.seq + 1) % 256
        targets = []
        if self.peer is not None:
            targets.append(self.peer)
        if self.sender is not None and self.sender not in targets:
            targets.append(self.sender)
        for addr in targets:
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
            self.sender = addr
            parser = self.m.MAVLink(None)
            parser.robust_parsing = True
            try:
                msgs = parser.parse_buffer(data) or []
            except Exception:
                continue  # malformed datagram
            for msg in msgs:
                if msg is not None and msg.get_type() not in ("BAD_DATA", "UNKNOWN"):
                    yield msg

    # --- telemetry
    def heartbeat(self, offboard):
        m = self.m
        self.send(self.enc.heartbeat_encode(
            m.MAV_TYPE_FIXED_WING, m.MAV_AUTOPILOT_PX4,
            m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | m.MAV_MODE_FLAG_SAFETY_ARMED,
            PX4_MODE_OFFBOARD if offboard else PX4_MODE_ALTCTL, m.MAV_STATE_ACTIVE))

    def attitude(self, t_ms, s):
        self.send(self.enc.attitude_encode(t_ms, s["roll"], s["pitch"], s["yaw"],
                                           s["p"], s["q"], s["r"]))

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

    def command_ack(self, msg, result):
        self.send(self.enc.command_ack_encode(
            msg.command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()))


# --------------------------------------------------------------------------
# the run loop


class Runner:
    def __init__(self, args, aircraft, link, logfile):
        self.a = args
        self.ac = aircraft
        self.link = link
        self.m = link.m
        self.logfile = logfile
        self.rate = args.sim_rate_hz
        self.realtime = (not args.lockstep) and args.speedup == 1.0
        self.offboard = False
        self.last_sp_wall = None
        self.last_sp_step = None
        self.timeout_steps = int(round(args.setpoint_timeout_s * self.rate))
        self.stop = False
        self.duration_steps = (None if args.duration_s is None
                               else int(math.ceil(args.duration_s * self.rate - 1e-9)))
        self.p_att = self.rate // 50
        self.p_gpi = self.rate // 10
        self.p_hb = self.rate
        self.next_hb = 0  # step index at which the next heartbeat is due

    # --- setpoints and failsafe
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
                    self.ac.set_roll_setpoint(roll)
            self.last_sp_wall = time.monotonic()
            self.last_sp_step = self.ac.steps
            if not self.offboard:
                self.offboard = True
                if not self.a.quiet:
                    log("t=%.2f s: setpoints arriving, OFFBOARD" % self.ac.sim_time())
            return True
        if t == "COMMAND_LONG":
            if msg.target_system not in (0, self.a.sysid):
                return False
            if msg.command == m.MAV_CMD_DO_SET_MODE:
                main_mode = int(msg.param2) if math.isfinite(msg.param2) else -1
                ok = (int(msg.param1) & m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED) and main_mode == 6
                self.link.command_ack(msg, m.MAV_RESULT_ACCEPTED if ok else m.MAV_RESULT_DENIED)
            elif msg.command == m.MAV_CMD_COMPONENT_ARM_DISARM:
                arm = msg.param1 == 1.0
                self.link.command_ack(msg, m.MAV_RESULT_ACCEPTED if arm else m.MAV_RESULT_DENIED)
            else:
                self.link.command_ack(msg, m.MAV_RESULT_UNSUPPORTED)
        return False

    def check_failsafe(self):
        if not self.offboard:
            return
        if self.realtime:
            expired = time.monotonic() - self.last_sp_wall > self.a.setpoint_timeout_s
        else:
            expired = self.ac.steps - self.last_sp_step > self.timeout_steps
        if expired:
            self.offboard = False
            self.ac.set_roll_setpoint(0.0)
            if not self.a.quiet:
                log("t=%.2f s: no setpoint for %.2f s, failsafe ALTCTL (wings level)"
                    % (self.ac.sim_time(), self.a.setpoint_timeout_s))

    # --- output
    def write_log(self):
        if self.logfile is None:
            return
        s = self.ac.state()
        self.logfile.write("%.3f,%.3f,%.3f,%.3f,%.4f,%.4f,%.4f,%.4f,%.4f\n" % (
            self.ac.sim_time(), s["north"], s["east"], s["down"], math.degrees(s["roll"]),
            math.degrees(s["pitch"]), math.degrees(s["yaw"]), s["airspeed"],
            math.degrees(self.ac.roll_setpoint())))

    def send_heartbeat_if_due(self):
        if self.ac.steps >= self.next_hb:
            self.link.heartbeat(self.offboard)
            self.next_hb = (self.ac.steps // self.p_hb + 1) * self.p_hb

    def send_state(self):
        s = self.ac.state()
        t = self.ac.time_boot_ms()
        self.link.attitude(t, s)
        self.link.local_position(t, s)
        self.link.global_position(t, s)

    def periodic(self):
        """Free-running telemetry at the current step."""
        n = self.ac.steps
        self.send_heartbeat_if_due()
        if n % self.p_att == 0 or n % self.p_gpi == 0:
            s = self.ac.state()
            t = self.ac.time_boot_ms()
            if n % self.p_att == 0:
                self.link.attitude(t, s)
                self.link.local_position(t, s)
            if n % self.p_gpi == 0:
                self.link.global_position(t, s)
        if n % self.p_gpi == 0:
            self.write_log()

    def done(self):
        return self.stop or (self.duration_steps is not None
                             and self.ac.steps >= self.duration_steps)

    def step(self):
        self.ac.step()
        self.check_failsafe()

    # --- modes
    def run_free(self):
        k = self.a.speedup
        self.periodic()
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
                self.periodic()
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
        self.send_heartbeat_if_due()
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
                        if self.ac.steps % self.p_gpi == 0:
                            self.write_log()
                    self.send_heartbeat_if_due()
                    self.send_state()
                    if self.done():
                        break
            if got:
                last_hb_wall = time.monotonic()
            elif time.monotonic() - last_hb_wall >= 1.0:
                # Idle: say we are here, and the state again (same time stamp) for a
                # controller that started listening after the first one went out.
                self.link.heartbeat(self.offboard)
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
        description="JSBSim c172x plant speaking MAVLink like a PX4 in offboard mode "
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
