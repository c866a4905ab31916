use std::time::{Duration, Instant};

use crate::dialect::{
    ATTITUDE_DATA, COMMAND_ACK_DATA, GLOBAL_POSITION_INT_DATA, HEARTBEAT_DATA, LOCAL_POSITION_NED_DATA, MavMessage,
};
use crate::geo::{self, GeoPoint};

/// PX4's custom main mode number for OFFBOARD (px4_custom_mode.h).
pub const PX4_MAIN_MODE_OFFBOARD: u8 = 6;

/// PX4's custom main mode number for ALTCTL ("Altitude"), where PX4 and the plant go when the
/// offboard stream is lost.
pub const PX4_MAIN_MODE_ALTCTL: u8 = 2;

/// MAV_MODE_FLAG_CUSTOM_MODE_ENABLED: custom_mode is meaningful.
const CUSTOM_MODE_ENABLED: u8 = 1;
/// MAV_MODE_FLAG_SAFETY_ARMED.
const SAFETY_ARMED: u8 = 128;

/// A value together with the moment our receiver thread got it, so users can judge freshness per part.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Stamped<T> {
    pub value: T,
    pub received_at: Instant,
}

impl<T> Stamped<T> {
    /// How long ago this part arrived.
    pub fn age(&self) -> Duration {
        self.received_at.elapsed()
    }
}

/// A vehicle's state in the plane of the flocking model (see [`VehicleState::planar`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Planar {
    pub east_m: f64,
    pub north_m: f64,
    /// Heading in rad, counter-clockwise from east, in [-pi, pi).
    pub psi: f64,
    /// Roll in rad (positive: right wing down, a clockwise turn).
    pub roll: f64,
    pub roll_rate: f64,
}

/// From LOCAL_POSITION_NED: the vehicle's own local frame (its origin is the vehicle's choice).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LocalPosition {
    pub time_boot_ms: u32,
    /// North, east, down in m.
    pub position_ned: [f64; 3],
    /// North, east, down in m/s.
    pub velocity_ned: [f64; 3],
}

/// From ATTITUDE: Euler angles (rad) and body rates (rad/s).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Attitude {
    pub time_boot_ms: u32,
    pub roll: f64,
    pub pitch: f64,
    pub yaw: f64,
    pub roll_rate: f64,
    pub pitch_rate: f64,
    pub yaw_rate: f64,
}

/// From GLOBAL_POSITION_INT, converted out of its integer units.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GlobalPosition {
    pub time_boot_ms: u32,
    /// Latitude, longitude in degrees and altitude above mean sea level in m.
    pub position: GeoPoint,
    /// Altitude above the home position in m.
    pub relative_alt_m: f64,
    /// Ground velocity north, east, down in m/s (sent as cm/s, so 1 cm/s resolution).
    pub velocity_ned: [f64; 3],
    /// Heading in rad [0, 2 pi), None when the vehicle reports it as unknown.
    pub heading: Option<f64>,
}

/// The vehicle's last HEARTBEAT, kept as raw numbers so unknown enum values never fail decoding.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Heartbeat {
    /// MAV_TYPE (1 = fixed wing).
    pub mav_type: u8,
    /// MAV_AUTOPILOT (12 = PX4).
    pub autopilot: u8,
    /// MAV_MODE_FLAG bits.
    pub base_mode: u8,
    /// Autopilot-specific mode; for PX4 the main mode is bits 16..24 and the sub mode bits 24..32.
    pub custom_mode: u32,
    /// MAV_STATE.
    pub system_status: u8,
}

impl Heartbeat {
    /// PX4's custom main mode, if the heartbeat says custom_mode is in use.
    pub fn px4_main_mode(&self) -> Option<u8> {
        (self.base_mode & CUSTOM_MODE_ENABLED != 0).then_some(((self.custom_mode >> 16) & 0xff) as u8)
    }

    /// True when the vehicle reports PX4 main mode OFFBOARD.
    pub fn is_offboard(&self) -> bool {
        self.px4_main_mode() == Some(PX4_MAIN_MODE_OFFBOARD)
    }

