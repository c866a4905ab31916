//! The link against a fake vehicle on loopback UDP.

mod common;

use std::time::{Duration, Instant};

use common::{FakeVehicle, connect, wait_until};
use vehicle::dialect::{MavCmd, MavMessage, MavType};
use vehicle::setpoint::euler_from_quaternion;
use vehicle::{GeoPoint, RollCommander, VehicleError, VehicleState};

const WAIT: Duration = Duration::from_secs(3);

fn wait_full_state(link: &vehicle::VehicleLink) -> VehicleState {
    wait_until(WAIT, || {
        let s = link.state();
        (s.local.is_some() && s.attitude.is_some() && s.global.is_some() && s.heartbeat.is_some()).then_some(s)
    })
    .expect("telemetry never arrived")
}

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol
}

#[test]
fn state_arrives_and_decodes() {
    let fake = FakeVehicle::start();
    let link = connect(&fake, Duration::from_secs(2));
    let s = wait_full_state(&link);
    assert!(link.link_alive());
    assert!(link.time_since_heard().unwrap() < Duration::from_secs(1));

    let l = s.local.unwrap();
    assert_eq!(l.value.position_ned, [100.0, -50.0, -120.0], "NED: z is down, so 120 m up is -120");
    assert_eq!(l.value.velocity_ned, [15.0, 5.0, -1.0]);
    assert!(l.age() < Duration::from_secs(1));

    let a = s.attitude.unwrap().value;
    for (got, want) in [(a.roll, 0.1), (a.pitch, 0.05), (a.yaw, 1.5), (a.roll_rate, 0.01), (a.yaw_rate, 0.03)] {
        assert!(close(got, want, 1e-7), "{got} vs {want}");
    }

    let g = s.global.unwrap().value;
    assert!(close(g.position.lat_deg, 47.397742, 1e-9) && close(g.position.lon_deg, 8.545594, 1e-9));
    assert!(close(g.position.alt_m, 608.0, 1e-9) && close(g.relative_alt_m, 120.0, 1e-9));
    assert!(close(g.velocity_ned[0], 15.0, 1e-9) && close(g.velocity_ned[2], -1.0, 1e-9));
    assert!(close(g.heading.unwrap(), 18.43f64.to_radians(), 1e-9));

    let hb = s.heartbeat.unwrap().value;
    assert_eq!((hb.mav_type, hb.autopilot), (1, 12));
    assert!(hb.is_offboard() && hb.is_armed());
    assert!(s.time_boot_ms.is_some());

    assert!(close(s.ground_speed().unwrap(), 15f64.hypot(5.0), 1e-6));
    assert!(close(s.course().unwrap(), 5f64.atan2(15.0), 1e-6));

    // A common frame about an origin one arc minute south and 8 m lower.
    let origin = GeoPoint::new(47.397742 - 1.0 / 60.0, 8.545594, 600.0);
    let ned = s.ned_from(&origin).unwrap();
    assert!(close(ned[0], 1853.25, 0.1) && close(ned[1], 0.0, 0.01) && close(ned[2], -8.0, 1e-6), "{ned:?}");

    let stats = link.stats();
    assert_eq!(stats.bad_packets, 0);
    assert!(stats.messages >= 4 && stats.sent >= 1, "{stats:?}");
}

#[test]
fn roll_setpoint_reaches_the_vehicle() {
    let fake = FakeVehicle::start();
    let link = connect(&fake, Duration::from_secs(2));
    wait_full_state(&link);

    let roll = 0.35;
    link.send_roll_setpoint(roll).unwrap();
    let (header, m) = fake
        .wait_for(WAIT, |h, m| match m {
            MavMessage::SET_ATTITUDE_TARGET(m) => Some((*h, m.clone())),
            _ => None,
        })
        .expect("no SET_ATTITUDE_TARGET");
    let (r, p, y) = euler_from_quaternion(m.q.map(f64::from));
    assert!(close(r, roll, 1e-6), "roll {r}");
    assert!(close(p, 0.0, 1e-6), "pitch {p}");
    assert!(close(y, 1.5, 1e-6), "yaw follows the vehicle's current yaw: {y}");
    assert_eq!(m.type_mask.bits(), 0b111, "body rates ignored");
    assert_eq!((m.thrust, m.target_system, m.target_component), (0.5, 1, 1));
    assert_eq!((header.system_id, header.component_id), (255, 191));

    // Non-finite input is refused and nothing goes out.
    let count = |fake: &FakeVehicle| {
        fake.received().iter().filter(|(_, m)| matches!(m, MavMessage::SET_ATTITUDE_TARGET(_))).count()
    };
    let before = count(&fake);
    for bad in [f64::NAN, f64::INFINITY] {
        assert!(matches!(link.send_roll_setpoint(bad), Err(VehicleError::NonFinite { .. })));
    }
    std::thread::sleep(Duration::from_millis(100));
    assert_eq!(count(&fake), before);

    // Our heartbeat: an onboard controller.
    let hb = fake.wait_for(WAIT, |_, m| match m {
        MavMessage::HEARTBEAT(h) => Some(h.mavtype),
        _ => None,
    });
    assert_eq!(hb, Some(MavType::MAV_TYPE_ONBOARD_CONTROLLER));

    link.set_offboard().unwrap();
    let cmd = fake
        .wait_for(WAIT, |_, m| match m {
            MavMessage::COMMAND_LONG(c) => Some(c.clone()),
            _ => None,
        })
        .expect("no COMMAND_LONG");
    assert_eq!(cmd.command, MavCmd::MAV_CMD_DO_SET_MODE);
    assert_eq!((cmd.param1, cmd.param2, cmd.target_system), (1.0, 6.0, 1));
}

