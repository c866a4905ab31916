#!/usr/bin/env python3
"""MAVSDK, the SDK PX4 users script with (PyPI `mavsdk` >= 4, the native binding), as a
ground station on the JSBSim plant (plant/jsbsim_plant.py): what it asks of a PX4 at start
must be answered, and offboard must start, fly and stop the PX4 way.

    mavsdk_plant.py check --plant 127.0.0.1:PORT [--sysid 1]
        discovery, health all ok, home and in air, version, parameters, an empty mission,
        offboard start (+20 deg, then -20 deg of roll followed), offboard stop (into Hold,
        where a fixed wing circles), Hold asked for again.
    mavsdk_plant.py watch --plant 127.0.0.1:PORT --sysid N --duration S
        watches one aircraft while another client (flock) flies it: the flight modes seen,
        health, and the attitude and position it reported.

Both print one JSON object (the measurements) on stdout and exit 0; any failure is one
line on stderr and exit status 1 (2 when mavsdk cannot be imported). MAVSDK connects with
udpout to the plant, which sends its telemetry to every address it hears from, so MAVSDK
and a controller can be on one plant at once.
"""

import argparse
import json
import math
import sys
import time


class Failed(Exception):
    pass


def need(cond, what):
    if not cond:
        raise Failed(what)


def wait_until(what, timeout, probe, every=0.05):
    """Polls probe() until it returns something truthy; returns (value, seconds waited)."""
    t0 = time.monotonic()
    while True:
        v = probe()
        if v:
            return v, time.monotonic() - t0
        if time.monotonic() - t0 > timeout:
            raise Failed("%s: not within %.0f s" % (what, timeout))
        time.sleep(every)


SDK_LOG = []  # MAVSDK's own warnings and errors, reported with the measurements


def sdk_log(level, message, file, line):
    # MAVSDK logs to stdout by default; stdout is for the JSON, so its words go to stderr.
    if int(level) >= 2:
        SDK_LOG.append(message)
    if int(level) >= 1:
        print("mavsdk: %s" % message, file=sys.stderr)
    return True


def connect(mavsdk, plant, sysid, timeout):
    from mavsdk import ComponentType, Configuration, Mavsdk, log_subscribe
    log_subscribe(sdk_log)
    sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    t0 = time.monotonic()
    res = sdk.add_any_connection("udpout://%s" % plant)
    need(int(res) == 0, "add_any_connection(udpout://%s): %s" % (plant, res))
    deadline = t0 + timeout
    system = None
    while system is None and time.monotonic() < deadline:
        for s in sdk.get_systems():
            if s.get_system_id() == sysid and s.has_autopilot():
                system = s
        if system is None:
            time.sleep(0.02)
    need(system is not None, "no autopilot with system id %d discovered within %.0f s"
         % (sysid, timeout))
    return sdk, system, time.monotonic() - t0


def roll_deg(tel):
    return tel.attitude_euler().roll_deg


def hold_roll(tel, offboard, Attitude, target, secs):
    """Streams a roll setpoint of `target` deg for `secs`; returns (time to within 2 deg,
    mean |error| over the last second)."""
    offboard.set_attitude(Attitude(target, 0.0, 0.0, 0.5))
    t0 = time.monotonic()
    reached = None
    tail = []
    while time.monotonic() - t0 < secs:
        r = roll_deg(tel)
        if reached is None and abs(r - target) < 2.0:
            reached = time.monotonic() - t0
        if time.monotonic() - t0 > secs - 1.0:
            tail.append(abs(r - target))
        time.sleep(0.02)
    need(reached is not None, "roll never within 2 deg of %g (last %.1f)" % (target, roll_deg(tel)))
    return reached, sum(tail) / max(1, len(tail))