    pub fn is_armed(&self) -> bool {
        self.base_mode & SAFETY_ARMED != 0
    }
}

/// The vehicle's last COMMAND_ACK. The `common` dialect as built here has no MAVLink 2 extension
/// fields, so the ack does not say whom it answers: with several clients on one vehicle, an ack
/// can be another client's (compare the command and when it came; confirm modes from HEARTBEAT).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CommandAck {
    /// MAV_CMD.
    pub command: u32,
    /// MAV_RESULT (0 accepted, 1 temporarily rejected, 2 denied, 3 unsupported, 4 failed, ...).
    pub result: u8,
}

impl CommandAck {
    /// MAV_RESULT's name, for messages.
    pub fn result_name(&self) -> &'static str {
        match self.result {
            0 => "ACCEPTED",
            1 => "TEMPORARILY_REJECTED",
            2 => "DENIED",
            3 => "UNSUPPORTED",
            4 => "FAILED",
            5 => "IN_PROGRESS",
            6 => "CANCELLED",
            _ => "an unknown result",
        }
    }
}

/// The newest of each telemetry part; a part is None until its first message arrives.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct VehicleState {
    /// The vehicle's boot time of the most recently received timestamped message.
    pub time_boot_ms: Option<u32>,
    pub local: Option<Stamped<LocalPosition>>,
    pub attitude: Option<Stamped<Attitude>>,
    pub global: Option<Stamped<GlobalPosition>>,
    pub heartbeat: Option<Stamped<Heartbeat>>,
    pub command_ack: Option<Stamped<CommandAck>>,
}

impl VehicleState {
    /// Folds one message into the state; returns false for messages this crate does not keep.
    pub fn apply(&mut self, msg: &MavMessage, now: Instant) -> bool {
        let time_boot_ms = match msg {
            MavMessage::LOCAL_POSITION_NED(m) => {
                self.local = Some(stamp(local_from(m), now));
                m.time_boot_ms
            }
            MavMessage::ATTITUDE(m) => {
                self.attitude = Some(stamp(attitude_from(m), now));
                m.time_boot_ms
            }
            MavMessage::GLOBAL_POSITION_INT(m) => {
                self.global = Some(stamp(global_from(m), now));
                m.time_boot_ms
            }
            MavMessage::HEARTBEAT(m) => {
                self.heartbeat = Some(stamp(heartbeat_from(m), now));
                return true;
            }
            MavMessage::COMMAND_ACK(m) => {
                self.command_ack = Some(stamp(ack_from(m), now));
                return true;
            }
            _ => return false,
        };
        self.time_boot_ms = Some(time_boot_ms);
        true
    }

    /// Ground velocity (north, east) in m/s: LOCAL_POSITION_NED if we have it (float precision),
    /// else GLOBAL_POSITION_INT.
    pub fn velocity_ne(&self) -> Option<[f64; 2]> {
        let v = self.local.map(|l| l.value.velocity_ned).or(self.global.map(|g| g.value.velocity_ned))?;
        Some([v[0], v[1]])
    }

    /// Horizontal speed over ground in m/s.
    pub fn ground_speed(&self) -> Option<f64> {
        self.velocity_ne().map(|[n, e]| n.hypot(e))
    }

    /// Course over ground in rad, clockwise from north in (-pi, pi]. Meaningless near zero ground speed.
    pub fn course(&self) -> Option<f64> {
        self.velocity_ne().map(|[n, e]| e.atan2(n))
    }

    /// The planar state the flocking model flies: position east and north, heading counter-clockwise
    /// from east (psi = pi/2 - yaw), roll and roll rate. Position about `origin` from GLOBAL_POSITION_INT
    /// when given (several vehicles, one common frame), else the vehicle's LOCAL_POSITION_NED. None until
    /// both a position and an attitude have arrived.
    pub fn planar(&self, origin: Option<&GeoPoint>) -> Option<Planar> {
        let a = self.attitude?.value;
        let [north, east, _] = match origin {
            Some(o) => self.ned_from(o)?,
            None => self.local?.value.position_ned,
        };
        let psi = (std::f64::consts::FRAC_PI_2 - a.yaw + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU)
            - std::f64::consts::PI;
        Some(Planar { east_m: east, north_m: north, psi, roll: a.roll, roll_rate: a.roll_rate })
    }