#[test]
fn wait_newer_than_blocks_for_the_next_step() {
    let fake = FakeVehicle::start();
    let link = connect(&fake, Duration::from_secs(2));
    let t0 = wait_full_state(&link).attitude.unwrap().value.time_boot_ms;
    let s = link.wait_newer_than(t0, WAIT).expect("no newer state");
    assert!(s.attitude.unwrap().value.time_boot_ms > t0 && s.global.unwrap().value.time_boot_ms > t0);
    fake.set_streaming(false);
    std::thread::sleep(Duration::from_millis(100));
    let last = link.state().local.unwrap().value.time_boot_ms;
    let start = Instant::now();
    assert!(link.wait_newer_than(last, Duration::from_millis(200)).is_none());
    assert!(start.elapsed() >= Duration::from_millis(200));
}

#[test]
fn link_loss_is_detected_and_recovers() {
    let timeout = Duration::from_millis(300);
    let fake = FakeVehicle::start();
    let link = connect(&fake, timeout);
    wait_full_state(&link);
    let mut commander = RollCommander::new(&link);
    assert_eq!(commander.command(Some(0.3)), 0.3);

    fake.set_streaming(false);
    let paused = Instant::now();
    wait_until(WAIT, || (!link.link_alive()).then_some(())).expect("loss never detected");
    let detected = paused.elapsed();
    // The last message left at most one stream period before the pause; allow scheduling slack.
    assert!(detected <= timeout + Duration::from_millis(150), "detected after {detected:?}");
    assert!(detected + common::PERIOD * 2 >= timeout, "too early: {detected:?}");
    assert!(link.time_since_heard().unwrap() >= timeout);
    assert_eq!(commander.command(Some(0.3)), 0.0, "wings level while lost");
    assert!(commander.failsafe_active());

    fake.set_streaming(true);
    let resumed = Instant::now();
    wait_until(WAIT, || link.link_alive().then_some(())).expect("never recovered");
    assert!(resumed.elapsed() < Duration::from_millis(200));
    assert_eq!(commander.command(Some(0.3)), 0.3, "policy roll resumes");
    assert_eq!(commander.link_losses(), 1);
}

#[test]
fn garbage_and_foreign_packets_are_counted_and_ignored() {
    let fake = FakeVehicle::start();
    let link = connect(&fake, Duration::from_millis(300));
    fake.set_streaming(false);
    // Let anything already in flight land, then only garbage: the link must not come alive.
    std::thread::sleep(Duration::from_millis(400));
    let base = link.stats();
    let mut truncated = common::encode(common::SYSID, &common::attitude(1));
    truncated.truncate(10);
    let mut bad_crc = common::encode(common::SYSID, &common::attitude(1));
    *bad_crc.last_mut().unwrap() ^= 0xff;
    let garbage: [&[u8]; 5] = [b"not mavlink", &[0xFD; 300], &[0xFE, 9], &truncated, &bad_crc];
    for g in garbage {
        fake.send_raw(g);
    }
    // Another system's valid telemetry is not our vehicle being alive.
    fake.send_raw(&common::encode(42, &common::heartbeat()));
    let stats = wait_until(WAIT, || {
        let s = link.stats();
        (s.datagrams - base.datagrams >= 6).then_some(s)
    })
    .expect("datagrams never counted");
    assert_eq!(stats.bad_packets - base.bad_packets, 5, "{stats:?}");
    assert_eq!(stats.foreign_messages - base.foreign_messages, 1);
    assert!(!link.link_alive());

    // Still works afterwards.
    fake.set_streaming(true);
    wait_full_state(&link);
    assert!(link.link_alive());
}

#[test]
fn connect_errors_are_clear() {
    let err = vehicle::LinkConfig::from_endpoints("udp:127.0.0.1:0", "tcp:127.0.0.1:5760").unwrap_err();
    assert!(err.to_string().contains("unsupported scheme \"tcp\""), "{err}");
    let err = vehicle::LinkConfig::from_endpoints("udp:127.0.0.1", "udp:127.0.0.1:14580").unwrap_err();
    assert!(err.to_string().contains("missing port"), "{err}");

    // A port already taken.
    let taken = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    let cfg = vehicle::LinkConfig::new(taken.local_addr().unwrap(), "127.0.0.1:14580".parse().unwrap());
    let err = vehicle::VehicleLink::connect(cfg).err().expect("bind must fail");
    assert!(matches!(err, VehicleError::Bind { .. }));
    assert!(err.to_string().contains(&taken.local_addr().unwrap().to_string()), "{err}");
}
