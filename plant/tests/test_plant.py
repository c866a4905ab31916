#!/usr/bin/env python3
"""End-to-end tests of plant/jsbsim_plant.py over UDP MAVLink.

Run: python3 plant/tests/test_plant.py   (stdlib unittest; < 60 s wall)
Skips only if jsbsim / pymavlink cannot be imported even after
`python3 -m pip install --quiet jsbsim pymavlink`.
"""

import importlib
import math
import os
import socket
import subprocess
import sys
import time
import unittest

HERE = os.path.dirname(os.path.abspath(__file__))
PLANT = os.path.join(os.path.dirname(HERE), "jsbsim_plant.py")
OFFBOARD = 6 << 16
ALTCTL = 2 << 16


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

        # stream a 20 deg setpoint at 10 Hz of simulated time, for 10 s simulated
        att, lpn, hbs = [], [], []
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
            if att and att[-1].time_boot_ms - t_start >= 10000:
                break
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

        # resume: offboard again
        self.ground.send_roll(0.0)
        deadline = time.monotonic() + 5.0
        while time.monotonic() < deadline:
            self.ground.send_roll(0.0)
            ms = self.ground.recv(0.02)
            if any(m.get_type() == "HEARTBEAT" and m.custom_mode == OFFBOARD for m in ms):
                break
        else:
            self.fail("no OFFBOARD heartbeat after setpoints resumed")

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
        self.assertEqual(ack.result, mav.MAV_RESULT_ACCEPTED)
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
        wall = time.monotonic() - w0
        self.assertAlmostEqual(math.degrees(got["ATTITUDE"].roll), 10.0, delta=2.0)
        self.assertLess(wall, 20.0)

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