    /// Position in a NED frame about `origin`, from GLOBAL_POSITION_INT. Use this instead of `local` to
    /// put several real PX4s, whose local origins all differ, into one common frame.
    pub fn ned_from(&self, origin: &GeoPoint) -> Option<[f64; 3]> {
        self.global.map(|g| geo::to_ned(origin, &g.value.position))
    }
}

fn stamp<T>(value: T, received_at: Instant) -> Stamped<T> {
    Stamped { value, received_at }
}

fn local_from(m: &LOCAL_POSITION_NED_DATA) -> LocalPosition {
    LocalPosition {
        time_boot_ms: m.time_boot_ms,
        position_ned: [m.x.into(), m.y.into(), m.z.into()],
        velocity_ned: [m.vx.into(), m.vy.into(), m.vz.into()],
    }
}

fn attitude_from(m: &ATTITUDE_DATA) -> Attitude {
    Attitude {
        time_boot_ms: m.time_boot_ms,
        roll: m.roll.into(),
        pitch: m.pitch.into(),
        yaw: m.yaw.into(),
        roll_rate: m.rollspeed.into(),
        pitch_rate: m.pitchspeed.into(),
        yaw_rate: m.yawspeed.into(),
    }
}

fn global_from(m: &GLOBAL_POSITION_INT_DATA) -> GlobalPosition {
    // GLOBAL_POSITION_INT units: degE7, mm, cm/s, cdeg (UINT16_MAX = unknown).
    GlobalPosition {
        time_boot_ms: m.time_boot_ms,
        position: GeoPoint { lat_deg: m.lat as f64 * 1e-7, lon_deg: m.lon as f64 * 1e-7, alt_m: m.alt as f64 * 1e-3 },
        relative_alt_m: m.relative_alt as f64 * 1e-3,
        velocity_ned: [m.vx as f64 * 0.01, m.vy as f64 * 0.01, m.vz as f64 * 0.01],
        heading: (m.hdg != u16::MAX).then(|| (m.hdg as f64 * 0.01).to_radians()),
    }
}

fn ack_from(m: &COMMAND_ACK_DATA) -> CommandAck {
    CommandAck { command: m.command as u32, result: m.result as u8 }
}

