#!/usr/bin/env python3
"""End-to-end tests of plant/jsbsim_plant.py over UDP MAVLink.

Run: python3 plant/tests/test_plant.py   (stdlib unittest; < 90 s wall)
Skips only if jsbsim / pymavlink cannot be imported even after
`python3 -m pip install --quiet jsbsim pymavlink`.
"""

import importlib
import math
import os
import socket
import struct
import subprocess
import sys
import time
import unittest

HERE = os.path.dirname(os.path.abspath(__file__))
PLANT = os.path.join(os.path.dirname(HERE), "jsbsim_plant.py")
OFFBOARD = 6 << 16
ALTCTL = 2 << 16
LOITER = (4 << 16) | (3 << 24)


def _ensure_packages():
    def have():
        try:
            importlib.import_module("jsbsim")
            importlib.import_module("pymavlink.dialects.v20.common")
            return True
        except ImportError:
            return False
    if have():
        return None
    subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "jsbsim", "pymavlink"],
                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    importlib.invalidate_caches()
    if have():
        return None
    return "jsbsim and/or pymavlink not importable even after pip install; skipping plant tests"


SKIP_REASON = _ensure_packages()
if SKIP_REASON is None:
    from pymavlink.dialects.v20 import common as mav


def free_udp_port():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def fit_circle(points):
    """Centre of the least-squares circle through (x, y) points (Kasa's fit: x^2 + y^2 +
    a x + b y + c = 0, linear in a, b, c)."""
    sx = sy = sxx = syy = sxy = sz = szx = szy = 0.0
    for x, y in points:
        z = x * x + y * y
        sx, sy, sxx, syy, sxy = sx + x, sy + y, sxx + x * x, syy + y * y, sxy + x * y
        sz, szx, szy = sz + z, szx + z * x, szy + z * y
    n = float(len(points))
    m = [[sxx, sxy, sx], [sxy, syy, sy], [sx, sy, n]]
    r = [-szx, -szy, -sz]

    def det(a):
        return (a[0][0] * (a[1][1] * a[2][2] - a[1][2] * a[2][1])
                - a[0][1] * (a[1][0] * a[2][2] - a[1][2] * a[2][0])
                + a[0][2] * (a[1][0] * a[2][1] - a[1][1] * a[2][0]))

    d = det(m)
    sol = []
    for i in range(3):
        mi = [row[:] for row in m]
        for k in range(3):
            mi[k][i] = r[k]
        sol.append(det(mi) / d)
    return -sol[0] / 2.0, -sol[1] / 2.0


def quat_from_roll(roll):
    return [math.cos(roll / 2.0), math.sin(roll / 2.0), 0.0, 0.0]


class Ground:
    """Test-side MAVLink endpoint (the 'controller')."""

    def __init__(self):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.port = self.sock.getsockname()[1]
        self.enc = mav.MAVLink(None, srcSystem=255, srcComponent=190)
        self.plant_addr = None

    def close(self):
        self.sock.close()

    def send(self, msg):
        buf = msg.pack(self.enc)
        self.enc.seq = (self.enc.seq + 1) % 256
        self.sock.sendto(buf, self.plant_addr)

    def send_roll(self, roll_deg, sysid=1):
        self.send(self.enc.set_attitude_target_encode(
            0, sysid, 1, 0, quat_from_roll(math.radians(roll_deg)), 0, 0, 0, 0.5))

    def set_mode(self, main, sub=0, sysid=1):
        self.send(self.enc.command_long_encode(
            sysid, 1, mav.MAV_CMD_DO_SET_MODE, 0, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub,
            0, 0, 0, 0))

    def command(self, cmd, *params):
        p = list(params) + [0.0] * (7 - len(params))
        self.send(self.enc.command_long_encode(1, 1, cmd, 0, *p))

    def recv(self, timeout):
        """Messages of one datagram (list), or [] on timeout."""
        self.sock.settimeout(timeout)
        try:
            data, addr = self.sock.recvfrom(65535)
        except socket.timeout:
            return []
        p = mav.MAVLink(None)
        p.robust_parsing = True
        return [m for m in (p.parse_buffer(data) or []) if m.get_type() != "BAD_DATA"]


