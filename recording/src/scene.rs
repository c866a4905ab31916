//! The Foxglove messages of the 3D panel, as the SDK's typed (protobuf) messages:
//! `foxglove.SceneUpdate`, `foxglove.FrameTransform`, `foxglove.PosesInFrame`.

use foxglove::messages::{
    ArrowPrimitive, Color, Duration, LinePrimitive, Point3, Pose, Quaternion, SceneEntity, TextPrimitive, Timestamp,
    Vector3, line_primitive,
};

/// A Foxglove time from nanoseconds of simulated time.
pub fn time(ns: u64) -> Timestamp {
    Timestamp::new((ns / 1_000_000_000) as u32, (ns % 1_000_000_000) as u32)
}

/// The quaternion of a heading `psi` (radians from +x, counter-clockwise, about +z).
pub fn yaw(psi: f64) -> Quaternion {
    Quaternion { x: 0.0, y: 0.0, z: (psi / 2.0).sin(), w: (psi / 2.0).cos() }
}

/// A pose in the plane (z = 0) with heading `psi`.
pub fn pose(x: f64, y: f64, psi: f64) -> Pose {
    Pose { position: Some(Vector3 { x, y, z: 0.0 }), orientation: Some(yaw(psi)) }
}

pub fn colour(rgb: [f64; 3], a: f64) -> Color {
    Color { r: rgb[0], g: rgb[1], b: rgb[2], a }
}

pub use line_primitive::Type as LineKind;

pub fn line(kind: LineKind, points: &[(f64, f64)], thickness: f64, c: Color) -> LinePrimitive {
    LinePrimitive {
        r#type: kind as i32,
        pose: Some(pose(0.0, 0.0, 0.0)),
        thickness,
        scale_invariant: false,
        points: points.iter().map(|&(x, y)| Point3 { x, y, z: 0.0 }).collect(),
        color: Some(c),
        colors: Vec::new(),
        indices: Vec::new(),
    }
}

pub fn arrow(x: f64, y: f64, psi: f64, length: f64, c: Color) -> ArrowPrimitive {
    ArrowPrimitive {
        pose: Some(pose(x, y, psi)),
        shaft_length: length * 0.7,
        shaft_diameter: length * 0.12,
        head_length: length * 0.3,
        head_diameter: length * 0.35,
        color: Some(c),
    }
}

pub fn text(x: f64, y: f64, s: &str, c: Color) -> TextPrimitive {
    TextPrimitive {
        pose: Some(pose(x, y + 6.0, 0.0)),
        billboard: true,
        font_size: 14.0,
        scale_invariant: true,
        color: Some(c),
        text: s.to_string(),
    }
}

/// One SceneEntity in the `world` frame; it lasts until an update with its id replaces it.
pub fn entity(
    ns: u64,
    id: &str,
    arrows: Vec<ArrowPrimitive>,
    lines: Vec<LinePrimitive>,
    texts: Vec<TextPrimitive>,
) -> SceneEntity {
    SceneEntity {
        timestamp: Some(time(ns)),
        frame_id: "world".to_string(),
        id: id.to_string(),
        lifetime: Some(Duration::new(0, 0)),
        frame_locked: false,
        arrows,
        lines,
        texts,
        ..Default::default()
    }
}
