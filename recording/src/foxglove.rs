//! The Foxglove messages the recordings use, as JSON values, with the JSON schemas they are
//! declared with. Foxglove's 3D panel recognises a channel by its schema name
//! (`foxglove.SceneUpdate`, `foxglove.FrameTransform`, `foxglove.PosesInFrame`); the JSON
//! schemas here describe exactly the fields we write (Foxglove's own define more, all
//! optional for a JSON-encoded message).

use serde_json::{Value, json};

/// A Foxglove time: whole seconds and nanoseconds.
pub fn time(ns: u64) -> Value {
    json!({ "sec": ns / 1_000_000_000, "nsec": ns % 1_000_000_000 })
}

/// A pose in the plane (z = 0) with heading `psi` (radians from +x, counter-clockwise,
/// about +z): the quaternion of a yaw.
pub fn pose(x: f64, y: f64, psi: f64) -> Value {
    json!({
        "position": { "x": x, "y": y, "z": 0.0 },
        "orientation": { "x": 0.0, "y": 0.0, "z": (psi / 2.0).sin(), "w": (psi / 2.0).cos() }
    })
}

pub fn colour(rgb: [f64; 3], a: f64) -> Value {
    json!({ "r": rgb[0], "g": rgb[1], "b": rgb[2], "a": a })
}

/// A Foxglove LinePrimitive type.
pub enum LineKind {
    Strip = 0,
    Loop = 1,
}

pub fn line(kind: LineKind, points: &[(f64, f64)], thickness: f64, c: Value) -> Value {
    let pts: Vec<Value> = points.iter().map(|(x, y)| json!({ "x": x, "y": y, "z": 0.0 })).collect();
    json!({
        "type": kind as u8,
        "pose": pose(0.0, 0.0, 0.0),
        "thickness": thickness,
        "scale_invariant": false,
        "points": pts,
        "color": c,
        "colors": [],
        "indices": []
    })
}

pub fn arrow(x: f64, y: f64, psi: f64, length: f64, c: Value) -> Value {
    json!({
        "pose": pose(x, y, psi),
        "shaft_length": length * 0.7,
        "shaft_diameter": length * 0.12,
        "head_length": length * 0.3,
        "head_diameter": length * 0.35,
        "color": c
    })
}

pub fn text(x: f64, y: f64, s: &str, c: Value) -> Value {
    json!({
        "pose": pose(x, y + 6.0, 0.0),
        "billboard": true,
        "font_size": 14.0,
        "scale_invariant": true,
        "color": c,
        "text": s
    })
}

/// One SceneEntity in the `world` frame; it lasts until an update with its id replaces it.
pub fn entity(ns: u64, id: &str, arrows: Vec<Value>, lines: Vec<Value>, texts: Vec<Value>) -> Value {
    json!({
        "timestamp": time(ns),
        "frame_id": "world",
        "id": id,
        "lifetime": time(0),
        "frame_locked": false,
        "metadata": [],
        "arrows": arrows,
        "cubes": [],
        "spheres": [],
        "cylinders": [],
        "lines": lines,
        "triangles": [],
        "texts": texts,
        "models": []
    })
}

pub const SCENE_UPDATE: &str = "foxglove.SceneUpdate";
pub const FRAME_TRANSFORM: &str = "foxglove.FrameTransform";
pub const POSES_IN_FRAME: &str = "foxglove.PosesInFrame";

fn time_schema() -> Value {
    json!({ "type": "object", "properties": { "sec": { "type": "integer" }, "nsec": { "type": "integer" } } })
}

fn vec3_schema() -> Value {
    let n = json!({ "type": "number" });
    json!({ "type": "object", "properties": { "x": n, "y": n, "z": n } })
}

fn pose_schema() -> Value {
    let n = json!({ "type": "number" });
    json!({ "type": "object", "properties": {
        "position": vec3_schema(),
        "orientation": { "type": "object", "properties": { "x": n, "y": n, "z": n, "w": n } }
    }})
}

fn colour_schema() -> Value {
    let n = json!({ "type": "number" });
    json!({ "type": "object", "properties": { "r": n, "g": n, "b": n, "a": n } })
}

pub fn scene_update_schema() -> Value {
    let n = json!({ "type": "number" });
    let arrow = json!({ "type": "object", "properties": {
        "pose": pose_schema(), "shaft_length": n, "shaft_diameter": n, "head_length": n,
        "head_diameter": n, "color": colour_schema() } });
    let line = json!({ "type": "object", "properties": {
        "type": { "type": "integer", "description": "0 LINE_STRIP, 1 LINE_LOOP, 2 LINE_LIST" },
        "pose": pose_schema(), "thickness": n, "scale_invariant": { "type": "boolean" },
        "points": { "type": "array", "items": vec3_schema() }, "color": colour_schema(),
        "colors": { "type": "array", "items": colour_schema() },
        "indices": { "type": "array", "items": { "type": "integer" } } } });
    let text = json!({ "type": "object", "properties": {
        "pose": pose_schema(), "billboard": { "type": "boolean" }, "font_size": n,
        "scale_invariant": { "type": "boolean" }, "color": colour_schema(), "text": { "type": "string" } } });
    let any = json!({ "type": "array", "items": { "type": "object" } });
    let entity = json!({ "type": "object", "properties": {
        "timestamp": time_schema(), "frame_id": { "type": "string" }, "id": { "type": "string" },
        "lifetime": time_schema(), "frame_locked": { "type": "boolean" }, "metadata": any,
        "arrows": { "type": "array", "items": arrow }, "cubes": any, "spheres": any, "cylinders": any,
        "lines": { "type": "array", "items": line }, "triangles": any,
        "texts": { "type": "array", "items": text }, "models": any } });
    json!({
        "title": SCENE_UPDATE,
        "description": "An update to the entities of a 3D scene (the fields flock writes)",
        "type": "object",
        "properties": { "deletions": any, "entities": { "type": "array", "items": entity } }
    })
}

pub fn frame_transform_schema() -> Value {
    json!({
        "title": FRAME_TRANSFORM,
        "description": "The pose of a child frame in its parent frame",
        "type": "object",
        "properties": {
            "timestamp": time_schema(),
            "parent_frame_id": { "type": "string" },
            "child_frame_id": { "type": "string" },
            "translation": vec3_schema(),
            "rotation": pose_schema()["properties"]["orientation"].clone()
        }
    })
}

pub fn poses_in_frame_schema() -> Value {
    json!({
        "title": POSES_IN_FRAME,
        "description": "Poses in one frame",
        "type": "object",
        "properties": {
            "timestamp": time_schema(),
            "frame_id": { "type": "string" },
            "poses": { "type": "array", "items": pose_schema() }
        }
    })
}
