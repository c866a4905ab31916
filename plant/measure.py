#!/usr/bin/env python3
"""Measurements of the jsbsim_plant aircraft (no MAVLink; drives JSBSim directly).

    python3 plant/measure.py trim                 # level airspeed vs throttle
    python3 plant/measure.py step [--kp 20 --kd 6] [--speed 40] [--deg 15 30]
    python3 plant/measure.py speed                # bare JSBSim sim s per wall s
    python3 plant/measure.py lockstep [--step-ms 1000 100 20]   # over MAVLink/UDP

The roll step fit: phi_ddot = wn^2 (r - phi) - 2 zeta wn phi_dot, least squares
on phi(t) over the first 4 s after the step (simulated with the fitted model).
"""

import argparse
import math
import os
import sys
import tempfile
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import jsbsim_plant as jp  # noqa: E402


def make(work, speed=40.0, throttle=None, alt=100.0, gains=jp.DEFAULT_ROLL_GAINS, rate=100):
    jsbsim = jp.import_jsbsim()
    paths = jp.prepare_aircraft(jsbsim, work, gains)
    frame = jp.LocalFrame(47.397742, 8.545594)
    return jp.Aircraft(jsbsim, paths, frame, rate, 0.0, 0.0, alt, 0.0, speed, throttle)


def run_for(ac, seconds, record=None):
    n = int(round(seconds * ac.rate_hz))
    for _ in range(n):
        ac.step()
        if record is not None:
            s = ac.state()
            record.append((ac.sim_time(), s["roll"], s["p"], s))


def level_speed(work, throttle, speed0=40.0, settle=240.0):
    ac = make(work, speed=speed0, throttle=throttle)
    run_for(ac, settle - 20.0)
    s0 = ac.state()
    rec = []
    run_for(ac, 20.0, rec)
    v = sum(r[3]["airspeed"] for r in rec) / len(rec)
    return v, abs(rec[-1][3]["airspeed"] - s0["airspeed"]), rec[-1][3]["alt"]


def simulate_model(t, r, wn, zeta, phi0, p0):
    phi, p, out = phi0, p0, []
    dt = t[1] - t[0]
    for _ in t:
        out.append(phi)
        acc = wn * wn * (r - phi) - 2.0 * zeta * wn * p
        p += acc * dt
        phi += p * dt
    return out


def fit(t, phi, r, phi0, p0):
    best = None
    for wn10 in range(10, 150):
        wn = wn10 / 10.0
        for z100 in range(20, 150, 2):
            z = z100 / 100.0
            m = simulate_model(t, r, wn, z, phi0, p0)
            e = sum((a - b) ** 2 for a, b in zip(m, phi))
            if best is None or e < best[0]:
                best = (e, wn, z)
    # refine
    e0, wn0, z0 = best
    for dwn in range(-10, 11):
        wn = wn0 + dwn / 100.0
        for dz in range(-10, 11):
            z = z0 + dz / 500.0
            m = simulate_model(t, r, wn, z, phi0, p0)
            e = sum((a - b) ** 2 for a, b in zip(m, phi))
            if e < best[0]:
                best = (e, wn, z)
    rms = math.sqrt(best[0] / len(t))
    return best[1], best[2], rms


def step_response(work, deg, speed, gains, pre=5.0, post=8.0):
    ac = make(work, speed=speed, gains=gains)
    run_for(ac, pre)
    s = ac.state()
    phi0, p0 = s["roll"], s["p"]
    ac.set_roll_setpoint(math.radians(deg))
    rec = []
    run_for(ac, post, rec)
    t = [x[0] - pre for x in rec]
    phi = [math.degrees(x[1]) for x in rec]
    r = deg
    base = math.degrees(phi0)
    t10 = next(tt for tt, v in zip(t, phi) if v - base >= 0.1 * (r - base))
    t90 = next(tt for tt, v in zip(t, phi) if v - base >= 0.9 * (r - base))
    peak = max(phi)
    overshoot = max(0.0, (peak - r) / (r - base) * 100.0)
    settle = 0.0
    for tt, v in zip(t, phi):
        if abs(v - r) > 0.05 * abs(r - base):
            settle = tt
    n4 = int(4.0 * ac.rate_hz)
    wn, z, rms = fit(t[:n4], phi[:n4], r, math.degrees(phi0), math.degrees(p0))
    ss = sum(phi[-100:]) / 100.0
    alt_dev = max(abs(x[3]["alt"] - 100.0) for x in rec)
    return {"rise_10_90_s": t90 - t10, "overshoot_pct": overshoot, "settle_5pct_s": settle,
            "peak_deg": peak, "final_deg": ss, "wn": wn, "zeta": z, "fit_rms_deg": rms,
            "alt_dev_m": alt_dev}