def check(a):
    import mavsdk  # noqa: F401
    from mavsdk.plugins.action import Action
    from mavsdk.plugins.info import Info
    from mavsdk.plugins.mission_raw import MissionRaw
    from mavsdk.plugins.offboard import Attitude, Offboard
    from mavsdk.plugins.param import Param
    from mavsdk.plugins.telemetry import FlightMode, LandedState, Telemetry

    out = {"mavsdk": mavsdk.__version__}
    sdk, system, out["discovery_s"] = connect(mavsdk, a.plant, a.sysid, a.timeout)
    tel, info, param = Telemetry(system), Info(system), Param(system)
    offboard, action, mission = Offboard(system), Action(system), MissionRaw(system)

    _, out["health_all_ok_s"] = wait_until("health_all_ok", a.timeout, tel.health_all_ok)
    h = tel.health()
    out["health"] = {k: getattr(h, k) for k in vars(h)}
    home, _ = wait_until("home position", a.timeout,
                         lambda: (lambda p: p if math.isfinite(p.latitude_deg) else None)(tel.home()))
    out["home"] = [home.latitude_deg, home.longitude_deg, home.absolute_altitude_m]
    wait_until("in air", a.timeout, tel.in_air)
    wait_until("landed state in air", a.timeout, lambda: tel.landed_state() == LandedState.IN_AIR)
    pos = tel.position()
    out["relative_altitude_m"] = pos.relative_altitude_m
    need(pos.relative_altitude_m > 10.0, "relative altitude %.1f m" % pos.relative_altitude_m)
    gps = tel.gps_info()
    need(int(gps.fix_type) >= 3, "GPS fix type %s" % gps.fix_type)
    fw = tel.fixedwing_metrics()
    out["airspeed_m_s"] = fw.airspeed_m_s
    need(20.0 < fw.airspeed_m_s < 80.0, "VFR_HUD airspeed %.1f" % fw.airspeed_m_s)
    q = tel.attitude_quaternion()
    need(abs(q.w * q.w + q.x * q.x + q.y * q.y + q.z * q.z - 1.0) < 1e-3, "quaternion not unit")

    v = info.get_version()
    out["version"] = "%d.%d.%d" % (v.flight_sw_major, v.flight_sw_minor, v.flight_sw_patch)
    out["com_of_loss_t"] = param.get_param_float("COM_OF_LOSS_T")
    out["mav_sys_id"] = param.get_param_int("MAV_SYS_ID")
    need(out["mav_sys_id"] == a.sysid, "MAV_SYS_ID %d" % out["mav_sys_id"])
    param.set_param_float("NAV_LOITER_RAD", 400.0)
    out["nav_loiter_rad"] = param.get_param_float("NAV_LOITER_RAD")
    need(abs(out["nav_loiter_rad"] - 400.0) < 1e-3, "NAV_LOITER_RAD not set")
    out["params"] = sorted(p.name for p in param.get_all_params().float_params) + sorted(
        p.name for p in param.get_all_params().int_params)
    out["mission_items"] = len(mission.download_mission())

    # Before any setpoint: the plant flies ALTCTL, like a PX4 the pilot flies.
    mode0 = tel.flight_mode()
    out["mode_before"] = mode0.name
    need(mode0 == FlightMode.ALTCTL, "flight mode %s before offboard" % mode0.name)

    offboard.set_attitude(Attitude(20.0, 0.0, 0.0, 0.5))
    t0 = time.monotonic()
    offboard.start()  # returns once the ACK came
    out["offboard_start_s"] = time.monotonic() - t0
    _, t = wait_until("OFFBOARD in HEARTBEAT", 5.0, lambda: tel.flight_mode() == FlightMode.OFFBOARD)
    out["offboard_mode_s"] = out["offboard_start_s"] + t
    out["roll_plus20_within_2deg_s"], out["roll_plus20_error_deg"] = hold_roll(
        tel, offboard, Attitude, 20.0, 4.0)
    out["roll_minus20_within_2deg_s"], out["roll_minus20_error_deg"] = hold_roll(
        tel, offboard, Attitude, -20.0, 4.0)

    t0 = time.monotonic()
    offboard.stop()  # PX4 way: into Hold
    out["offboard_stop_s"] = time.monotonic() - t0
    _, t = wait_until("HOLD after stop", 5.0, lambda: tel.flight_mode() == FlightMode.HOLD)
    out["hold_mode_s"] = out["offboard_stop_s"] + t
    action.hold()  # already holding: still accepted
    # A fixed wing holds by circling: its heading turns steadily clockwise.
    yaw0 = tel.attitude_euler().yaw_deg
    turned, prev = 0.0, yaw0
    t0 = time.monotonic()
    rolls = []
    while time.monotonic() - t0 < 6.0:
        y = tel.attitude_euler().yaw_deg
        turned += (y - prev + 180.0) % 360.0 - 180.0
        prev = y
        rolls.append(roll_deg(tel))
        time.sleep(0.05)
    out["hold_turned_deg_in_6s"] = turned
    out["hold_mean_roll_deg"] = sum(rolls[len(rolls) // 2:]) / max(1, len(rolls) - len(rolls) // 2)
    need(turned > 20.0, "Hold did not circle: heading changed %.1f deg in 6 s" % turned)
    need(tel.flight_mode() == FlightMode.HOLD, "left Hold by itself")
    out["sdk_warnings"] = SDK_LOG
    sdk.destroy()
    return out


def watch(a):
    import mavsdk  # noqa: F401
    from mavsdk.plugins.telemetry import Telemetry
    out = {}
    sdk, system, out["discovery_s"] = connect(mavsdk, a.plant, a.sysid, a.timeout)
    tel = Telemetry(system)
    modes, samples = [], []
    t0 = time.monotonic()
    while time.monotonic() - t0 < a.duration:
        m = tel.flight_mode().name
        if not modes or modes[-1] != m:
            modes.append(m)
        p, e = tel.position_velocity_ned().position, tel.attitude_euler()
        samples.append((time.monotonic() - t0, p.north_m, p.east_m, e.roll_deg))
        time.sleep(0.1)
    out["modes"] = modes
    out["health_all_ok"] = tel.health_all_ok()
    out["samples"] = len(samples)
    ok = [s for s in samples if math.isfinite(s[1]) and math.isfinite(s[2])]
    need(len(ok) >= 2, "no position from the plant")
    out["moved_m"] = math.hypot(ok[-1][1] - ok[0][1], ok[-1][2] - ok[0][2])
    out["max_abs_roll_deg"] = max(abs(s[3]) for s in samples if math.isfinite(s[3]))
    out["sdk_warnings"] = SDK_LOG
    sdk.destroy()
    return out


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    for name in ("check", "watch"):
        s = sub.add_parser(name)
        s.add_argument("--plant", required=True, metavar="HOST:PORT")
        s.add_argument("--sysid", type=int, default=1)
        s.add_argument("--timeout", type=float, default=20.0, help="per step, s")
        if name == "watch":
            s.add_argument("--duration", type=float, required=True)
    a = p.parse_args()
    try:
        import mavsdk  # noqa: F401
    except ImportError as exc:
        print("mavsdk_plant.py: cannot import mavsdk (%s): python3 -m pip install mavsdk" % exc,
              file=sys.stderr)
        return 2
    try:
        out = check(a) if a.cmd == "check" else watch(a)
    except Failed as exc:
        print("mavsdk_plant.py %s: %s" % (a.cmd, exc), file=sys.stderr)
        return 1
    except Exception as exc:  # an SDK call that failed (OffboardError, ActionError, ...)
        print("mavsdk_plant.py %s: %s: %s" % (a.cmd, type(exc).__name__, exc), file=sys.stderr)
        return 1
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
