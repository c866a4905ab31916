//! Foxglove's WebSocket protocol (v1, https://github.com/foxglove/ws-protocol), the part a
//! viewer of a recording needs: the server's serverInfo, advertise, unadvertise, status and
//! binary message data; the client's subscribe and unsubscribe. Everything else a client
//! sends is garbage to this server, sorted by kind.

use data_encoding::BASE64;
use foxglove::RawChannel;
use serde_json::{Value, json};

/// The subprotocols a client may offer, the first preferred: Foxglove's published one, and
/// the SDK's name for the same messages.
pub const SUBPROTOCOLS: [&str; 2] = ["foxglove.websocket.v1", "foxglove.sdk.v1"];

/// A channel's entry in an advertise message; its schema as the protocol wants it: binary
/// schemas (protobuf descriptor sets, flatbuffers) in base64, text ones (JSON schema) as text.
pub fn advertisement(channel: &RawChannel) -> Value {
    let id = u64::from(channel.id());
    let mut entry = json!({ "id": id, "topic": channel.topic(), "encoding": channel.message_encoding() });
    match channel.schema() {
        Some(s) => {
            let data = match s.encoding.as_str() {
                "protobuf" | "flatbuffer" => BASE64.encode(&s.data),
                _ => String::from_utf8_lossy(&s.data).into_owned(),
            };
            entry["schemaName"] = json!(s.name);
            entry["schema"] = json!(data);
            entry["schemaEncoding"] = json!(s.encoding);
        }
        None => {
            entry["schemaName"] = json!("");
            entry["schema"] = json!("");
        }
    }
    entry
}

pub fn server_info(session: &str) -> String {
    json!({ "op": "serverInfo", "name": "flock", "capabilities": [], "supportedEncodings": [],
            "metadata": {}, "sessionId": session })
    .to_string()
}

pub fn advertise<'a>(channels: impl IntoIterator<Item = &'a Value>) -> String {
    json!({ "op": "advertise", "channels": channels.into_iter().collect::<Vec<_>>() }).to_string()
}

pub fn unadvertise(id: u64) -> String {
    json!({ "op": "unadvertise", "channelIds": [id] }).to_string()
}

/// A status message: 0 info, 1 warning, 2 error.
pub fn status(level: u8, message: &str) -> String {
    json!({ "op": "status", "level": level, "message": message }).to_string()
}

/// Message data (opcode 0x01): subscription id (u32 LE), log time (u64 LE, ns), payload.
pub fn message_data(subscription: u32, log_time_ns: u64, payload: &[u8]) -> Vec<u8> {
    let mut frame = Vec::with_capacity(13 + payload.len());
    frame.push(0x01);
    frame.extend_from_slice(&subscription.to_le_bytes());
    frame.extend_from_slice(&log_time_ns.to_le_bytes());
    frame.extend_from_slice(payload);
    frame
}

/// What a client asked for.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Request {
    /// (subscription id, channel id) pairs.
    Subscribe(Vec<(u32, u64)>),
    Unsubscribe(Vec<u32>),
}

/// Why a text message is not a request.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Bad {
    NotJson,
    UnknownOp(String),
    Malformed(String),
}

/// Reads a client's text message.
pub fn parse(text: &str) -> Result<Request, Bad> {
    let doc: Value = serde_json::from_str(text).map_err(|_| Bad::NotJson)?;
    let Some(op) = doc.get("op").and_then(Value::as_str) else { return Err(Bad::NotJson) };
    let malformed = |what: &str| Bad::Malformed(format!("{op}: {what}"));
    let u32_of = |v: &Value| v.as_u64().and_then(|n| u32::try_from(n).ok());
    match op {
        "subscribe" => {
            let subs = doc
                .get("subscriptions")
                .and_then(Value::as_array)
                .ok_or_else(|| malformed("no subscriptions array"))?;
            subs.iter()
                .map(|s| match (s.get("id").and_then(u32_of), s.get("channelId").and_then(Value::as_u64)) {
                    (Some(id), Some(channel)) => Ok((id, channel)),
                    _ => Err(malformed("a subscription needs an id (u32) and a channelId")),
                })
                .collect::<Result<_, _>>()
                .map(Request::Subscribe)
        }
        "unsubscribe" => {
            let ids = doc
                .get("subscriptionIds")
                .and_then(Value::as_array)
                .ok_or_else(|| malformed("no subscriptionIds array"))?;
            ids.iter()
                .map(|v| u32_of(v).ok_or_else(|| malformed("a subscription id is a u32")))
                .collect::<Result<_, _>>()
                .map(Request::Unsubscribe)
        }
        other => Err(Bad::UnknownOp(other.to_string())),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn requests_parse_and_garbage_is_sorted_by_kind() {
        let sub = r#"{"op":"subscribe","subscriptions":[{"id":1,"channelId":7},{"id":2,"channelId":8}]}"#;
        assert_eq!(parse(sub), Ok(Request::Subscribe(vec![(1, 7), (2, 8)])));
        assert_eq!(parse(r#"{"op":"unsubscribe","subscriptionIds":[2]}"#), Ok(Request::Unsubscribe(vec![2])));
        assert_eq!(parse("this is not JSON"), Err(Bad::NotJson));
        assert_eq!(parse("[1, 2]"), Err(Bad::NotJson));
        assert_eq!(parse(r#"{"op":"noSuchOp"}"#), Err(Bad::UnknownOp("noSuchOp".into())));
        assert!(matches!(parse(r#"{"op":"subscribe"}"#), Err(Bad::Malformed(_))));
        assert!(matches!(
            parse(r#"{"op":"subscribe","subscriptions":[{"id":-1,"channelId":1}]}"#),
            Err(Bad::Malformed(_))
        ));
        assert!(matches!(parse(r#"{"op":"unsubscribe","subscriptionIds":[4294967296]}"#), Err(Bad::Malformed(_))));
    }

    #[test]
    fn message_data_is_opcode_subscription_time_payload() {
        let f = message_data(3, 0x0102_0304_0506_0708, b"xy");
        assert_eq!(f, [1, 3, 0, 0, 0, 8, 7, 6, 5, 4, 3, 2, 1, b'x', b'y']);
    }
}