def lockstep_speed(step_ms, sim_seconds=120.0):
    import socket
    import subprocess
    from pymavlink.dialects.v20 import common as mav
    g = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    g.bind(("127.0.0.1", 0))
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    proc = subprocess.Popen([sys.executable, os.path.join(os.path.dirname(
        os.path.abspath(__file__)), "jsbsim_plant.py"), "--bind", "127.0.0.1:%d" % port,
        "--peer", "127.0.0.1:%d" % g.getsockname()[1], "--lockstep", "--step-ms",
        str(step_ms), "--quiet"])
    enc = mav.MAVLink(None, 255, 190)
    g.settimeout(20.0)

    def wait_time(t_ms):
        while True:
            data, _ = g.recvfrom(65535)
            for m in mav.MAVLink(None).parse_buffer(data) or []:
                if m.get_type() == "LOCAL_POSITION_NED" and m.time_boot_ms == t_ms:
                    return
    try:
        wait_time(0)
        n = int(sim_seconds * 1000 / step_ms)
        w0 = time.perf_counter()
        for i in range(n):
            msg = enc.set_attitude_target_encode(0, 1, 1, 0, [1, 0, 0, 0], 0, 0, 0, 0.5)
            g.sendto(msg.pack(enc), ("127.0.0.1", port))
            enc.seq = (enc.seq + 1) % 256
            wait_time((i + 1) * step_ms)
        return n * step_ms / 1000.0 / (time.perf_counter() - w0)
    finally:
        proc.terminate()
        proc.wait()
        g.close()


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("what", choices=["trim", "step", "speed", "lockstep"])
    ap.add_argument("--step-ms", type=int, nargs="+", default=[1000, 100, 20])
    ap.add_argument("--kp", type=float, default=jp.DEFAULT_ROLL_GAINS[0])
    ap.add_argument("--ki", type=float, default=jp.DEFAULT_ROLL_GAINS[1])
    ap.add_argument("--kd", type=float, default=jp.DEFAULT_ROLL_GAINS[2])
    ap.add_argument("--speed", type=float, nargs="+", default=[40.0])
    ap.add_argument("--deg", type=float, nargs="+", default=[15.0, 30.0])
    ap.add_argument("--throttles", type=float, nargs="+", default=[0.55, 0.7, 0.85])
    a = ap.parse_args()
    work = tempfile.mkdtemp(prefix="plant_measure_")
    try:
        if a.what == "trim":
            for spd in a.speed:
                ac = make(work, speed=spd)
                print("speed %.1f m/s: trimmed=%s trim throttle %.4f"
                      % (spd, ac.trimmed, ac.trim_throttle))
                v, drift, alt = level_speed(work, None, spd)
                print("  default throttle -> level airspeed %.2f m/s (last-20s drift %.3f, alt %.1f)"
                      % (v, drift, alt))
            for th in a.throttles:
                v, drift, alt = level_speed(work, th)
                print("throttle %.2f -> level airspeed %.2f m/s (drift %.3f, alt %.1f)"
                      % (th, v, drift, alt))
        elif a.what == "step":
            gains = (a.kp, a.ki, a.kd)
            for spd in a.speed:
                for deg in a.deg:
                    r = step_response(work, deg, spd, gains)
                    print("gains %s speed %.0f step 0->%g deg: %s" % (
                        gains, spd, deg, ", ".join("%s=%.3f" % kv for kv in r.items())))
        elif a.what == "lockstep":
            for ms in a.step_ms:
                print("lockstep --step-ms %d: %.1f sim s per wall s" % (ms, lockstep_speed(ms)))
        else:
            ac = make(work)
            w0 = time.perf_counter()
            run_for(ac, 120.0)
            w = time.perf_counter() - w0
            print("bare JSBSim at %d Hz: %.1f sim s per wall s" % (ac.rate_hz, 120.0 / w))
    finally:
        import shutil
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