@unittest.skipIf(SKIP_REASON is not None, SKIP_REASON or "")
class PlantTest(unittest.TestCase):
    def start(self, *extra):
        self.ground = Ground()
        self.bind_port = free_udp_port()
        self.ground.plant_addr = ("127.0.0.1", self.bind_port)
        cmd = [sys.executable, PLANT, "--bind", "127.0.0.1:%d" % self.bind_port,
               "--peer", "127.0.0.1:%d" % self.ground.port, "--quiet"] + list(extra)
        self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE)

    def tearDown(self):
        proc = getattr(self, "proc", None)
        if proc is not None:
            if proc.poll() is None:
                proc.terminate()
                try:
                    proc.wait(5)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait()
            proc.stdout.close()
            proc.stderr.close()
        if getattr(self, "ground", None) is not None:
            self.ground.close()

    def wait_for(self, mtype, timeout=10.0, pred=lambda m: True):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            for m in self.ground.recv(0.2):
                if m.get_type() == mtype and pred(m):
                    return m
            if self.proc.poll() is not None:
                self.fail("plant exited: %s" % self.proc.stderr.read().decode())
        self.fail("no %s within %.0f s" % (mtype, timeout))

    def test_free_running_turn_and_failsafe(self):
        self.start("--speedup", "20", "--alt-m", "150", "--heading-deg", "10")
        hb = self.wait_for("HEARTBEAT", 15.0)
        self.assertEqual(hb.type, mav.MAV_TYPE_FIXED_WING)
        self.assertEqual(hb.autopilot, mav.MAV_AUTOPILOT_PX4)
        self.assertTrue(hb.base_mode & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
        self.assertTrue(hb.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED)
        self.assertEqual(hb.custom_mode, ALTCTL)  # no setpoints yet

        # PX4's rule: no OFFBOARD without a setpoint stream ...
        self.ground.set_mode(6)
        ack = self.wait_for("COMMAND_ACK", 5.0)
        self.assertEqual(ack.result, mav.MAV_RESULT_TEMPORARILY_REJECTED)
        # ... and setpoints alone do not switch it either: wings level, ALTCTL.
        for _ in range(10):
            self.ground.send_roll(20.0)
            time.sleep(0.01)
        a = self.wait_for("ATTITUDE", 5.0)
        self.assertLess(abs(math.degrees(a.roll)), 3.0)
        self.assertEqual(self.wait_for("HEARTBEAT", 5.0).custom_mode, ALTCTL)
        # While they stream, the mode command does: ACCEPTED, and the HEARTBEAT says so
        # (checked in the stream below).
        self.ground.send_roll(20.0)
        self.ground.set_mode(6)

        # stream a 20 deg setpoint at 10 Hz of simulated time, for 10 s simulated
        att, lpn, hbs, acks = [], [], [], []
        t_start = None
        next_sp = None
        wall_end = time.monotonic() + 20.0
        while time.monotonic() < wall_end:
            for m in self.ground.recv(0.05):
                t = m.get_type()
                if t == "ATTITUDE":
                    if t_start is None:
                        t_start, next_sp = m.time_boot_ms, m.time_boot_ms
                    att.append(m)
                    if m.time_boot_ms >= next_sp:
                        self.ground.send_roll(20.0)
                        next_sp += 100
                elif t == "LOCAL_POSITION_NED":
                    lpn.append(m)
                elif t == "HEARTBEAT":
                    hbs.append(m)
                elif t == "COMMAND_ACK":
                    acks.append(m)
            if att and att[-1].time_boot_ms - t_start >= 10000:
                break
        self.assertEqual([(a.command, a.result, a.target_system, a.target_component) for a in acks],
                         [(mav.MAV_CMD_DO_SET_MODE, mav.MAV_RESULT_ACCEPTED, 255, 190)])
        self.assertTrue(att and att[-1].time_boot_ms - t_start >= 10000, "10 s not reached")
        self.assertTrue(any(h.custom_mode == OFFBOARD for h in hbs), "no OFFBOARD heartbeat")
        self.assertEqual(hbs[-1].custom_mode, OFFBOARD)
        last = [a for a in att if a.time_boot_ms >= att[-1].time_boot_ms - 5000]
        for a in last:
            self.assertAlmostEqual(math.degrees(a.roll), 20.0, delta=2.0)
        # positive roll = right turn: heading (yaw) increases
        yaws = [a.yaw for a in att]
        turned = sum(math.remainder(b - a, 2 * math.pi) for a, b in zip(yaws, yaws[1:]))
        self.assertGreater(math.degrees(turned), 30.0)
        # altitude held (start 150 m => z = -150)
        for p in lpn:
            self.assertAlmostEqual(-p.z, 150.0, delta=15.0)
        # displacement consistent with speed
        p0, p1 = lpn[len(lpn) // 2], lpn[-1]
        dt = (p1.time_boot_ms - p0.time_boot_ms) / 1000.0
        seg = [p for p in lpn if p0.time_boot_ms <= p.time_boot_ms <= p1.time_boot_ms]
        path = sum(math.hypot(b.x - a.x, b.y - a.y) for a, b in zip(seg, seg[1:]))
        speeds = [math.hypot(p.vx, p.vy) for p in seg]
        mean_speed = sum(speeds) / len(speeds)
        self.assertAlmostEqual(path / dt, mean_speed, delta=0.03 * mean_speed)
        self.assertAlmostEqual(mean_speed, 40.0, delta=5.0)
        self.assertGreater(math.hypot(p1.x - p0.x, p1.y - p0.y), 0.5 * mean_speed * dt)

        # stop the setpoints: wings level and failsafe mode
        t_stop = att[-1].time_boot_ms
        rolls, hb_after = [], []
        wall_end = time.monotonic() + 15.0
        while time.monotonic() < wall_end:
            for m in self.ground.recv(0.05):
                if m.get_type() == "ATTITUDE" and m.time_boot_ms > t_stop + 5000:
                    rolls.append(math.degrees(m.roll))
                elif m.get_type() == "HEARTBEAT" and rolls:
                    hb_after.append(m)
            if hb_after and len(rolls) > 50:
                break
        self.assertTrue(rolls and hb_after, "no telemetry after setpoints stopped")
        self.assertEqual(hb_after[-1].custom_mode, ALTCTL)
        for r in rolls:
            self.assertLess(abs(r), 3.0)

        # Setpoints again: still ALTCTL (a PX4 needs the mode command again) ...
        deadline = time.monotonic() + 3.0
        while time.monotonic() < deadline:
            self.ground.send_roll(0.0)
            for m in self.ground.recv(0.02):
                if m.get_type() == "HEARTBEAT":
                    self.assertEqual(m.custom_mode, ALTCTL)
        # ... which, while they stream, brings OFFBOARD back.
        self.ground.set_mode(6)
        deadline = time.monotonic() + 5.0
        while time.monotonic() < deadline:
            self.ground.send_roll(0.0)
            ms = self.ground.recv(0.02)
            if any(m.get_type() == "HEARTBEAT" and m.custom_mode == OFFBOARD for m in ms):
                break
        else:
            self.fail("no OFFBOARD heartbeat after the mode command")

    def test_lockstep(self):
        self.start("--lockstep", "--step-ms", "100")
        first = self.wait_for("ATTITUDE", 15.0)
        self.assertEqual(first.time_boot_ms, 0)
        # garbage and foreign messages must not crash or advance it
        self.ground.sock.sendto(b"\xfd\x09garbage" + bytes(range(40)), self.ground.plant_addr)
        self.ground.sock.sendto(b"", self.ground.plant_addr)
        self.ground.send(self.ground.enc.command_long_encode(
            1, 1, mav.MAV_CMD_DO_SET_MODE, 0, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 6,
            0, 0, 0, 0, 0))
        ack = self.wait_for("COMMAND_ACK", 5.0)
        self.assertEqual(ack.command, mav.MAV_CMD_DO_SET_MODE)
        self.assertEqual(ack.result, mav.MAV_RESULT_TEMPORARILY_REJECTED, "no stream yet")
        self.ground.send_roll(10.0, sysid=7)  # other target: ignored, no step
        expected = 0
        w0 = time.monotonic()
        for i in range(30):
            self.ground.send_roll(10.0)
            expected += 100
            got = {}
            end = time.monotonic() + 5.0
            while len(got) < 3 and time.monotonic() < end:
                for m in self.ground.recv(0.5):
                    t = m.get_type()
                    if t in ("ATTITUDE", "LOCAL_POSITION_NED", "GLOBAL_POSITION_INT"):
                        if m.time_boot_ms == expected - 100:
                            continue  # the state before, sent again while idle
                        self.assertEqual(m.time_boot_ms, expected, "%s at step %d" % (t, i))
                        self.assertNotIn(t, got)
                        got[t] = m
            self.assertEqual(len(got), 3, "step %d: got %s" % (i, sorted(got)))
            if i == 1:
                # Two steps of setpoints (simulated time): the stream is there, OFFBOARD is
                # accepted and said at once, without a step.
                self.assertLess(abs(math.degrees(got["ATTITUDE"].roll)), 2.0, "ALTCTL: level")
                self.ground.set_mode(6)
                ack = self.wait_for("COMMAND_ACK", 5.0)
                self.assertEqual(ack.result, mav.MAV_RESULT_ACCEPTED)
                self.assertEqual(self.wait_for("HEARTBEAT", 5.0).custom_mode, OFFBOARD)
        wall = time.monotonic() - w0
        self.assertAlmostEqual(math.degrees(got["ATTITUDE"].roll), 10.0, delta=2.0)
        self.assertLess(wall, 20.0)

    def test_what_a_ground_station_asks_of_a_px4(self):
        self.start("--speedup", "5", "--sysid", "3")
        g = self.ground
        kinds = set()
        end = time.monotonic() + 20.0
        streams = {"HEARTBEAT", "SYS_STATUS", "EXTENDED_SYS_STATE", "GPS_RAW_INT",
                   "ATTITUDE_QUATERNION", "VFR_HUD", "ATTITUDE", "LOCAL_POSITION_NED",
                   "GLOBAL_POSITION_INT"}
        while not streams <= kinds and time.monotonic() < end:
            for m in g.recv(0.2):
                kinds.add(m.get_type())
                if m.get_type() == "SYS_STATUS":
                    bits = mav.MAV_SYS_STATUS_SENSOR_GPS | mav.MAV_SYS_STATUS_PREARM_CHECK
                    self.assertEqual(m.onboard_control_sensors_health & bits, bits)
                    self.assertTrue(0 < m.battery_remaining <= 100)
                elif m.get_type() == "EXTENDED_SYS_STATE":
                    self.assertEqual(m.landed_state, mav.MAV_LANDED_STATE_IN_AIR)
                elif m.get_type() == "GPS_RAW_INT":
                    self.assertEqual(m.fix_type, mav.GPS_FIX_TYPE_3D_FIX)
                elif m.get_type() == "ATTITUDE_QUATERNION":
                    self.assertAlmostEqual(m.q1 ** 2 + m.q2 ** 2 + m.q3 ** 2 + m.q4 ** 2, 1.0, places=4)
        self.assertLessEqual(streams, kinds)

        def ack_of(cmd):
            return self.wait_for("COMMAND_ACK", 5.0, lambda a: a.command == cmd)

        for cmd, want in ((mav.MAV_CMD_REQUEST_MESSAGE, "AUTOPILOT_VERSION"),
                          (mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, "AUTOPILOT_VERSION")):
            g.send(g.enc.command_long_encode(3, 1, cmd, 0, 148 if want else 0, 0, 0, 0, 0, 0, 0)
                   if cmd == mav.MAV_CMD_REQUEST_MESSAGE else
                   g.enc.command_long_encode(3, 1, cmd, 0, 1, 0, 0, 0, 0, 0, 0))
            self.assertEqual(ack_of(cmd).result, mav.MAV_RESULT_ACCEPTED)
            v = self.wait_for(want, 5.0)
            self.assertTrue(v.capabilities & mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2)
            self.assertEqual(v.uid & 0xFF, 3)
        g.send(g.enc.command_long_encode(3, 1, mav.MAV_CMD_REQUEST_MESSAGE, 0, 242, 0, 0, 0, 0, 0, 0))
        self.assertEqual(ack_of(mav.MAV_CMD_REQUEST_MESSAGE).result, mav.MAV_RESULT_ACCEPTED)
        home = self.wait_for("HOME_POSITION", 5.0)
        self.assertEqual((home.latitude, home.longitude), (473977420, 85455940))
        g.send(g.enc.command_long_encode(3, 1, mav.MAV_CMD_REQUEST_MESSAGE, 0, 9999, 0, 0, 0, 0, 0, 0))
        self.assertEqual(ack_of(mav.MAV_CMD_REQUEST_MESSAGE).result, mav.MAV_RESULT_DENIED)
        # SET_MESSAGE_INTERVAL: ACCEPTED and the rate in force (in simulated time).
        g.send(g.enc.command_long_encode(3, 1, mav.MAV_CMD_SET_MESSAGE_INTERVAL, 0, 74, 500000,
                                         0, 0, 0, 0, 0))
        self.assertEqual(ack_of(mav.MAV_CMD_SET_MESSAGE_INTERVAL).result, mav.MAV_RESULT_ACCEPTED)
        self.assertEqual(self.wait_for("MESSAGE_INTERVAL", 5.0).interval_us, 500000)
        # Unknown commands: UNSUPPORTED; commands for another component: no answer.
        g.send(g.enc.command_long_encode(3, 1, mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 0, 0))
        self.assertEqual(ack_of(mav.MAV_CMD_NAV_TAKEOFF).result, mav.MAV_RESULT_UNSUPPORTED)
        # PING is answered to its sender.
        g.send(g.enc.ping_encode(123456, 7, 0, 0))
        pong = self.wait_for("PING", 5.0)
        self.assertEqual((pong.time_usec, pong.seq, pong.target_system, pong.target_component),
                         (123456, 7, 255, 190))
        # Parameters: the list, a set, a read-only one, a value out of range.
        g.send(g.enc.param_request_list_encode(3, 1))
        names = {}
        end = time.monotonic() + 10.0
        while time.monotonic() < end and (not names or len(names) < next(iter(names.values()))[1]):
            for m in g.recv(0.2):
                if m.get_type() == "PARAM_VALUE":
                    names[m.param_id] = (m.param_value, m.param_count)
        self.assertIn("COM_OF_LOSS_T", names)
        self.assertIn("PLT_ROLL_KP", names)
        self.assertAlmostEqual(names["PLT_ROLL_KP"][0], 35.0)
        g.send(g.enc.param_set_encode(3, 1, b"COM_OF_LOSS_T", 2.5, mav.MAV_PARAM_TYPE_REAL32))
        v = self.wait_for("PARAM_VALUE", 5.0, lambda m: m.param_id == "COM_OF_LOSS_T")
        self.assertAlmostEqual(v.param_value, 2.5)
        g.send(g.enc.param_set_encode(3, 1, b"PLT_ROLL_KP", -1.0, mav.MAV_PARAM_TYPE_REAL32))
        v = self.wait_for("PARAM_VALUE", 5.0, lambda m: m.param_id == "PLT_ROLL_KP")
        self.assertAlmostEqual(v.param_value, 35.0, msg="out of range: unchanged")
        g.send(g.enc.param_request_read_encode(3, 1, b"MAV_SYS_ID", -1))
        v = self.wait_for("PARAM_VALUE", 5.0, lambda m: m.param_id == "MAV_SYS_ID")
        self.assertEqual(v.param_type, mav.MAV_PARAM_TYPE_INT32)
        self.assertEqual(struct.unpack("<i", struct.pack("<f", v.param_value))[0], 3)
        # Missions: none.
        g.send(g.enc.mission_request_list_encode(3, 1, 0))
        self.assertEqual(self.wait_for("MISSION_COUNT", 5.0).count, 0)
        # A second client on the same plant gets the telemetry too.
        other = Ground()
        other.plant_addr = g.plant_addr
        try:
            other.send(other.enc.heartbeat_encode(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID,
                                                  0, 0, 0))
            end = time.monotonic() + 10.0
            heard = False
            while not heard and time.monotonic() < end:
                heard = any(m.get_type() == "ATTITUDE" for m in other.recv(0.2))
            self.assertTrue(heard, "the second client got nothing")
            self.wait_for("ATTITUDE", 5.0)  # and the first still does
        finally:
            other.close()

    def test_hold_circles_and_set_mode_message(self):
        self.start("--speedup", "10")
        g = self.ground
        self.wait_for("HEARTBEAT", 15.0)
        # Hold (PX4's AUTO.LOITER) needs no setpoints; a fixed wing circles.
        g.set_mode(4, 3)
        ack = self.wait_for("COMMAND_ACK", 5.0)
        self.assertEqual(ack.result, mav.MAV_RESULT_ACCEPTED)
        self.assertEqual(self.wait_for("HEARTBEAT", 5.0).custom_mode, LOITER)
        pos, t_end = [], None
        end = time.monotonic() + 30.0
        while time.monotonic() < end:
            for m in g.recv(0.1):
                if m.get_type() == "LOCAL_POSITION_NED":
                    pos.append((m.time_boot_ms, m.x, m.y))
            if pos and pos[-1][0] - pos[0][0] > 60000:
                break
        self.assertGreater(pos[-1][0] - pos[0][0], 60000, "60 s of Hold not reached")
        # After the entry (the first 20 s), the points lie on one circle (least-squares fit).
        late = [p for p in pos if p[0] > pos[0][0] + 20000]
        cn, ce = fit_circle([(p[1], p[2]) for p in late])
        radii = [math.hypot(p[1] - cn, p[2] - ce) for p in late]
        mean_r = sum(radii) / len(radii)
        self.assertGreater(mean_r, 200.0)
        self.assertLess(max(radii) - min(radii), 0.1 * mean_r, "not a circle")
        # SET_MODE (the old message) to ALTCTL: acknowledged as DO_SET_MODE, wings level.
        g.send(g.enc.set_mode_encode(1, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, ALTCTL))
        ack = self.wait_for("COMMAND_ACK", 5.0)
        self.assertEqual((ack.command, ack.result), (mav.MAV_CMD_DO_SET_MODE, mav.MAV_RESULT_ACCEPTED))
        self.assertEqual(self.wait_for("HEARTBEAT", 5.0).custom_mode, ALTCTL)
        # A mode this plant does not fly (AUTO.MISSION): DENIED, ALTCTL stays.
        g.set_mode(4, 4)
        self.assertEqual(self.wait_for("COMMAND_ACK", 5.0).result, mav.MAV_RESULT_DENIED)
        self.assertEqual(self.wait_for("HEARTBEAT", 5.0).custom_mode, ALTCTL)

    def test_bad_arguments(self):
        for args in (["--bind", "nonsense"], ["--bind", "127.0.0.1:1", "--throttle", "2"],
                     ["--bind", "127.0.0.1:1", "--lockstep", "--step-ms", "3"]):
            r = subprocess.run([sys.executable, PLANT] + args, capture_output=True, text=True,
                               timeout=30)
            self.assertNotEqual(r.returncode, 0)
            self.assertNotIn("Traceback", r.stderr)
            self.assertIn("error", r.stderr)


if __name__ == "__main__":
    unittest.main(verbosity=2)