fn heartbeat_from(m: &HEARTBEAT_DATA) -> Heartbeat {
    Heartbeat {
        mav_type: m.mavtype as u8,
        autopilot: m.autopilot as u8,
        base_mode: m.base_mode.bits(),
        custom_mode: m.custom_mode,
        system_status: m.system_status as u8,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dialect::{MavAutopilot, MavModeFlag, MavState, MavType};

    fn heartbeat(base_mode: u8, main_mode: u32) -> Heartbeat {
        Heartbeat { mav_type: 1, autopilot: 12, base_mode, custom_mode: main_mode << 16, system_status: 4 }
    }

    #[test]
    fn offboard_is_px4_main_mode_6_with_custom_flag() {
        assert!(heartbeat(CUSTOM_MODE_ENABLED | SAFETY_ARMED, 6).is_offboard());
        assert!(heartbeat(CUSTOM_MODE_ENABLED | SAFETY_ARMED, 6).is_armed());
        assert!(!heartbeat(CUSTOM_MODE_ENABLED, 3).is_offboard()); // AUTO
        assert!(!heartbeat(0, 6).is_offboard()); // custom_mode not in use
        // Sub mode bits must not disturb the main mode.
        let hb = Heartbeat { custom_mode: (4 << 24) | (6 << 16), ..heartbeat(CUSTOM_MODE_ENABLED, 0) };
        assert_eq!(hb.px4_main_mode(), Some(6));
    }

    #[test]
    fn apply_converts_units() {
        let now = Instant::now();
        let mut s = VehicleState::default();
        let g = GLOBAL_POSITION_INT_DATA {
            time_boot_ms: 42,
            lat: 473_977_420,
            lon: 85_455_940,
            alt: 488_123,
            relative_alt: 50_500,
            vx: 1200,
            vy: -500,
            vz: 25,
            hdg: 9000,
        };
        assert!(s.apply(&MavMessage::GLOBAL_POSITION_INT(g), now));
        let g = s.global.unwrap().value;
        assert!((g.position.lat_deg - 47.397742).abs() < 1e-12);
        assert!((g.position.alt_m - 488.123).abs() < 1e-9);
        assert!((g.relative_alt_m - 50.5).abs() < 1e-9);
        assert_eq!(g.velocity_ned, [12.0, -5.0, 0.25]);
        assert!((g.heading.unwrap() - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        assert_eq!(s.time_boot_ms, Some(42));
        assert!((s.ground_speed().unwrap() - 13.0).abs() < 1e-12);
        assert!((s.course().unwrap() - (-5.0f64).atan2(12.0)).abs() < 1e-12);

        let hb = HEARTBEAT_DATA {
            custom_mode: 6 << 16,
            mavtype: MavType::MAV_TYPE_FIXED_WING,
            autopilot: MavAutopilot::MAV_AUTOPILOT_PX4,
            base_mode: MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED,
            system_status: MavState::MAV_STATE_ACTIVE,
            mavlink_version: 3,
        };
        assert!(s.apply(&MavMessage::HEARTBEAT(hb), now));
        let hb = s.heartbeat.unwrap().value;
        assert_eq!((hb.mav_type, hb.autopilot, hb.system_status), (1, 12, 4));
        assert!(hb.is_offboard() && hb.is_armed());
        assert_eq!(s.time_boot_ms, Some(42), "heartbeat carries no boot time");
    }

    #[test]
    fn unknown_heading_and_missing_parts() {
        let s = VehicleState::default();
        assert_eq!(s.ground_speed(), None);
        assert_eq!(s.ned_from(&GeoPoint::default()), None);
        let mut s = s;
        let g = GLOBAL_POSITION_INT_DATA { hdg: u16::MAX, ..Default::default() };
        s.apply(&MavMessage::GLOBAL_POSITION_INT(g), Instant::now());
        assert_eq!(s.global.unwrap().value.heading, None);
    }

    #[test]
    fn planar_is_east_north_and_heading_from_east() {
        let now = Instant::now();
        let mut s = VehicleState::default();
        assert_eq!(s.planar(None), None);
        let l = LOCAL_POSITION_NED_DATA { time_boot_ms: 5, x: 100.0, y: -20.0, z: -50.0, ..Default::default() };
        s.apply(&MavMessage::LOCAL_POSITION_NED(l), now);
        assert_eq!(s.planar(None), None, "no attitude yet");
        // Yaw 90 deg (flying east) is psi 0; a right bank is a positive roll in both.
        let a =
            ATTITUDE_DATA { time_boot_ms: 5, roll: 0.2, yaw: std::f64::consts::FRAC_PI_2 as f32, ..Default::default() };
        s.apply(&MavMessage::ATTITUDE(a.clone()), now);
        let p = s.planar(None).unwrap();
        assert_eq!((p.east_m, p.north_m), (-20.0, 100.0));
        assert!(p.psi.abs() < 1e-6 && (p.roll - 0.2).abs() < 1e-6);
        // Flying south-west (yaw -135 deg) is psi -135 deg (pi/2 + 135 deg wraps to -135 deg).
        let a = ATTITUDE_DATA { yaw: (-135f32).to_radians(), ..a };
        s.apply(&MavMessage::ATTITUDE(a), now);
        assert!((s.planar(None).unwrap().psi.to_degrees() + 135.0).abs() < 1e-4);
        // With an origin: the global position about it, or nothing until one arrived.
        let origin = GeoPoint::new(47.397742, 8.545594, 0.0);
        assert_eq!(s.planar(Some(&origin)), None);
        let g = GLOBAL_POSITION_INT_DATA { lat: 473_977_420, lon: 85_455_940, ..Default::default() };
        s.apply(&MavMessage::GLOBAL_POSITION_INT(g), now);
        let p = s.planar(Some(&origin)).unwrap();
        assert!(p.east_m.abs() < 0.01 && p.north_m.abs() < 0.01);
    }
}
