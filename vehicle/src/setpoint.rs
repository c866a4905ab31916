//! The messages we send: attitude setpoints, our heartbeat, the mode switch.

use crate::VehicleError;
use crate::dialect::{
    AttitudeTargetTypemask, COMMAND_LONG_DATA, HEARTBEAT_DATA, MavAutopilot, MavCmd, MavMessage, MavModeFlag, MavState,
    MavType, SET_ATTITUDE_TARGET_DATA,
};
use crate::state::PX4_MAIN_MODE_OFFBOARD;

/// Quaternion `[w, x, y, z]` (MAVLink order) of the ZYX Euler angles (yaw, then pitch, then roll), rad.
pub fn quaternion_from_euler(roll: f64, pitch: f64, yaw: f64) -> [f64; 4] {
    let (sr, cr) = (roll / 2.0).sin_cos();
    let (sp, cp) = (pitch / 2.0).sin_cos();
    let (sy, cy) = (yaw / 2.0).sin_cos();
    [cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy]
}

/// `(roll, pitch, yaw)` in rad of a quaternion `[w, x, y, z]`; the inverse of [`quaternion_from_euler`].
pub fn euler_from_quaternion(q: [f64; 4]) -> (f64, f64, f64) {
    let [w, x, y, z] = q;
    let roll = (2.0 * (w * x + y * z)).atan2(1.0 - 2.0 * (x * x + y * y));
    let pitch = (2.0 * (w * y - z * x)).clamp(-1.0, 1.0).asin();
    let yaw = (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z));
    (roll, pitch, yaw)
}

/// SET_ATTITUDE_TARGET for a wings-tilted, zero-pitch attitude: roll `roll`, pitch 0, yaw `yaw`.
///
/// Why pitch 0 and which yaw: PX4's fixed-wing attitude controller tracks roll and pitch of the setpoint
/// and makes yaw follow from turn coordination, so the yaw part is not tracked in the air. We still fill
/// in the vehicle's current yaw (the caller passes it) so the setpoint is an attitude the aircraft can
/// actually have, and a plant that does track full attitude is not pulled towards north. In ZYX Euler
/// angles the roll of the quaternion does not depend on the yaw chosen. Pitch 0 leaves altitude to the
/// plant (a real PX4 in offboard attitude mode holds the commanded pitch, so level flight needs a
/// suitable thrust).
///
/// Body rates are marked ignored; thrust is used.
pub fn attitude_target(
    roll: f64,
    yaw: f64,
    thrust: f32,
    time_boot_ms: u32,
    target_system: u8,
    target_component: u8,
) -> Result<MavMessage, VehicleError> {
    for (what, value) in [("roll setpoint", roll), ("yaw", yaw), ("thrust", thrust as f64)] {
        if !value.is_finite() {
            return Err(VehicleError::NonFinite { what, value });
        }
    }
    let q = quaternion_from_euler(roll, 0.0, yaw).map(|v| v as f32);
    Ok(MavMessage::SET_ATTITUDE_TARGET(SET_ATTITUDE_TARGET_DATA {
        time_boot_ms,
        q,
        body_roll_rate: 0.0,
        body_pitch_rate: 0.0,
        body_yaw_rate: 0.0,
        thrust,
        target_system,
        target_component,
        type_mask: AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE
            | AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
            | AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE,
    }))
}

/// Our HEARTBEAT. We announce MAV_TYPE_ONBOARD_CONTROLLER (not GCS) with MAV_AUTOPILOT_INVALID: the
/// flock controller is a companion that commands the aircraft, and calling ourselves a GCS would make
/// PX4 and ground stations treat us as the operator's link (e.g. for the data-link-loss failsafe).
pub fn heartbeat() -> MavMessage {
    MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode: 0,
        mavtype: MavType::MAV_TYPE_ONBOARD_CONTROLLER,
        autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
        base_mode: MavModeFlag::empty(),
        system_status: MavState::MAV_STATE_ACTIVE,
        mavlink_version: 3,
    })
}

/// COMMAND_LONG MAV_CMD_DO_SET_MODE to PX4's OFFBOARD main mode.
pub fn set_offboard_command(target_system: u8, target_component: u8) -> MavMessage {
    MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        param1: MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED.bits() as f32,
        param2: PX4_MAIN_MODE_OFFBOARD as f32,
        param3: 0.0, // PX4 sub mode; OFFBOARD has none
        command: MavCmd::MAV_CMD_DO_SET_MODE,
        target_system,
        target_component,
        confirmation: 0,
        ..Default::default()
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn euler_round_trip_and_roll_independent_of_yaw() {
        for roll in [-1.2, -0.5, 0.0, 0.3, 1.0] {
            for yaw in [-3.0, -1.0, 0.0, 0.7, 3.1] {
                let (r, p, y) = euler_from_quaternion(quaternion_from_euler(roll, 0.0, yaw));
                assert!((r - roll).abs() < 1e-12 && p.abs() < 1e-12 && (y - yaw).abs() < 1e-12);
            }
        }
        let q = quaternion_from_euler(0.4, -0.2, 2.0);
        assert!((q.iter().map(|v| v * v).sum::<f64>() - 1.0).abs() < 1e-12);
        let (r, p, y) = euler_from_quaternion(q);
        assert!((r - 0.4).abs() < 1e-12 && (p + 0.2).abs() < 1e-12 && (y - 2.0).abs() < 1e-12);
    }

    #[test]
    fn attitude_target_fields() {
        let MavMessage::SET_ATTITUDE_TARGET(m) = attitude_target(0.5, 1.0, 0.6, 1234, 1, 1).unwrap() else {
            panic!("wrong message")
        };
        assert_eq!((m.time_boot_ms, m.thrust, m.target_system, m.target_component), (1234, 0.6, 1, 1));
        assert_eq!(m.type_mask.bits(), 0b111, "body rates ignored, attitude and thrust used");
        let (r, _, _) = euler_from_quaternion(m.q.map(f64::from));
        assert!((r - 0.5).abs() < 1e-6);
    }

    #[test]
    fn non_finite_is_an_error() {
        for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            assert!(matches!(attitude_target(bad, 0.0, 0.5, 0, 1, 1), Err(VehicleError::NonFinite { .. })));
        }
    }

    #[test]
    fn offboard_command() {
        let MavMessage::COMMAND_LONG(m) = set_offboard_command(3, 1) else { panic!() };
        assert_eq!(m.command, MavCmd::MAV_CMD_DO_SET_MODE);
        assert_eq!((m.param1, m.param2, m.target_system), (1.0, 6.0, 3));
    }
}
